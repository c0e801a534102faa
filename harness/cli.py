"""The ``xval`` command line.

Exit codes: 0 when everything agrees within tolerance, 1 for a discrepancy
or a regression, 2 for bad input or usage.  User errors print one message,
never a traceback.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import click

from symbolic.errors import UsageError, XvalError

SIMULATORS = ("reference", "mujoco", "dart", "bullet")
#: Longest simulated time a run may ask for (s): the run keeps every control instant in memory.
MAX_DURATION_S = 3600.0
INTEGRATORS = ("euler", "implicitfast", "rk4")


def _default_robot() -> Path:
    from symbolic.model import DEFAULT_ROBOT

    return DEFAULT_ROBOT


def _split(value: str, allowed: tuple[str, ...], what: str) -> tuple[str, ...]:
    items = tuple(v.strip() for v in value.split(",") if v.strip())
    if not items:
        raise click.BadParameter(f"expected a comma-separated list of {what}: {', '.join(allowed)}")
    for v in items:
        if v not in allowed:
            raise click.BadParameter(f"unknown {what[:-1]} {v!r}; choose from {', '.join(allowed)}")
    if len(set(items)) != len(items):
        raise click.BadParameter(f"each {what[:-1]} may be named once")
    return items


def _writable_folder(path: Path) -> Path:
    """Check that the run folder's parent can be written (exit 2 otherwise)."""
    parent = path.resolve().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".xval-write-test-"):
            pass
    except OSError as exc:
        raise UsageError(f"output folder {path} cannot be written ({exc.strerror or exc}); choose another with --out") from None
    if path.exists() and not path.is_dir():
        raise UsageError(f"--out {path} is a file; give a folder")
    return path


