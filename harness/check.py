"""Static cross-check: each engine's M, C qd, G, energy and body inertials against the symbolic model.

:func:`run_check` draws ``n_states`` seeded random states (``q`` uniform in
[-pi, pi], ``qd`` ~ N(0, 1): :func:`~xval.harness.check_reference.states`) and,
for every engine, compares at each state

* ``M``    : ``M(q)``;
* ``C qd`` : ``bias(q, qd) - bias(q, 0)`` (velocity terms, viscous friction included),
  relative to ``max(|C qd|, |bias|, |G|)`` at the state: it is the difference
  of two queries, so its roundoff scales with the larger of them;
* ``G``    : ``bias(q, 0)``;
* ``T``, ``U``: kinetic and (absolute) potential energy, relative to ``|T| + |U|``;

with the compiled symbolic model (its batch functions), as the maximum over
states of ``max|engine - symbolic| / max|symbolic|`` per state (for M, G).  It then reads
each link's mass, centre of mass and inertia back from the engine
(``body_inertials()``, in the source file's frame of each link: the sum of
the bodies the link merged) and compares them with the description in xval's
frame (converted with the link's ``frame_in_source``), relative to the larger
of the two magnitudes.  A floating description is checked in xval's
coordinates (x, y, z, yaw, pitch, roll, joints) in every engine that maps a
floating base; an engine that cannot represent one is left out with a note.  An engine passes when every figure is at
most ``tol``; otherwise its verdict names the terms that are off and the
bodies (and quantities) the read-back shows to be wrong.

An engine that cannot be imported is reported as unavailable with its install
command; it fails the check only when ``CI=true`` in the environment.  Each
engine is loaded and queried in a worker process (:mod:`xval.harness.isolation`):
one that crashes, aborts or hangs in its native code is reported as
``failed`` with the reason, and fails the check; the other engines are still
checked.

``urdf`` / ``mjcf`` check a user's own model file (joints mapped by name)
against the description: DART and Bullet load the URDF, MuJoCo the MJCF.  A
file that an engine cannot load raises :class:`xval.symbolic.errors.DescriptionError`.

The states and the symbolic reference: :mod:`xval.harness.check_reference`;
one engine in its worker: :mod:`xval.harness.check_engine`; its figures and
verdict: :mod:`xval.harness.check_verdict`; the result types and the terminal
table: :mod:`xval.harness.check_result`.  The command line is ``xval check``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

from xval.harness.check_engine import check_engine
from xval.harness.check_reference import engine_reference, states, symbolic_reference
from xval.harness.check_result import CheckResult, EngineCheck
from xval.harness.engines import ENGINES
from xval.harness.engines.registry import engine_spec, engines_loading
from xval.harness.model_diff import diff_files, renaming_hint
from xval.symbolic.description import load_description
from xval.symbolic.errors import DescriptionError
from xval.symbolic.model import load_model

#: Engines that load each model format.
URDF_ENGINES: tuple[str, ...] = engines_loading("urdf")
MJCF_ENGINES: tuple[str, ...] = engines_loading("mjcf")


def _model_path(engine: str, urdf: str | Path | None, mjcf: str | Path | None) -> Path | None:
    if engine in URDF_ENGINES and urdf is not None:
        return Path(urdf)
    if engine in MJCF_ENGINES and mjcf is not None:
        return Path(mjcf)
    return None


# ---------------------------------------------------------------------- entry point
def run_check(
    desc_path: str | Path,
    *,
    engines: Sequence[str] | None = None,
    n_states: int = 1000,
    seed: int = 0,
    tol: float = 1e-12,
    urdf: str | Path | None = None,
    mjcf: str | Path | None = None,
    n_energy_states: int | None = None,
    model_diff: bool = True,
) -> CheckResult:
    """Cross-check each engine's static dynamics and inertials against the symbolic model.

    Parameters
    ----------
    desc_path : str or Path
        The robot description (TOML).
    engines : sequence of str, optional
        Engines to check.  Default: all of :data:`xval.harness.engines.ENGINES`,
        or, when ``urdf`` / ``mjcf`` is given, only the engines that load
        the given file(s) (DART and Bullet for a URDF, MuJoCo for an MJCF).
    n_states : int
        Number of random states.
    seed : int
        Seed of the state generator (:func:`~xval.harness.check_reference.states`).
    tol : float
        Largest relative difference accepted for every figure.
    urdf, mjcf : str or Path, optional
        A user's model file to check instead of the committed one.
    n_energy_states : int, optional
        Compare the energy on the first this many states only (default all;
        Bullet's energy from link states costs ~0.4 ms per state).
    model_diff : bool
        Also diff each ``urdf`` / ``mjcf`` file against the robot link by link
        (:mod:`xval.harness.model_diff`); a difference fails the check.

    Raises
    ------
    DescriptionError
        When the description or a model file is malformed, missing, or lacks
        a description joint.
    """
    t0 = time.perf_counter()
    desc_path = Path(desc_path)
    desc = load_description(desc_path)
    for p, opt in ((urdf, "--urdf"), (mjcf, "--mjcf")):
        if p is not None and not Path(p).is_file():
            raise DescriptionError(str(p), "(file)", f"missing: no such file; give {opt} an existing model file, or leave {opt} out to use the robot's own (generated on demand)")
    # Read before any engine runs: a file xval cannot read is named at once (exit 2).
    diffs = [diff_files(desc, p) for p in (urdf, mjcf) if p is not None] if model_diff else []
    if engines is None:
        if urdf is None and mjcf is None:
            engines = ENGINES
        else:
            engines = tuple(e for e in ENGINES if (e in URDF_ENGINES and urdf) or (e in MJCF_ENGINES and mjcf))
    unknown = [e for e in engines if e not in ENGINES]
    if unknown:
        raise ValueError(f"unknown engine {unknown[0]!r}; expected one of {', '.join(ENGINES)}")
    cannot: list[str] = []
    if desc.floating:  # an engine that cannot represent a floating base is named, never compared in other coordinates
        cannot = [e for e in engines if not engine_spec(e).capabilities.floating_base]
        engines = tuple(e for e in engines if e not in cannot)
    n_states = int(n_states)
    n_energy = n_states if n_energy_states is None else max(0, min(int(n_energy_states), n_states))

    model = load_model(desc_path)
    Q, QD = states(desc.n, n_states, seed)
    ref = symbolic_reference(model, Q, QD)

    results: dict[str, EngineCheck] = {}
    notes: list[str] = []
    for name in engines:
        eng_ref, eng_notes = engine_reference(name, desc, ref, QD)
        notes.extend(eng_notes)
        try:
            results[name] = check_engine(name, desc, _model_path(name, urdf, mjcf), Q, QD, eng_ref, tol, n_energy)
        except DescriptionError as exc:  # e.g. a joint renamed in the file: say what the diff paired it with
            hint = renaming_hint(diffs, exc.file)
            if not hint:
                raise
            raise DescriptionError(exc.file, exc.field, f"{exc.expected}; {hint}") from None
    ci = os.environ.get("CI") == "true"
    missing = [e for e, r in results.items() if not r.available]
    if missing:
        notes.append(
            f"unavailable: {', '.join(missing)}"
            + (" (fails the check: CI=true)" if ci else " (not counted; it would fail with CI=true)")
        )
    if n_energy < n_states:
        notes.append(f"energy compared on the first {n_energy} of {n_states} states")
    for e in cannot:
        notes.append(f"{e} not checked: floating base {engine_spec(e).capabilities.floating_base_note}")
    if urdf is not None and not any(e in URDF_ENGINES for e in engines):
        notes.append(f"--urdf {urdf} given but no URDF engine ({', '.join(URDF_ENGINES)}) checked")
    if mjcf is not None and not any(e in MJCF_ENGINES for e in engines):
        notes.append(f"--mjcf {mjcf} given but no MJCF engine ({', '.join(MJCF_ENGINES)}) checked")
    ok = all(r.ok for r in results.values() if r.available) and not (ci and missing) and all(d.ok for d in diffs)
    return CheckResult(
        description=str(desc_path),
        robot=desc.name,
        n_states=n_states,
        seed=seed,
        tol=tol,
        engines=results,
        ok=ok,
        ci=ci,
        symbolic_backend=model.backend,
        notes=notes,
        time_s=time.perf_counter() - t0,
        model_diffs=diffs,
    )
