"""xval's harness: engine adapters, closed-loop runs, comparison, reports and logs (``xval.harness``)."""

from xval import __version__

__all__ = ["__version__"]
