"""``xval derive`` and ``xval check``: the symbolic model, and every engine's M and h against it.

Registered on the one :data:`xval.harness.cli.cli` group when :mod:`xval.harness.cli` is imported.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from xval.harness.cli import _ROBOT, _default_robot, _engine_list, _quiet, _reading, _split, cli
from xval.harness.defaults import CHECK_STATES, STATIC_TOLERANCE
from xval.harness.engines.registry import ENGINE_NAMES


@cli.command()
@click.argument("robot", required=False, type=_ROBOT)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@click.option("--rebuild", is_flag=True, help="Ignore the cache and derive again.")
@_reading
@_quiet
def derive(robot: Path | None, as_json: bool, rebuild: bool, quiet: bool = False) -> None:
    """Derive the symbolic model: base parameters, paper check and timings.

    \b
    Examples:
      xval derive
      xval derive symbolic/robots/scara_pendulum_paper.toml --json
    """
    from xval.symbolic.model import load_model
    from xval.symbolic.paper_check import paper_check

    from xval.harness.progress import Progress, wanted

    robot = robot or _default_robot()
    with Progress("derive", enabled=wanted(quiet)) as progress:
        progress(f"{robot.name}: deriving or loading the cached model")
        model = load_model(robot, rebuild=rebuild)
        meta = model.meta
        progress("paper check")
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
        "vector_kernels": meta.get("vector_kernels", {}),
        "timings_s": timings,
        "paper_check": [{k: c[k] for k in ("name", "printed", "derived", "agrees", "difference", "finding", "like_for_like")} for c in checks],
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
        lfl = checks[0]["like_for_like"]
        on = f" on the like-for-like description {lfl}" if lfl != robot.name else ""
        click.echo(f"\npaper check (the relations as printed, against the derivation{on}):")
        for c in checks:
            mark = "agrees " if c["agrees"] else "DIFFERS"
            click.echo(f"  {mark} {c['name']:<6} printed {c['printed']}")
            if not c["agrees"]:
                click.echo(f"          {'':<6} derived {c['derived']}   ({c['difference']})")
                if c["finding"]:
                    click.echo(f"          {'':<6} {c['finding']}")
    click.echo(f"\nbackend: {model.backend}" + (f" ({meta['fallback_reason']})" if meta.get("fallback_reason") else ""))
    vk = meta.get("vector_kernels") or {}
    if vk.get("used"):
        click.echo(f"batches: {vk['used']} kernels, {vk['lanes']} states at a time, for {', '.join(sorted(vk['used_functions']))}")
    elif model.backend == "c":
        click.echo("batches: one state at a time (no vector kernels on this CPU or build)")
    d = timings
    click.echo(f"cache {d['cache']} ({(d['this_run_s'] or 0) * 1e3:.1f} ms this run); derivation {d['derivation_s']:.2f} s, "
               f"code generation {d['code_generation_s']:.2f} s, compilation {(d['compilation_s'] or 0):.2f} s when built")


@cli.command()
@click.argument("robot", required=False, type=_ROBOT)
@click.option("--urdf", type=_ROBOT, help=f"Check your own URDF ({_engine_list('urdf')}) against the description, and diff it link by link (exit 1 on a difference).")
@click.option("--mjcf", type=click.Path(dir_okay=False, path_type=Path), help=f"Check your own MJCF ({_engine_list('mjcf')}) against the description, and diff it link by link (exit 1 on a difference).")
@click.option("--engines", "engines_opt", default=None, help=f"Comma-separated engines ({','.join(ENGINE_NAMES)}; default all).")
@click.option("--states", default=CHECK_STATES, show_default=True, type=click.IntRange(min=1), help="Random states.")
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--tol", default=STATIC_TOLERANCE, show_default=True, type=click.FloatRange(min=0.0), help="Relative tolerance.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
@click.option("--linearization/--no-linearization", default=True, show_default=True, help="Also compare each engine's discrete (A, B) of one step at the operating point and its holding torque with the symbolic model's (exit 1 beyond the declared tolerance).")
@click.option("--junit", type=click.Path(path_type=Path), default=None, help="Also write the checks as JUnit XML for CI (one test case per engine and term).")
@click.option("--diff/--no-diff", "model_diff", default=True, show_default=True, help="With --urdf/--mjcf, also read that file into xval's form and diff it against ROBOT link by link.")
@_reading
@_quiet
def check(robot: Path | None, urdf: Path | None, mjcf: Path | None, engines_opt: str | None, states: int, seed: int, tol: float, as_json: bool, linearization: bool, junit: Path | None, model_diff: bool = True, quiet: bool = False) -> None:
    """Static cross-check: M(q) and h(q, qd) of every engine against the symbolic model.

    \b
    Examples:
      xval check
      xval check --urdf my_copy.urdf --json
      xval check my_robot.urdf --mjcf my_robot.xml   # a second model of the same robot, link by link
      xval check erd:ur5_robot                       # a real robot of the robots extra (xval robots lists them)
    """
    from xval.harness.check import run_check
    from xval.harness.check_result import format_table

    from xval.harness.ci_outputs import prepare, publish_check

    engines = _split(engines_opt, ENGINE_NAMES, "engines") if engines_opt else None
    from xval.harness.progress import Progress, wanted

    ci = prepare(junit)
    with_lin = linearization and urdf is None and mjcf is None
    with Progress("check", total=2 if with_lin else 1, enabled=wanted(quiet)) as progress:
        progress(f"static M and h on {states} states: {', '.join(engines or ENGINE_NAMES)}")
        res = run_check(robot or _default_robot(), engines=engines, n_states=states, seed=seed, tol=tol, urdf=urdf, mjcf=mjcf, model_diff=model_diff)
        lin = None
        if with_lin:
            from xval.harness.linearization_check import format_summary, linearization_ok, run_linearization_check

            progress("linearization (A, B) and holding torque")
            lin = run_linearization_check(robot or _default_robot(), engines=[e for e in (engines or ENGINE_NAMES) if res.engines.get(e) is not None and res.engines[e].available])
    if as_json:
        out = res.to_dict()
        if lin is not None:
            out["linearization"] = lin
        click.echo(json.dumps(out, indent=1))
    else:
        click.echo(format_table(res))
        if lin is not None:
            click.echo("\n" + format_summary(lin))
    lin_failed = lin is not None and not linearization_ok(lin)  # a failed engine or one beyond the declared tolerance
    publish_check(ci, res, lin, res.ok and not lin_failed)
    sys.exit(0 if res.ok and not lin_failed else 1)
