"""Broken URDF and MJCF files given to ``xval check``: exit 2 (or 1 where the
file loads but is wrong), a message naming the file, never a traceback."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from xval.harness.cli import main

ROOT = Path(__file__).resolve().parents[1]
URDF = (ROOT / "urdf/scara_pendulum/scara_pendulum.urdf").read_text()
MJCF = (ROOT / "mjcf/scara_pendulum/scara_pendulum.xml").read_text()

ROD_INERTIAL_MJCF = re.search(r"\s*<inertial pos=\"0.25 0.0 0.0\"[^>]*/>", MJCF).group(0)
ROD_INERTIAL_URDF = re.search(r"(<link name=\"rod\">)(\s*<inertial>.*?</inertial>)", URDF, re.S).group(2)
LINK1_INERTIAL_URDF = re.search(r"(<link name=\"link1\">)(\s*<inertial>.*?</inertial>)", URDF, re.S).group(2)

#: (id, kind, text, allowed exit codes).  2 = the file is refused as bad input;
#: 1 = it loads but the check fails (the honest outcome when the engine accepts it).
CASES = [
    # ---------------------------------------------------------------- URDF
    ("urdf-empty", "urdf", "", {2}),
    ("urdf-malformed-xml", "urdf", URDF[: len(URDF) // 2], {2}),
    ("urdf-not-xml", "urdf", "this is not xml at all {]", {2}),
    ("urdf-wrong-root", "urdf", "<?xml version='1.0'?><mujoco model='x'/>", {2}),
    ("urdf-missing-joint", "urdf", re.sub(r'<joint name="theta4".*?</joint>', "", URDF, flags=re.S), {2}),
    ("urdf-renamed-joint", "urdf", URDF.replace('name="theta2"', 'name="elbow"'), {2}),
    ("urdf-unknown-joint-type", "urdf", URDF.replace('<joint name="theta2" type="continuous">', '<joint name="theta2" type="helical">'), {2}),
    ("urdf-fixed-joint", "urdf", URDF.replace('<joint name="theta2" type="continuous">', '<joint name="theta2" type="fixed">'), {2}),
    ("urdf-disconnected-link", "urdf", URDF.replace('<parent link="link2"/>', '<parent link="nowhere"/>'), {2}),
    ("urdf-two-roots", "urdf", URDF.replace("</robot>", '<link name="orphan"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link></robot>'), {1, 2}),
    ("urdf-negative-mass", "urdf", URDF.replace('<mass value="0.8"/>', '<mass value="-0.8"/>'), {1, 2}),
    ("urdf-nan-mass", "urdf", URDF.replace('<mass value="0.8"/>', '<mass value="nan"/>'), {1, 2}),
    ("urdf-text-mass", "urdf", URDF.replace('<mass value="0.8"/>', '<mass value="heavy"/>'), {1, 2}),
    ("urdf-missing-inertial", "urdf", URDF.replace(ROD_INERTIAL_URDF, ""), {1, 2}),
    ("urdf-missing-inertial-link1", "urdf", URDF.replace(LINK1_INERTIAL_URDF, ""), {1, 2}),
    ("urdf-axis-two-numbers", "urdf", URDF.replace('<axis xyz="0.0 0.0 1.0"/>', '<axis xyz="0.0 1.0"/>', 1), {1, 2}),
    ("urdf-zero-axis", "urdf", URDF.replace('<axis xyz="0.0 0.0 1.0"/>', '<axis xyz="0.0 0.0 0.0"/>', 1), {1, 2}),
    ("urdf-duplicate-link", "urdf", URDF.replace('<link name="link2">', '<link name="link1">').replace('<child link="link2"/>', '<child link="link1"/>').replace('<parent link="link2"/>', '<parent link="link1"/>'), {2}),
    ("urdf-binary", "urdf", "\x00\x01\x02garbage\xff", {2}),
    # ---------------------------------------------------------------- MJCF
    ("mjcf-empty", "mjcf", "", {2}),
    ("mjcf-malformed-xml", "mjcf", MJCF[: len(MJCF) // 2], {2}),
    ("mjcf-wrong-root", "mjcf", URDF, {2}),
    ("mjcf-missing-joint", "mjcf", re.sub(r'\s*<joint name="theta4"[^>]*/>', "", MJCF), {2}),
    ("mjcf-renamed-joint", "mjcf", MJCF.replace('name="theta2"', 'name="elbow"'), {2}),
    ("mjcf-unknown-joint-type", "mjcf", MJCF.replace('<joint name="theta2" type="hinge"', '<joint name="theta2" type="helical"'), {2}),
    ("mjcf-slide-for-hinge", "mjcf", MJCF.replace('<joint name="theta2" type="hinge"', '<joint name="theta2" type="slide"'), {1, 2}),
    ("mjcf-negative-mass", "mjcf", MJCF.replace('mass="0.8"', 'mass="-0.8"'), {1, 2}),
    ("mjcf-no-inertial", "mjcf", MJCF.replace(ROD_INERTIAL_MJCF, ""), {1, 2}),
    ("mjcf-axis-two-numbers", "mjcf", MJCF.replace('axis="0.0 0.0 1.0"', 'axis="0.0 1.0"', 1), {1, 2}),
    ("mjcf-zero-axis", "mjcf", MJCF.replace('axis="0.0 0.0 1.0"', 'axis="0 0 0"', 1), {1, 2}),
    ("mjcf-bad-number", "mjcf", MJCF.replace('mass="2.0"', 'mass="two"'), {2}),
    ("mjcf-indefinite-inertia", "mjcf", MJCF.replace('fullinertia="0.004 0.018 0.02 0.0 0.0 0.0"', 'fullinertia="0.004 0.018 0.1 0.0 0.0 0.0"'), {1, 2}),
]


@pytest.mark.parametrize("case_id,kind,text,codes", CASES, ids=[c[0] for c in CASES])
def test_broken_model_file(tmp_path, capsys, case_id, kind, text, codes):
    f = tmp_path / f"{case_id}.{'urdf' if kind == 'urdf' else 'xml'}"
    f.write_bytes(text.encode("utf-8", "surrogateescape") if isinstance(text, str) else text)
    with pytest.raises(SystemExit) as exc:
        main(["check", f"--{kind}", str(f), "--states", "5"])
    out, err = capsys.readouterr()
    code = exc.value.code
    assert code in codes, f"{case_id}: exit {code}\nstdout:\n{out}\nstderr:\n{err}"
    assert "Traceback" not in out + err
    if code == 2:
        assert err.startswith("xval: error:"), err
        assert str(f) in err, f"{case_id}: message does not name the file: {err}"
    else:  # the file loaded but the check failed: the table names the model and says FAIL
        assert str(f) in out, out
        assert "check failed" in out.lower() or "fail" in out.lower(), out
