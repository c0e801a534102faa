"""xval harness: engine adapters, closed-loop runs, comparison, reports and logs."""

__version__ = "0.1.0"
