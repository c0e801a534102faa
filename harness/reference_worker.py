"""The reference runs of a comparison, with their checks, in one worker beside the engines.

xval's own simulator needs scipy's integrators (0.3 s to import) and its
checks (a run at tighter tolerances and CVODES) cost more than the reference
itself.  :class:`ReferenceRuns` forks one worker before the engines are
imported, which imports scipy there and runs every scenario's reference and
checks in order, sending each scenario's as soon as it is done
(:func:`xval.harness.isolation.send_part`); the comparison takes them in the
same order (:meth:`ReferenceRuns.get`).  The numbers are those the runs give
in the caller's process; a worker that dies costs only time: the scenarios it
did not send are run in the caller.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from xval.harness.controller import LQController
from xval.harness.reference_runs import REF_ATOL, REF_RTOL, run_cvodes, run_reference
from xval.harness.results import RunResult
from xval.harness.scenarios import Scenario
from xval.harness.simulate import RunConfig, max_gap
from xval.symbolic.model import CompiledModel

__all__ = ["ReferenceRuns", "reference_with_checks"]


def reference_with_checks(model: CompiledModel, controller: LQController | None, scenario: Scenario, cfg: RunConfig,
                          checks: bool) -> tuple[RunResult, dict[str, float] | None]:
    """The reference run of ``scenario`` and, with ``checks`` and a run that ended well, its checks.

    Returns
    -------
    (RunResult, dict or None)
        The run and ``{"convergence_rad", "cvodes_gap_rad", "cvodes_wall_s"}``:
        the largest gap to the run at tolerances ten times tighter (rad), to
        CVODES (rad), and CVODES's wall time (s).
    """
    ref = run_reference(model, controller, scenario, cfg)
    if not checks or ref.status != "ok":
        return ref, None
    tight = run_reference(model, controller, scenario, cfg, rtol=REF_RTOL / 10, atol=REF_ATOL / 10, name="reference-tight", dissipated_work=False)  # feeds only max_gap: no W_d
    cv = run_cvodes(model, controller, scenario, cfg)
    return ref, {"convergence_rad": max_gap(ref, tight), "cvodes_gap_rad": max_gap(ref, cv), "cvodes_wall_s": cv.wall_s}


def _all(model: CompiledModel, controller: LQController | None, scenarios: Sequence[Scenario], cfg: RunConfig, checks: bool) -> int:
    """The worker's job: every scenario's :func:`reference_with_checks`, each sent as it is done."""
    from xval.harness.isolation import send_part

    for s in scenarios:
        send_part((s.name, reference_with_checks(model, controller, s, cfg, checks)))
    return len(scenarios)


class ReferenceRuns:
    """Every scenario's reference run and checks, made in one worker (or, without one, here on demand).

    Parameters
    ----------
    model, controller : CompiledModel, LQController or None
    scenarios : sequence of Scenario
        In the order :meth:`get` will ask for them.
    cfg : RunConfig
        The reference's control period and budget.
    checks : bool
        Run the checks (the tighter run and CVODES) too.
    worker : bool
        Make them in a worker (False: each in :meth:`get`, in this process).
    """

    def __init__(self, model: CompiledModel, controller: LQController | None, scenarios: Sequence[Scenario], cfg: RunConfig,
                 checks: bool, worker: bool = True) -> None:
        from xval.harness.isolation import isolation_enabled, start_isolated

        self._args = (model, controller, cfg, checks)
        self._order = [s.name for s in scenarios]
        self._job: Any = start_isolated(_all, model, controller, list(scenarios), cfg, checks) if worker and isolation_enabled() else None

    def get(self, scenario: Scenario) -> tuple[RunResult, dict[str, float] | None]:
        """The reference run of the next scenario and its checks (see :func:`reference_with_checks`)."""
        from xval.harness.isolation import EngineFailed

        if not self._order or self._order[0] != scenario.name:
            raise RuntimeError(f"ReferenceRuns.get({scenario.name!r}): the scenarios come in the order {self._order}")
        self._order.pop(0)
        if self._job is not None:
            try:
                name, got = self._job.next_part()
                if name == scenario.name:
                    if not self._order:  # the last one: the worker has ended, reaped here
                        self._job.result()
                        self._job = None
                    return got  # type: ignore[no-any-return]
            except EngineFailed:  # the worker died or hung: this scenario and the rest are run here
                pass
            self._job.cancel()
            self._job = None
        model, controller, cfg, checks = self._args
        return reference_with_checks(model, controller, scenario, cfg, checks)

    def cancel(self) -> None:
        """Stop the worker if it still runs."""
        if self._job is not None:
            self._job.cancel()
