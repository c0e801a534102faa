"""Reading older ``report.json`` files: schema 1 to schema 2.

Schema 1 (xval 0.1) differs from schema 2 in a few places only:

* ``generated`` is called ``environment``;
* schema 1's one-engine integrator field is dropped (each engine's entry records the integrator it ran);
* ``tolerances.lq_final_error_rad`` is ``tolerances.stabilize_final_error_rad``;
* each simulator entry carried worst-over-scenarios copies of its figures
  (``trajectory``, ``energy``, ``lockstep_gap_rad``, ``convergence_rad``,
  ``cvodes_gap_rad``, ``lq_final_error_rad``, ``lq_full_length``) and a copy
  of its ``static_check``: schema 2 derives the worst figures from the
  per-scenario ones, and keeps the static check once, at the top;
* a run without a static check wrote ``static_check: {}`` (schema 2: null).

A schema-1 report has no scenario expectations (``expect``) and no
``stabilized`` flags; everything the baseline compares is per scenario and
is read unchanged.
"""

from __future__ import annotations

import copy
from typing import Any

from xval.symbolic.errors import DescriptionError

#: Schema-1 simulator keys that schema 2 derives or keeps elsewhere.
_V1_ENTRY_COPIES = ("trajectory", "energy", "lockstep_gap_rad", "convergence_rad", "cvodes_gap_rad", "lq_final_error_rad", "lq_full_length", "static_check")


def upgrade(data: dict[str, Any], source: str, current: int) -> dict[str, Any]:
    """``data`` (a parsed report) in schema ``current``; DescriptionError for an unknown schema."""
    version = data.get("schema_version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise DescriptionError(source, "schema_version", "expected a report.json written by `xval compare` (it has no integer schema_version)")
    if version > current:
        raise DescriptionError(source, "schema_version", f"schema {version} is newer than this xval reads ({current}); upgrade xval or regenerate the file")
    if version == current:
        return data
    if version != 1:
        raise DescriptionError(source, "schema_version", f"expected schema 1 or {current}, got {version}; regenerate the file with `xval compare`")
    return _from_v1(data)


def _from_v1(data: dict[str, Any]) -> dict[str, Any]:
    d = copy.deepcopy(data)
    d["schema_version"] = 2
    if "generated" in d:
        d["environment"] = d.pop("generated")
    cfg = d.get("config")
    if isinstance(cfg, dict):
        for key in [k for k in cfg if k.endswith("_integrator")]:
            cfg.pop(key)
    tol = d.get("tolerances")
    if isinstance(tol, dict) and "lq_final_error_rad" in tol:
        tol["stabilize_final_error_rad"] = tol.pop("lq_final_error_rad")
    for entry in (d.get("engines") or {}).values():
        if isinstance(entry, dict):
            for key in _V1_ENTRY_COPIES:
                entry.pop(key, None)
    if not d.get("static_check"):
        d["static_check"] = None
    return d
