"""Regenerate the MJCF and URDF model files of a description.

Usage: ``python -m xval.harness.export symbolic/robots/scara_pendulum.toml [--out ROOT]``
writes ``ROOT/mjcf/<name>/<name>.xml`` and ``ROOT/urdf/<name>/<name>.urdf``
(``ROOT`` defaults to the repository root), each atomically.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from xval.harness.export import REPO_ROOT, model_paths, write_mjcf, write_urdf
from xval.symbolic.description import load_description
from xval.symbolic.errors import XvalError


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        # mkstemp creates 0600; keep the existing file's mode, else the usual 0644.
        os.chmod(tmp, path.stat().st_mode & 0o777 if path.exists() else 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    ap = argparse.ArgumentParser(prog="python -m xval.harness.export", description=__doc__.splitlines()[0])
    ap.add_argument("description", type=Path, help="robot description (TOML)")
    ap.add_argument("--out", type=Path, default=REPO_ROOT, help="root folder (default: the repository)")
    args = ap.parse_args(argv)
    try:
        desc = load_description(args.description)
        mjcf_text, urdf_text = write_mjcf(desc), write_urdf(desc)
    except XvalError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    mjcf_path, urdf_path = model_paths(desc.name, args.out)
    write_atomic(mjcf_path, mjcf_text)
    write_atomic(urdf_path, urdf_text)
    print(f"wrote {mjcf_path}\nwrote {urdf_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
