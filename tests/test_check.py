"""The static cross-check: committed models pass; corrupted copies fail naming the term and body."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from engine_helpers import DESCRIPTION, REPO, require_engine
from xval.harness.check import run_check
from xval.harness.check_result import CheckResult, format_table
from xval.harness.engines import ENGINES
from xval.symbolic.errors import DescriptionError

URDF = REPO / "urdf" / "scara_pendulum" / "scara_pendulum.urdf"
MJCF = REPO / "mjcf" / "scara_pendulum" / "scara_pendulum.xml"
ROD_IXX = 'ixx="1.325359400733194e-06"'
ROD_MASS = 'mass="0.10602875205865551"'


def _engine_param(name: str) -> object:
    return pytest.param(name, marks=getattr(pytest.mark, name))


def _copy_with(src: Path, dst: Path, old: str, new: str) -> Path:
    text = src.read_text()
    assert text.count(old) == 1, f"{old!r} not unique in {src}"
    dst.write_text(text.replace(old, new))
    return dst


@pytest.mark.parametrize("engine", [_engine_param(e) for e in ENGINES])
def test_committed_models_pass(engine: str) -> None:
    require_engine(engine)
    res = run_check(DESCRIPTION, engines=(engine,), n_states=1000, seed=0, tol=1e-12)
    r = res.engines[engine]
    assert r.available and r.ok, format_table(res)
    assert r.verdict == "ok"
    assert set(r.errors) == {"M", "C qd", "G", "T", "U"}
    assert max(r.errors.values()) <= 1e-12
    assert r.n_energy_states == 1000
    assert [b.body for b in r.bodies] == ["link1", "link2", "link3", "rod"]
    assert res.ok


@pytest.mark.parametrize("engine", [_engine_param(e) for e in ("dart", "bullet")])
def test_corrupted_urdf_inertia_names_body_and_m(engine: str, tmp_path: Path) -> None:
    """Rod ixx +10 % in a copy of the URDF: M (and C qd, T) off, the rod's inertia named."""
    require_engine(engine)
    bad = _copy_with(URDF, tmp_path / "bad.urdf", ROD_IXX, f'ixx="{1.325359400733194e-06 * 1.1!r}"')
    res = run_check(DESCRIPTION, engines=(engine,), n_states=200, urdf=bad)
    r = res.engines[engine]
    assert not res.ok and r.ok is False
    assert "M" in r.off_terms
    assert "G" not in r.off_terms  # gravity does not see an inertia
    assert [(b["body"], b["quantity"]) for b in r.off_bodies] == [("rod", "inertia")]
    assert "M" in r.verdict and "rod" in r.verdict
    assert r.model_path == str(bad)
    table = format_table(res)
    assert "rod inertia" in table and "FAILED" in table


def test_unobservable_inertia_is_caught_by_read_back(tmp_path: Path) -> None:
    """link1 turns about z only, so its ixx never enters M: the dynamics pass, the read-back names it."""
    require_engine("dart")
    bad = _copy_with(URDF, tmp_path / "bad.urdf", 'ixx="0.004"', 'ixx="0.0044"')
    r = run_check(DESCRIPTION, engines=("dart",), n_states=100, urdf=bad).engines["dart"]
    assert r.off_terms == []
    assert not r.ok
    assert [(b["body"], b["quantity"]) for b in r.off_bodies] == [("link1", "inertia")]


@pytest.mark.mujoco
def test_wrong_mass_in_mjcf_flags_g_and_m(tmp_path: Path) -> None:
    require_engine("mujoco")
    bad = _copy_with(MJCF, tmp_path / "bad.xml", ROD_MASS, f'mass="{0.10602875205865551 * 1.1!r}"')
    res = run_check(DESCRIPTION, n_states=200, mjcf=bad)
    assert list(res.engines) == ["mujoco"]  # an MJCF alone checks the engine that reads it
    r = res.engines["mujoco"]
    assert not r.ok
    assert {"M", "G"} <= set(r.off_terms)
    assert ("rod", "mass") in [(b["body"], b["quantity"]) for b in r.off_bodies]
    assert "rod" in r.verdict and "G" in r.verdict and "M" in r.verdict


def test_missing_engine_reported_unavailable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "dartpy", None)  # import dartpy now raises ImportError
    monkeypatch.delenv("CI", raising=False)
    res = run_check(DESCRIPTION, engines=("dart",), n_states=10)
    r = res.engines["dart"]
    assert not r.available and r.ok is None
    assert r.install == "pip install dartpy"
    assert r.verdict.startswith("unavailable")
    assert res.ok  # not counted off CI
    assert "pip install dartpy" in format_table(res)
    monkeypatch.setenv("CI", "true")
    res = run_check(DESCRIPTION, engines=("dart",), n_states=10)
    assert not res.ok and res.ci


@pytest.mark.parametrize("engine", [_engine_param(e) for e in ("mujoco", "dart", "bullet")])
def test_broken_model_file_raises_description_error(engine: str, tmp_path: Path) -> None:
    require_engine(engine)
    kw = {"mjcf": tmp_path / "x.xml"} if engine == "mujoco" else {"urdf": tmp_path / "x.urdf"}
    path = next(iter(kw.values()))
    path.write_text("<robot name='x'><link name='a'")  # truncated XML
    with pytest.raises(DescriptionError):
        run_check(DESCRIPTION, engines=(engine,), n_states=5, **kw)
    with pytest.raises(DescriptionError):
        run_check(DESCRIPTION, engines=(engine,), n_states=5, **{k: tmp_path / "missing" for k in kw})


def test_to_dict_round_trips_through_json(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    engines: tuple[str, ...] = ("mujoco",)
    try:
        require_engine("mujoco")
    except pytest.skip.Exception:
        engines = ()
    monkeypatch.setitem(sys.modules, "pybullet", None)
    monkeypatch.delenv("CI", raising=False)
    res = run_check(DESCRIPTION, engines=engines + ("bullet",), n_states=20, n_energy_states=5)
    assert isinstance(res, CheckResult)
    d = res.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text) == d
    assert d["engines"]["bullet"]["available"] is False
    if engines:
        m = d["engines"]["mujoco"]
        assert m["n_energy_states"] == 5 and m["verdict"] == "ok"
        assert len(m["bodies"][0]["got"]["inertia"]) == 3
        assert any("first 5 of 20" in n for n in d["notes"])


@pytest.mark.dart
def test_renamed_joint_raises_description_error(tmp_path: Path) -> None:
    require_engine("dart")
    text = URDF.read_text().replace('name="theta4"', 'name="spin"')
    bad = tmp_path / "renamed.urdf"
    bad.write_text(text)
    with pytest.raises(DescriptionError, match="theta4"):
        run_check(DESCRIPTION, engines=("dart",), n_states=5, urdf=bad)
