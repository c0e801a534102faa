"""Identification of the base parameters from engine data (issue 7).

One 10 s excitation run per engine (module fixture, no noise study beyond one
level); the CLI tests reuse the memoised excitation.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine_helpers import require_engine

ENGINES = ("mujoco", "dart", "bullet")


@pytest.fixture(scope="module")
def ident(pendulum_model, tmp_path_factory):
    from harness.engines import available_engines
    from harness.identify import identify

    engines = available_engines()
    if not engines:
        pytest.skip("no engine importable")
    out = tmp_path_factory.mktemp("ident")
    return identify(engines=engines, model="both", noise=(1e-4,), out=out), out


@pytest.mark.parametrize("engine", [pytest.param(e, marks=getattr(pytest.mark, e)) for e in ENGINES])
def test_noise_free_estimates_within_declared_tolerance(ident, engine):
    require_engine(engine)
    res, _ = ident
    r = res["engines"][engine]
    for m in ("dynamic", "energy"):
        tol = res["tolerances"][engine][m]
        errs = {k: v for k, v in r[m]["relative_error"].items() if v is not None}
        assert max(abs(v) for v in errs.values()) <= tol, (engine, m, errs)
    assert r["energy"]["not_identifiable"] == ["V1", "V2"]   # friction is not in H


@pytest.mark.parametrize("engine", [pytest.param(e, marks=getattr(pytest.mark, e)) for e in ENGINES])
def test_energy_and_dynamic_models_agree(ident, engine):
    require_engine(engine)
    res, _ = ident
    agree = res["agreement"][engine]["max"]
    assert agree <= res["tolerances"][engine]["dynamic"] + res["tolerances"][engine]["energy"]


@pytest.mark.parametrize("engine", [pytest.param(e, marks=getattr(pytest.mark, e)) for e in ENGINES])
def test_negative_control_fails_as_expected(ident, engine):
    require_engine(engine)
    res, _ = ident
    nc = res["negative_control"][engine]["dynamic"]
    assert nc["without_MXR2"]["residual_ratio"] >= 100
    assert nc["ZZR2_printed"]["residual_ratio"] >= 100
    # and the other estimates go wrong by far more than the tolerance
    assert nc["ZZR2_printed"]["max_abs_error"] > 1e3 * res["tolerances"][engine]["dynamic"]
    assert nc["without_MXR2"]["max_abs_error"] > 1e3 * res["tolerances"][engine]["dynamic"]


def test_condition_number_improves_and_files_are_written(ident):
    res, out = ident
    assert res["condition_number"]["after"] < res["condition_number"]["before"]
    data = json.loads((out / "identification.json").read_text())
    some = next(iter(data["engines"]))
    assert set(data["engines"][some]["dynamic"]["estimates"]) == set(data["true_values"])
    assert "relative_error" in data["engines"][some]["dynamic"] and "std" in data["engines"][some]["dynamic"]
    assert "data:image/png;base64," in (out / "identification.html").read_text()
    study = data["noise_study"][some]["dynamic"]["0.0001"]
    assert np.isfinite(study["max_abs_mean_error"])


def _exit_code(argv):
    from harness.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    return exc.value.code


@pytest.mark.mujoco
def test_cli_exit_codes(ident, tmp_path, monkeypatch):
    require_engine("mujoco")
    out = str(tmp_path / "o")
    assert _exit_code(["identify", "--engines", "mujoco", "--model", "dynamic", "--noise", "0", "--out", out]) == 0
    assert (tmp_path / "o" / "identification.json").is_file()
    import harness.identify as ident_mod

    monkeypatch.setitem(ident_mod.TOLERANCES, "mujoco", {"dynamic": 1e-30, "energy": 1e-30})
    assert _exit_code(["identify", "--engines", "mujoco", "--model", "dynamic", "--noise", "0", "--out", out]) == 1


@pytest.mark.parametrize("argv", [["--model", "kinetic"], ["--noise", "x"], ["--noise", "-1"], ["--engines", "ode"], ["--duration", "0"]])
def test_cli_bad_options_exit_2(argv, tmp_path):
    assert _exit_code(["identify", *argv, "--out", str(tmp_path / "o")]) == 2
