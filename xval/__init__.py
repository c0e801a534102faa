"""xval: cross-validate a robot model — a symbolic derivation against the physics engines.

The code lives in two subpackages: :mod:`xval.symbolic` (descriptions, the
derivation, code generation, the cache) and :mod:`xval.harness` (engines,
runs, checks, reports, logs, the command line).  In a source checkout they
are the folders ``symbolic/`` and ``harness/`` beside this one; an installed
copy has them inside this package.
"""

from __future__ import annotations

from pathlib import Path

__version__ = "0.2.0"

_checkout = Path(__file__).resolve().parent.parent
if (_checkout / "harness" / "engines" / "registry.py").is_file() and (_checkout / "symbolic" / "description.py").is_file():
    # a source checkout: xval.harness is <checkout>/harness, xval.symbolic is <checkout>/symbolic
    __path__.append(str(_checkout))  # type: ignore[name-defined]  # noqa: F821