class _Progress:
    """A progress bar on stderr for runs longer than a second."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.enabled = enabled and total > 0
        self.bar = click.progressbar(length=total, label="xval", file=sys.stderr, show_pos=True, item_show_func=lambda s: s) if self.enabled else None
        if self.bar is not None:
            self.bar.__enter__()

    def __call__(self, msg: str) -> None:
        if self.bar is not None:
            self.bar.update(1, msg)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="xval")
def cli() -> None:
    """xval: cross-validate a symbolic robot model against MuJoCo, DART and Bullet.

    \b
    Examples:
      xval compare                       # the default comparison (the README's main job)
      xval derive --json                 # base parameters and the paper check
      xval check --urdf my_robot.urdf    # static M and h agreement for your own model
      xval report reports/latest         # re-render a run's report
    """


@cli.command()
@click.argument("robot", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--rebuild", is_flag=True, help="Ignore the cache and derive again.")
def derive(robot: Path | None, as_json: bool, rebuild: bool) -> None:
    """Derive the symbolic model: base parameters, paper check and timings.

    \b
    Examples:
      xval derive
      xval derive symbolic/robots/scara_pendulum_paper.toml --json
    """
    from symbolic.model import load_model
    from symbolic.paper_check import paper_check

    robot = robot or _default_robot()
    model = load_model(robot, rebuild=rebuild)
    meta = model.meta
    checks = paper_check(robot)
    t = meta.get("timings_s", {})
    timings = {
        "cache": "hit" if meta["cache_hit"] else "miss",
        "this_run_s": t.get("warm_load", t.get("total")),
        "derivation_s": t.get("derivation"),
        "code_generation_s": (t.get("casadi_functions") or 0) + (t.get("c_generation") or 0),
        "compilation_s": t.get("c_compilation"),
        "detail": t,
    }
    out: dict[str, Any] = {
        "robot": meta["name"],
        "description": str(robot),
        "base_parameters": [{"name": p["name"], "expression": p["expression"], "value": p["value"], "kind": p["kind"]} for p in meta["base_parameters"]],
        "n_base": meta["n_base"],
        "n_base_inertial": meta["n_base_inertial"],
        "regressor_rank": meta["regressor_rank"],
        "regressor_rank_general": meta["regressor_rank_general"],
        "n_base_general": meta["n_base_general"],
        "base_model_reproduction": meta["base_model_reproduction"],
        "eliminated": meta["eliminated"],
        "backend": model.backend,
        "fallback_reason": meta.get("fallback_reason", ""),
        "timings_s": timings,
        "paper_check": [{k: c[k] for k in ("name", "printed", "derived", "agrees", "difference")} for c in checks],
    }
    if as_json:
        click.echo(json.dumps(out, indent=1))
        return
    click.echo(f"{meta['name']}: {meta['n_base']} base parameters ({meta['n_base_inertial']} inertial)")
    click.echo(f"  confirmed numerically (QR of the stacked regressor over random states): base columns have rank "
               f"{meta['regressor_rank']} of {meta['n_base_inertial']}; without the zero pattern the standard regressor has rank "
               f"{meta['regressor_rank_general']} and the grouping rules give {meta['n_base_general']}")
    w = max(len(p["name"]) for p in meta["base_parameters"])
    for p in meta["base_parameters"]:
        click.echo(f"  {p['name']:<{w}} = {p['expression']:<48} = {p['value']:.10g}")
    rep = meta["base_model_reproduction"]
    click.echo(f"base-parameter model vs full model: max relative difference {rep['max_rel_error']:.1e} over {rep['states']} random states")
    if checks:
        click.echo("\npaper check (Table 3 / eq. 7 as printed, against the derivation):")
        for c in checks:
            mark = "agrees " if c["agrees"] else "DIFFERS"
            click.echo(f"  {mark} {c['name']:<6} printed {c['printed']}")
            if not c["agrees"]:
                click.echo(f"          {'':<6} derived {c['derived']}   ({c['difference']})")
    click.echo(f"\nbackend: {model.backend}" + (f" ({meta['fallback_reason']})" if meta.get("fallback_reason") else ""))
    d = timings
    click.echo(f"cache {d['cache']} ({(d['this_run_s'] or 0) * 1e3:.1f} ms this run); derivation {d['derivation_s']:.2f} s, "
               f"code generation {d['code_generation_s']:.2f} s, compilation {(d['compilation_s'] or 0):.2f} s when built")


@cli.command()
@click.argument("robot", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--urdf", type=click.Path(dir_okay=False, path_type=Path), help="Check your own URDF (DART and Bullet) against the description.")
@click.option("--mjcf", type=click.Path(dir_okay=False, path_type=Path), help="Check your own MJCF (MuJoCo) against the description.")
@click.option("--engines", "engines_opt", default=None, help="Comma-separated engines (mujoco,dart,bullet).")
@click.option("--states", default=1000, show_default=True, type=click.IntRange(min=1), help="Random states.")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--tol", default=1e-12, show_default=True, type=click.FloatRange(min=0.0), help="Relative tolerance.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
@click.option("--linearization/--no-linearization", default=True, show_default=True, help="Also compare the discrete (A, B) at the operating point with MuJoCo's mjd_transitionFD and finite differences of one DART and Bullet step.")
def check(robot: Path | None, urdf: Path | None, mjcf: Path | None, engines_opt: str | None, states: int, seed: int, tol: float, as_json: bool, linearization: bool) -> None:
    """Static cross-check: M(q) and h(q, qd) of every engine against the symbolic model.

    \b
    Examples:
      xval check
      xval check --urdf my_copy.urdf --json
    """
    from harness.check import format_table, run_check

    engines = _split(engines_opt, ("mujoco", "dart", "bullet"), "engines") if engines_opt else None
    res = run_check(robot or _default_robot(), engines=engines, n_states=states, seed=seed, tol=tol, urdf=urdf, mjcf=mjcf)
    lin = None
    if linearization and urdf is None and mjcf is None:
        from harness.linearization_check import format_summary, run_linearization_check

        lin = run_linearization_check(robot or _default_robot(), engines=[e for e in (engines or ("mujoco", "dart", "bullet")) if res.engines.get(e) is not None and res.engines[e].available])
    if as_json:
        out = res.to_dict()
        if lin is not None:
            out["linearization"] = lin
        click.echo(json.dumps(out, indent=1))
    else:
        click.echo(format_table(res))
        if lin is not None:
            click.echo("\n" + format_summary(lin))
    sys.exit(0 if res.ok else 1)


@cli.command()
@click.argument("robot", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--engines", "engines_opt", default=",".join(SIMULATORS), show_default=True, help="Comma-separated simulators.")
@click.option("--scenario", "scenario_opt", default="lq,passive", show_default=True, help="Comma-separated scenarios from harness/scenarios.toml.")
@click.option("--duration", type=float, default=None, help="Override every scenario's duration (s, > 0).")
@click.option("--substeps", type=int, default=8, show_default=True, help="Engine steps per control period (engine step = dt / substeps).")
@click.option("--integrator", type=click.Choice(INTEGRATORS), default=None, help="MuJoCo's integrator (default: MuJoCo's own, euler).")
@click.option("--out", type=click.Path(path_type=Path), default=Path("reports/latest"), show_default=True, help="Run folder.")
@click.option("--baseline", type=click.Path(dir_okay=False, path_type=Path), default=None, help="report.json to compare with; exit 1 on a regression.")
@click.option("--timeout", type=float, default=None, help="Wall-clock budget per simulator run (s).")
@click.option("--no-mcap", is_flag=True, help="Do not write MCAP logs.")
@click.option("--mcap-engine-steps", is_flag=True, help="Also log every engine step in the MCAP files.")
@click.option("--static-states", type=click.IntRange(min=0), default=200, show_default=True, help="States of the static check in the report (0: skip).")
@click.option("--json", "as_json", is_flag=True, help="Print report.json to stdout instead of the summary.")
def compare(robot, engines_opt, scenario_opt, duration, substeps, integrator, out, baseline, timeout, no_mcap, mcap_engine_steps, static_states, as_json) -> None:
    """Run the scenarios on every simulator and report their discrepancies.

    \b
    Examples:
      xval compare                                   # defaults: all simulators, lq and passive
      xval compare --engines reference,mujoco --integrator rk4 --substeps 16
      xval compare --baseline reports/baseline.json  # exit 1 if anything regressed
    """
    from harness.compare import CompareOptions, run_compare
    from harness.scenarios import load_scenarios

    sims = _split(engines_opt, SIMULATORS, "simulators")
    scen_names = _split(scenario_opt, tuple(load_scenarios()), "scenarios")
    if substeps < 1:
        raise UsageError(f"--substeps must be a positive integer, got {substeps}")
    if duration is not None and not (0 < duration <= MAX_DURATION_S):
        raise UsageError(f"--duration must be a positive number of seconds up to {MAX_DURATION_S:g}, got {duration}")
    if timeout is not None and not (0 < timeout < float("inf")):
        raise UsageError(f"--timeout must be positive, got {timeout}")
    base = None
    if baseline is not None:
        from harness.baseline import load_baseline

        base = load_baseline(baseline)
    _writable_folder(out)
    robot = robot or _default_robot()
    total = len(scen_names) * len(sims) + (1 if static_states else 0)
    bar = _Progress(total, enabled=not as_json and sys.stderr.isatty())
    try:
        report = run_compare(
            CompareOptions(robot=robot, simulators=sims, scenarios=scen_names, duration=duration, substeps=substeps, integrator=integrator, out=out, timeout_s=timeout, mcap=not no_mcap, engine_steps=mcap_engine_steps, static_states=static_states, progress=bar)
        )
    finally:
        bar.close()
    code = 0 if report["agrees"] else 1
    regressions = []
    if base is not None:
        from harness.baseline import compare_to_baseline, format_regressions

        regressions = compare_to_baseline(report, base)
        if regressions:
            code = 1
    if as_json:
        click.echo(json.dumps(report, indent=1))
    else:
        click.echo(summary_table(report))
        if base is not None:
            from harness.baseline import format_regressions

            click.echo(format_regressions(regressions))
        click.echo(f"report: {out / 'report.html'}")
    sys.exit(code)


def summary_table(report: dict[str, Any]) -> str:
    """The terminal summary: one line per simulator."""
    rows = [("simulator", "status", "agrees", "max |q err| rad", "lock-step rad", "energy res J", "wall s")]
    for name, e in report["engines"].items():
        fmt = lambda v: "-" if v is None else f"{v:.2e}"  # noqa: E731
        rows.append((name, e["status"], "yes" if e["verdict"]["agrees"] else "NO", fmt(e["trajectory"]["max_abs_error_rad"]), fmt(e.get("lockstep_gap_rad")), fmt(e["energy"]["balance_residual_max_J"]), f"{e['wall_s']:.2f}"))
    widths = [max(len(str(r[i])) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    verdicts = [f"  {name}: {e['verdict']['summary']}" for name, e in report["engines"].items()]
    paper = report.get("paper_check", [])
    differing = [c["name"] for c in paper if not c.get("agrees")]
    tail = [f"paper check: {len(paper) - len(differing)}/{len(paper)} relations agree" + (f"; differs: {', '.join(differing)}" if differing else "")]
    tail.append("overall: " + ("all simulators agree" if report["agrees"] else "DISCREPANCY beyond tolerance"))
    return "\n".join(lines + [""] + verdicts + tail)


@cli.command()
@click.argument("run_dir", type=click.Path(file_okay=False, path_type=Path))
def report(run_dir: Path) -> None:
    """Re-render report.md and report.html from a run's report.json.

    \b
    Example:
      xval report reports/latest
    """
    from harness.report import render

    if not (run_dir / "report.json").is_file():
        raise UsageError(f"{run_dir} holds no report.json; give a folder written by `xval compare`")
    for p in render(run_dir):
        click.echo(str(p))


@cli.group()
def log() -> None:
    """Inspect MCAP logs."""


@log.command("summary")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
def log_summary(file: Path) -> None:
    """Topics, message counts and time range of an MCAP log, and a validity check.

    \b
    Example:
      xval log summary reports/latest/lq.mcap
    """
    from harness.mcap_log import format_summary, summarize

    if not file.is_file():
        raise UsageError(f"{file} does not exist")
    s = summarize(file)
    click.echo(format_summary(s))
    sys.exit(0 if s.get("ok", True) else 1)


@cli.command()
@click.argument("robot", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--engines", "engines_opt", default="mujoco,dart,bullet", show_default=True, help="Comma-separated engines.")
@click.option("--integrators", "integrators_opt", default=",".join(INTEGRATORS), show_default=True, help="MuJoCo's integrators (DART and Bullet have only semi-implicit Euler).")
@click.option("--substeps", "substeps_opt", default="1,2,4,8,16,32,64", show_default=True, help="Comma-separated engine steps per control period.")
@click.option("--scenario", "scenario_opt", default="lq,passive", show_default=True, help="Comma-separated scenarios.")
@click.option("--duration", type=float, default=None, help="Override every scenario's duration (s, > 0).")
@click.option("--jobs", type=int, default=None, help="Local worker processes (default: the CPU count).")
@click.option("--scheduler", default=None, help="Dask scheduler address tcp://HOST:PORT instead of the local pool.")
@click.option("--perturb", type=float, default=0.0, show_default=True, help="Monte Carlo: relative range of the inertial parameters (0.05 = ±5%).")
@click.option("--samples", type=int, default=4, show_default=True, help="Monte Carlo samples (with --perturb).")
@click.option("--seed", type=int, default=0, show_default=True, help="Monte Carlo seed.")
@click.option("--out", type=click.Path(path_type=Path), default=Path("reports/sweep"), show_default=True, help="Output folder.")
@click.option("--json", "as_json", is_flag=True, help="Print sweep.json to stdout.")
def sweep(robot, engines_opt, integrators_opt, substeps_opt, scenario_opt, duration, jobs, scheduler, perturb, samples, seed, out, as_json) -> None:
    """Convergence sweep: engines x integrators x step sizes x scenarios, fitted orders, Pareto view.

    \b
    Examples:
      xval sweep --jobs 2
      xval sweep --engines mujoco --integrators euler,rk4 --scenario passive --substeps 2,4,8,16
      xval sweep --scheduler tcp://127.0.0.1:8786 --perturb 0.05 --samples 4
    Exit 1 when a fitted order is outside its band or the Monte Carlo check disagrees.
    """
    from harness.scenarios import load_scenarios
    from harness.sweep import SweepOptions, orders_table, run_sweep

    engines = _split(engines_opt, ("mujoco", "dart", "bullet"), "engines")
    integrators = _split(integrators_opt, INTEGRATORS, "integrators")
    scen_names = _split(scenario_opt, tuple(load_scenarios()), "scenarios")
    try:
        subs = tuple(int(v) for v in substeps_opt.split(",") if v.strip())
    except ValueError:
        raise UsageError(f"--substeps expects comma-separated positive integers, got {substeps_opt!r}") from None
    if not subs or any(s < 1 for s in subs) or len(set(subs)) != len(subs):
        raise UsageError(f"--substeps expects distinct positive integers, got {substeps_opt!r}")
    if duration is not None and not (0 < duration <= MAX_DURATION_S):
        raise UsageError(f"--duration must be a positive number of seconds up to {MAX_DURATION_S:g}, got {duration}")
    if jobs is not None and jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {jobs}")
    if scheduler is not None and not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise UsageError(f"--scheduler expects an address like tcp://HOST:PORT, got {scheduler!r}")
    if not 0.0 <= perturb < 1.0:
        raise UsageError(f"--perturb must be in [0, 1), got {perturb}")
    if samples < 0:
        raise UsageError(f"--samples must be >= 0, got {samples}")
    _writable_folder(out)
    rep = run_sweep(SweepOptions(robot=robot, engines=engines, integrators=integrators, substeps=subs, scenarios=scen_names, duration=duration, jobs=jobs, scheduler=scheduler, perturb=perturb, samples=samples, seed=seed, out=out))
    if as_json:
        click.echo((out / "sweep.json").read_text())
    else:
        rows = orders_table(rep)
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        for r in rows:
            click.echo("  ".join(c.ljust(w) for c, w in zip(r, widths)))
        click.echo(f"cells: {rep['grid']['cells']}, failed: {len(rep['failed_cells'])}, diverged: {len(rep['diverged_cells'])}; {rep['timings_s']['total']:.1f} s")
        mc = rep.get("monte_carlo")
        if mc:
            w = mc["worst"]
            click.echo(f"monte carlo: {'all agree' if mc['agree'] else 'DISAGREEMENT'}; worst sample {w.get('sample')} max rel error {w.get('max_rel_error')} {w.get('error', '')}")
        click.echo(f"report: {out / 'sweep.html'}")
    sys.exit(0 if rep["ok"] else 1)


@cli.command()
@click.argument("robot", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--engines", "engines_opt", default="mujoco,dart,bullet", show_default=True, help="Comma-separated engines.")
@click.option("--model", "model_opt", default="both", show_default=True, help="dynamic (eq. 5), energy (eq. 1) or both.")
@click.option("--noise", "noise_opt", default="1e-5,1e-4,1e-3", show_default=True, help="Comma-separated noise levels (q in rad; tau relative to its rms); 0 alone skips the study.")
@click.option("--duration", type=float, default=10.0, show_default=True, help="Run length (s, > 0).")
@click.option("--out", type=click.Path(path_type=Path), default=Path("reports/latest"), show_default=True, help="Folder for identification.json and identification.html.")
@click.option("--json", "as_json", is_flag=True, help="Print identification.json to stdout instead of the summary.")
def identify(robot, engines_opt, model_opt, noise_opt, duration, out, as_json) -> None:
    """Identify the base parameters from each engine's data; exit 1 if any misses its declared tolerance.

    \b
    Examples:
      xval identify                                   # all engines, both models, noise study
      xval identify --engines mujoco --model dynamic --noise 0
    """
    from harness.identify import identify as run_identify

    engines = _split(engines_opt, ("mujoco", "dart", "bullet"), "engines")
    if model_opt not in ("dynamic", "energy", "both"):
        raise UsageError(f"--model must be dynamic, energy or both, got {model_opt!r}")
    try:
        noise = tuple(float(v) for v in noise_opt.split(",") if v.strip())
    except ValueError:
        raise UsageError(f"--noise must be comma-separated numbers, got {noise_opt!r}") from None
    if any(not (v >= 0 and v < float("inf")) for v in noise):
        raise UsageError(f"--noise levels must be finite and >= 0, got {noise_opt!r}")
    if not duration > 0:
        raise UsageError(f"--duration must be positive, got {duration}")
    _writable_folder(out)
    res = run_identify(robot or _default_robot(), engines, model_opt, tuple(v for v in noise if v > 0), out, duration=duration)
    if as_json:
        click.echo(json.dumps(res, indent=1, default=lambda o: o.item() if hasattr(o, "item") else str(o)))
    else:
        cn = res["condition_number"]
        click.echo(f"excitation: cond {cn['before']:.3g} -> {cn['after']:.3g}")
        for e, r in res["engines"].items():
            for m in ("dynamic", "energy"):
                if m in r:
                    nc = res["negative_control"][e][m]
                    click.echo(f"{e:7s} {m:8s} max error {r[m]['max_abs_error']:.2e} (tol {r[m]['tolerance']:g}) {'ok' if r[m]['within_tolerance'] else 'FAIL'}"
                               f"  negative control: residual x{nc['without_MXR2']['residual_ratio']:.3g} without MXR2, x{nc['ZZR2_printed']['residual_ratio']:.3g} printed ZZR2")
        for e, why in res["unavailable"].items():
            click.echo(f"{e:7s} unavailable: {why}")
        click.echo(f"identification: {out / 'identification.json'}")
    if (out / "report.json").is_file():  # a compare run: add the section to its report
        from harness.report import render

        render(out)
    sys.exit(0 if res["ok"] else 1)


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the CLI, turning user errors into a message and exit code 2."""
    try:
        cli.main(args=argv, prog_name="xval", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("interrupted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(2)
    except XvalError as exc:
        click.echo(f"xval: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        click.echo("xval: interrupted; no partial files were left under their final names", err=True)
        sys.exit(130)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    sys.exit(0)


if __name__ == "__main__":
    main()
