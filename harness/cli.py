"""The ``xval`` command line.

Exit codes: 0 when everything agrees within tolerance, 1 for a discrepancy
or a regression, 2 for bad input or usage.  User errors print one message,
never a traceback.

This module holds the group, the options several commands share and
:func:`main`; the commands live by kind in :mod:`xval.harness.cli_check`
(derive, check), :mod:`xval.harness.cli_runs` (compare, report, view) and
:mod:`xval.harness.cli_studies` (sweep, identify, robots, log), each
registering on :data:`cli` when this module imports it.
"""

from __future__ import annotations

import sys
from pathlib import Path

from xval.harness.interrupts import finished, guard_startup, started, stop_status

if __name__ == "__main__" or Path(sys.argv[0]).name == "xval":
    # the command itself (``python -m xval.harness.cli``, the ``xval`` script): a Ctrl-C
    # (SIGTERM) while the modules below import exits 130 (143) with one line (harness.interrupts)
    guard_startup()

from typing import TYPE_CHECKING, Any  # noqa: E402

import click  # noqa: E402

if TYPE_CHECKING:
    from collections.abc import Callable

from xval.symbolic.errors import XvalError  # noqa: E402

from xval.harness.errors import UsageError  # noqa: E402
from xval.harness.engines.registry import ENGINE_NAMES, engine_spec, engines_loading  # noqa: E402


def _engine_list(fmt: str | None = None) -> str:
    """The engines (of one model format), as pages name them: "MuJoCo, DART and Bullet"."""
    labels = [engine_spec(e).label for e in (engines_loading(fmt) if fmt else ENGINE_NAMES)]  # type: ignore[arg-type]
    return labels[0] if len(labels) == 1 else ", ".join(labels[:-1]) + " and " + labels[-1]


def _integrators(value: str | None, engines: tuple[str, ...]) -> dict[str, str]:
    """Parse ``--integrator``: ``ENGINE=NAME`` items, or a bare NAME for every chosen engine that has it.

    Raises UsageError naming the engines' integrators when an item matches none.
    """
    out: dict[str, str] = {}
    if not value:
        return out
    for item in (v.strip() for v in value.split(",") if v.strip()):
        if "=" in item:
            eng, name = (x.strip() for x in item.split("=", 1))
            if eng not in ENGINE_NAMES:
                raise UsageError(f"--integrator {item}: unknown engine {eng!r}; choose from {', '.join(ENGINE_NAMES)}")
            if name not in engine_spec(eng).integrator_names:
                raise UsageError(f"--integrator {item}: {eng} has no integrator {name!r}; it has {', '.join(engine_spec(eng).integrator_names)}")
            out[eng] = name
            continue
        having = [e for e in engines if item in engine_spec(e).integrator_names]
        if not having:
            offers = "; ".join(f"{e}: {', '.join(engine_spec(e).integrator_names)}" for e in engines) or "no engine chosen"
            raise UsageError(f"--integrator {item}: none of the chosen engines has it ({offers})")
        for e in having:
            out.setdefault(e, item)
    return out


def _default_robot() -> Path:
    from xval.symbolic.model import DEFAULT_ROBOT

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
    """Check before any work that xval may write the run folder, and hold its lock for this command (exit 2 otherwise).

    Refused: ``/``, home, the current or project folder and their parents, a
    parent that cannot be written, a folder another xval run is writing, and
    a non-empty folder xval did not write (see harness/run_folder.py).
    """
    from xval.harness.run_folder import claim, release

    claim(path)
    ctx = click.get_current_context(silent=True)
    if ctx is not None:
        ctx.call_on_close(lambda: release(path))
    return path


class _RobotPath(click.Path):
    """A robot file, or ``erd:NAME`` for a real robot of the installed robot data (``xval robots`` lists them)."""

    name = "ROBOT"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        from xval.harness.robot_library import is_library_name, resolve

        if isinstance(value, str) and is_library_name(value):
            return resolve(value)  # RobotDataUnavailable / UnknownRobot: one line, exit 2
        return super().convert(value, param, ctx)


#: A ROBOT argument: a description TOML, a URDF, an MJCF, or erd:NAME.
_ROBOT = _RobotPath(dir_okay=False, path_type=Path)

