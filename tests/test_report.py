"""``xval.harness.report.render``: the Markdown/HTML report of a run folder."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from xval.harness.compare import CompareOptions, run_compare
from xval.harness.report import render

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
    # per scenario its joint angles; error and residual over both; the drift of the energy-conserving one; the 3-D snapshot
    assert sorted(p.name for p in pngs) == sorted(["joint_angles_lq.png", "joint_angles_passive.png", "error_vs_reference.png", "energy_residual.png", "energy_drift_passive.png", "snapshot_3d_lq.png"])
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
    # numbers sit in right-aligned cells (which the stylesheet keeps from wrapping), tables scroll in their own box
    assert '<td style="text-align:right">' in page and "white-space:nowrap" in page
    assert page.count('<div class="table-box">') == page.count("<table>") > 5


def test_markdown_summary(rendered):
    run_dir, _ = rendered
    md = (run_dir / "report.md").read_text(encoding="utf-8")
    assert "## Summary" in md
    assert "| simulator | status | agrees | verdict | integrator | timestep (s) | wall (s) |" in md
    for sim in SIMS:
        assert f"| `{sim}` | ok |" in md
    zz2 = [line for line in md.splitlines() if "J'zz2" in line]
    assert zz2 and "differs" in zz2[0]
    for name in ("joint_angles_lq.png", "error_vs_reference.png", "energy_residual.png", "energy_drift_passive.png", "snapshot_3d_lq.png"):
        assert f"](plots/{name})" in md
    # each scenario says what it is expected to show, from its own record
    assert "Expected: the closed loop should bring the state to the operating point" in md
    assert "Expected: no input: the energy H should stay constant" in md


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
    assert "<strong>✗ unavailable</strong>" in page
    assert reason in page and reason in md
    assert "| `dart` | **✗ unavailable**" in md
    dart_rows = [r for r in page.split("<tr") if r.split(">", 1)[-1].startswith("\n<td><code>dart</code>")]  # rows that start with the dart cell
    assert len(dart_rows) >= 3 and all(r.startswith(' class="bad"') for r in dart_rows)  # summary and both scenarios


def test_unloadable_description_skips_3d(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path / "run")
    report = json.loads((d / "report.json").read_text())
    report["robot"]["description"] = str(tmp_path / "no-such-robot.toml")
    (d / "report.json").write_text(json.dumps(report))
    paths = render(d)
    assert not (d / "plots" / "snapshot_3d_lq.png").exists()
    assert "3-D snapshot skipped" in (d / "report.md").read_text(encoding="utf-8")
    assert len([p for p in paths if p.suffix == ".png"]) == 5


def test_scenario_names_come_from_the_report(run_dir, tmp_path):
    """Rename the scenarios: the sections and plots follow the report, nothing expects particular names."""
    d = _copy(run_dir, tmp_path / "run")
    report = json.loads((d / "report.json").read_text())
    names = {"lq": "settle", "passive": "coast"}
    report["config"]["scenarios"] = {names[k]: v for k, v in report["config"]["scenarios"].items()}
    for e in report["engines"].values():
        e["scenarios"] = {names[k]: v for k, v in e["scenarios"].items()}
    (d / "report.json").write_text(json.dumps(report))
    for old, new in names.items():
        (d / old).rename(d / new)
    paths = render(d)
    assert sorted(p.name for p in paths if p.suffix == ".png") == sorted(["joint_angles_settle.png", "joint_angles_coast.png", "error_vs_reference.png", "energy_residual.png", "energy_drift_coast.png", "snapshot_3d_settle.png"])
    md = (d / "report.md").read_text(encoding="utf-8")
    assert "### settle" in md and "### coast" in md and "### lq" not in md


def test_schema_1_report_renders(run_dir, tmp_path):
    """A run folder whose report.json is schema 1 (the committed baseline) still renders."""
    d = _copy(run_dir, tmp_path / "run")
    shutil.copy(Path(__file__).resolve().parent.parent / "reports" / "baseline.json", d / "report.json")
    render(d)
    md = (d / "report.md").read_text(encoding="utf-8")
    assert "| `mujoco` | ok | ✓ |" in md and "Report schema 2" in md


def test_identification_page_uses_the_shared_template():
    """identification.html is the shared page: the stylesheet, tables, a failure highlighted."""
    from xval.harness.identify_page import identification_markdown
    from xval.harness.page import STYLE, to_html

    est = {"estimates": {"P1": 0.5, "P2": None}, "relative_error": {"P1": 1e-14, "P2": None}, "tolerance": 1e-9, "within_tolerance": False}
    result = {"true_values": {"P1": 0.5, "P2": 0.0}, "derivation": {"P1": "m1*l1**2", "P2": "V2"}, "engines": {"e1": {"dynamic": est}},
              "excitation": {"harmonics": 5, "f0_Hz": 0.1}, "condition_number": {"before": 100.0, "after": 9.0},
              "negative_control": {"e1": {"dynamic": {"full_residual_norm": 1e-12, "drop_P1": {"residual_ratio": 1e6}}}}}
    page = to_html("id", identification_markdown(result))
    assert STYLE in page and "<table>" in page and "<code>drop_P1</code>" in page
    assert "not identifiable" in page  # P2 has no estimate
    rows = [r for r in page.split("<tr") if "declared tolerance" in r]
    assert rows and rows[0].startswith(' class="bad"')  # outside its tolerance: highlighted
