"""The machine and library versions every benchmark prints first."""

from __future__ import annotations

import os
import platform
from importlib import metadata

from xval.harness.engines.registry import ENGINES  # noqa: E402  (imports no engine)

PACKAGES = (*(e.distribution for e in ENGINES), "control", "casadi", "mcap", "sympy", "numpy", "scipy", "matplotlib")


def cpu_name() -> str:
    """The CPU model from /proc/cpuinfo (or platform.processor())."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine_lines() -> list[str]:
    """Lines describing the machine, the load and the versions."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    lines = [
        f"machine: {platform.platform()}; {cpu_name()}; {os.cpu_count()} cores; load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}",
        f"python {platform.python_version()}",
    ]
    vers = []
    for p in PACKAGES:
        try:
            vers.append(f"{p} {metadata.version(p)}")
        except metadata.PackageNotFoundError:
            vers.append(f"{p} missing")
    lines.append("versions: " + ", ".join(vers))
    return lines