#: The ``--quiet`` option of every long-running command.
_quiet = click.option("--quiet", "-q", is_flag=True, help="No progress line on stderr (it is shown only on a terminal anyway).")


def _set_reading(ctx: click.Context, param: click.Parameter, value: object) -> object:
    """Record --floating-base / --mimic for every URDF/MJCF file this process reads."""
    import dataclasses

    from xval.symbolic.read_options import read_options, set_read_options

    if value is not None:
        set_read_options(dataclasses.replace(read_options(), **{str(param.name): value}))
    return value


def _set_package_dirs(dirs: tuple[Path, ...]) -> tuple[Path, ...]:
    """Record --package-dir for every 3-D scene this process (and its forked workers) writes."""
    from xval.harness.export.source_copy import set_package_dirs

    set_package_dirs(dirs)
    return dirs


def _reading(f: Callable) -> Callable:
    """The options that say what a URDF/MJCF file cannot: a free root, and how to read mimic joints."""
    f = click.option("--mimic", type=click.Choice(["refuse", "independent"]), default=None, expose_value=False, callback=_set_reading, is_eager=True,
                     help="URDF <mimic> joints: refuse the file (default) or read each as a joint of its own (its coupling is a constraint, outside M and h).")(f)
    return click.option("--floating-base", "floating_base", is_flag=True, default=None, expose_value=False, callback=_set_reading, is_eager=True,
                        help="Make the root link of a URDF/MJCF free (6-DOF floating base), as legged robots and humanoids are.")(f)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="xval")
def cli() -> None:
    """xval: cross-validate a robot model: a symbolic derivation against MuJoCo, DART, Bullet, Pinocchio and Drake.

    \b
    Examples:
      xval compare                       # the default comparison (the README's main job)
      xval derive --json                 # base parameters and the paper check
      xval check --urdf my_robot.urdf    # static M and h agreement for your own model
      xval report reports/latest         # re-render a run's report
    """


# The commands register themselves on ``cli`` when their modules are imported
# (after the group and the shared options above, which they import).
from xval.harness import cli_check, cli_runs, cli_studies  # noqa: E402,F401


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the CLI, turning user errors into a message and exit code 2."""
    try:
        started()  # from here a Ctrl-C (or SIGTERM) is a KeyboardInterrupt, which the command handles
        _run(argv)
    except KeyboardInterrupt:  # a Ctrl-C that reaches us while exiting (a latched one re-raised in cleanup)
        sys.exit(stop_status()[0])
    finally:
        finished()
        _no_collection_at_exit()


def _no_collection_at_exit() -> None:
    """Take every live object out of the cyclic GC's reach before the interpreter shuts down.

    At shutdown CPython runs full collections over every tracked object while
    it tears the modules down: with sympy, CasADi, matplotlib and five engines
    loaded that was 0.4 s of a warm ``xval compare``'s 3.5 s
    (``benchmarks/bench_compare.py``), spent on garbage of a process that is
    ending.  Every atexit handler and ``weakref.finalize`` still runs, and
    the standard streams are still flushed; every file xval writes is closed
    (and renamed into place) before the command returns.
    """
    import gc

    gc.freeze()


def _run(argv: list[str] | None) -> None:
    try:
        cli.main(args=argv, prog_name="xval", standalone_mode=False)
    except click.exceptions.Abort:
        code, word = stop_status()
        click.echo(word, err=True)
        sys.exit(code)
    except click.ClickException as exc:
        exc.show()
        sys.exit(2)
    except XvalError as exc:
        click.echo(f"xval: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        _stopped()
    except ImportError as exc:
        if not isinstance(exc.__context__, KeyboardInterrupt):
            raise
        # Ctrl-C inside an import surfaces as "initialization failed": it is still an interruption
        _stopped()
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    sys.exit(0)


def _stopped() -> None:
    """A Ctrl-C or a SIGTERM stopped the command: one line, exit 130 or 143."""
    code, word = stop_status()
    click.echo(f"xval: {word}; no partial files were left under their final names", err=True)
    sys.exit(code)


if __name__ == "__main__":
    # Run as ``python -m``, this file is ``__main__``; the command modules
    # registered on the group of the module ``xval.harness.cli``, so run its main.
    from xval.harness.cli import main as _main

    _main()
