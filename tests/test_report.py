"""``harness.report.render``: the Markdown/HTML report of a run folder."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from harness.compare import CompareOptions, run_compare
from harness.report import render

SIMS = ("reference", "mujoco", "dart", "bullet")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, xval_cache_dir) -> Path:
    """One short comparison run (no MCAP, no render), shared by the tests."""
    out = tmp_path_factory.mktemp("report") / "run"
    run_compare(CompareOptions(out=out, mcap=False, render=False, static_states=20, duration=1.0))
    return out


@pytest.fixture(scope="module")
def rendered(run_dir: Path) -> tuple[Path, list[Path]]:
    return run_dir, render(run_dir)


def _copy(run_dir: Path, dst: Path) -> Path:
    shutil.copytree(run_dir, dst)
    for name in ("report.md", "report.html"):
        (dst / name).unlink(missing_ok=True)
    shutil.rmtree(dst / "plots", ignore_errors=True)
    return dst


def test_render_writes_files(rendered):
    run_dir, paths = rendered
    assert paths[0] == run_dir / "report.md" and paths[1] == run_dir / "report.html"
    for p in paths:
        assert p.is_file() and p.stat().st_size > 0
    pngs = [p for p in paths if p.suffix == ".png"]
    assert len(pngs) >= 5
    assert all(p.parent == run_dir / "plots" for p in pngs)
    assert all(p.read_bytes().startswith(b"\x89PNG\r\n\x1a\n") for p in pngs)
    # no leftover temporary files of the atomic writes
    assert not [p for p in run_dir.rglob(".*.tmp-*")]


def test_html_content(rendered):
    run_dir, _ = rendered
    page = (run_dir / "report.html").read_text(encoding="utf-8")
    assert page.count('<img src="data:image/png;base64,') >= 5
    # self-contained: no external stylesheet, script or image
    assert "<link" not in page and "<script" not in page and 'src="http' not in page
    for sim in SIMS:
        assert sim in page
    # the J'zz2 row of the paper check is highlighted as differing
    rows = [r for r in page.split("<tr") if "J&#x27;zz2" in r or "J'zz2" in r]
    assert rows, "no J'zz2 row"
    assert any(r.startswith(' class="bad"') and "differs" in r for r in rows)
    # a row that agrees is not highlighted
    ok_rows = [r for r in page.split("<tr") if "J&#x27;zz1" in r or "J'zz1" in r]
    assert ok_rows and not ok_rows[0].startswith(' class="bad"')
    assert "Open in Foxglove" in page


def test_markdown_summary(rendered):
    run_dir, _ = rendered
    md = (run_dir / "report.md").read_text(encoding="utf-8")
    assert "## Summary" in md
    assert "| simulator | status | agrees | verdict | integrator | timestep (s) | wall (s) |" in md
    for sim in SIMS:
        assert f"| `{sim}` | ok |" in md
    zz2 = [line for line in md.splitlines() if "J'zz2" in line]
    assert zz2 and "differs" in zz2[0]
    for name in ("figure4_lq_theta1_theta4.png", "error_vs_reference.png", "energy_residual.png", "passive_energy_drift.png", "pendulum_3d_lq.png"):
        assert f"](plots/{name})" in md


def test_render_is_deterministic(rendered):
    run_dir, paths = rendered
    before = {p.name: p.read_bytes() for p in paths}
    again = render(run_dir)
    assert [p.name for p in again] == [p.name for p in paths]
    for p in again:
        assert p.read_bytes() == before[p.name], f"{p.name} differs between two renderings"


def test_missing_npz_still_renders(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path / "run")
    (d / "lq" / "bullet.npz").unlink()
    (d / "passive" / "dart.npz").unlink()
    paths = render(d)
    page = (d / "report.html").read_text(encoding="utf-8")
    assert page.count('<img src="data:image/png;base64,') >= 5
    assert "bullet.npz missing" in page and "dart.npz missing" in page
    assert len([p for p in paths if p.suffix == ".png"]) >= 5


def test_no_reference_npz_still_renders(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path / "run")
    for scen in ("lq", "passive"):
        (d / scen / "reference.npz").unlink()
    render(d)
    page = (d / "report.html").read_text(encoding="utf-8")
    assert "3-D snapshot skipped" in page


def test_unavailable_engine_is_shown(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path / "run")
    report = json.loads((d / "report.json").read_text())
    reason = "dartpy is not installed (pip install dartpy)"
    report["engines"]["dart"] = {"status": "unavailable", "reason": reason, "settings": {}, "integrator": None, "timestep_s": None, "version": None, "wall_s": 0.0, "scenarios": {}, "verdict": {"agrees": False, "summary": "unavailable"}}
    report["static_check"].get("engines", {}).pop("dart", None)
    (d / "report.json").write_text(json.dumps(report))
    for scen in ("lq", "passive"):
        for name in ("dart", "lockstep-dart"):
            (d / scen / f"{name}.npz").unlink(missing_ok=True)
    render(d)
    page = (d / "report.html").read_text(encoding="utf-8")
    md = (d / "report.md").read_text(encoding="utf-8")
    assert '<span class="bad">unavailable</span>' in page
    assert reason in page and reason in md
    assert "| `dart` | **unavailable**" in md


def test_unloadable_description_skips_3d(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path / "run")
    report = json.loads((d / "report.json").read_text())
    report["robot"]["description"] = str(tmp_path / "no-such-robot.toml")
    (d / "report.json").write_text(json.dumps(report))
    paths = render(d)
    assert not (d / "plots" / "pendulum_3d_lq.png").exists()
    assert "3-D snapshot skipped" in (d / "report.md").read_text(encoding="utf-8")
    assert len([p for p in paths if p.suffix == ".png"]) == 4
