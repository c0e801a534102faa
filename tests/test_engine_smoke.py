"""Every committed model loads in every engine and steps 1 s without warnings or NaN."""

from __future__ import annotations

import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from engine_helpers import REPO, capture_fds, pendulum, require_engine
from xval.harness.engines import ENGINES, open_engine
from xval.harness.export.dh import is_massless
from xval.symbolic.errors import DescriptionError

#: DART's notice for a zero-mass body node; harmless for the virtual link and the base.
_DART_ZERO_MASS = re.compile(
    r"^(?:\x1b\[[0-9;]*m)?Warning \[BodyNode\.cpp:\d+\](?:\x1b\[[0-9;]*m)? \[BodyNode\] A negative or zero mass "
    r"\[0\] is set to BodyNode \[(?P<body>\w+)\], which can cause invalid physical behavior or segfault\. "
    r"Consider setting positive value instead\.$"
)


def _unexpected_lines(engine: str, text: str, zero_mass_ok: set[str]) -> list[str]:
    bad = []
    for line in text.splitlines():
        if not line.strip():
            continue
        m = _DART_ZERO_MASS.match(line.strip())
        if engine == "dart" and m and m.group("body") in zero_mass_ok:
            continue
        bad.append(line)
    return bad


@pytest.mark.parametrize(
    "engine", [pytest.param(e, marks=getattr(pytest.mark, e)) for e in ENGINES]
)
def test_committed_model_steps_one_second(engine: str) -> None:
    require_engine(engine)
    desc = pendulum()
    zero_mass_ok = {desc.links[i].name for i in range(desc.n) if is_massless(desc, i)} | {"base"}
    q0 = desc.op[: desc.n] + np.array([0.0, 0.0, 0.05, -0.03])  # tip the rod off upright
    with warnings.catch_warnings(record=True) as py_warnings, capture_fds() as out:
        warnings.simplefilter("always")
        e = open_engine(engine, desc, timestep=1e-3)
        e.reset(q0, np.zeros(desc.n))
        e.apply(np.array([0.01, -0.01, 0.0, 0.0]))
        e.step(1000)
        q, qd = e.state()
        T, U = e.energy(q, qd)
        mujoco_warnings = [int(w.number) for w in e.data.warning] if engine == "mujoco" else []
        e.close()
    assert not [str(w.message) for w in py_warnings]
    assert _unexpected_lines(engine, out.text, zero_mass_ok) == [], out.text
    assert not any(mujoco_warnings), f"MuJoCo warning counters: {mujoco_warnings}"
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.isfinite(T + U)
    assert not np.allclose(q, q0), "nothing moved"


@pytest.mark.parametrize(
    "engine", [pytest.param(e, marks=getattr(pytest.mark, e)) for e in ENGINES]
)
def test_missing_or_mistyped_joint_names_file_and_joint(engine: str, tmp_path: Path) -> None:
    require_engine(engine)
    desc = pendulum()
    src = REPO / ("mjcf/scara_pendulum/scara_pendulum.xml" if engine == "mujoco" else "urdf/scara_pendulum/scara_pendulum.urdf")
    text = src.read_text()
    renamed = tmp_path / f"renamed{src.suffix}"
    renamed.write_text(text.replace('name="theta2"', 'name="elbow"'))
    with capture_fds(), pytest.raises(DescriptionError) as err:
        open_engine(engine, desc, timestep=1e-3, model_path=renamed)
    assert err.value.file == str(renamed) and "theta2" in err.value.field
    retyped = tmp_path / f"retyped{src.suffix}"
    if engine == "mujoco":
        retyped.write_text(text.replace('name="theta1" type="hinge"', 'name="theta1" type="slide"'))
    else:
        retyped.write_text(
            text.replace('<joint name="theta1" type="continuous">', '<joint name="theta1" type="prismatic">').replace(
                '<child link="link1"/>', '<child link="link1"/>\n    <limit lower="-1" upper="1" effort="1" velocity="1"/>', 1
            )
        )
    with capture_fds(), pytest.raises(DescriptionError) as err:
        open_engine(engine, desc, timestep=1e-3, model_path=retyped)
    assert err.value.file == str(retyped) and "theta1" in err.value.field


def test_missing_engine_is_unavailable_not_import_error() -> None:
    """With the engine modules blocked, harness.engines imports and open_engine names the pip command."""
    code = (
        "import sys\n"
        "from xval.harness.engines.registry import ENGINES\n"
        "for e in ENGINES: sys.modules[e.module] = None\n"
        "import xval.harness.engines as he\n"
        "from xval.symbolic.description import load_description\n"
        "from xval.harness.errors import EngineUnavailable\n"
        "assert he.available_engines() == ()\n"
        "d = load_description('symbolic/robots/scara_pendulum.toml')\n"
        "expected = {'mujoco': 'pip install mujoco', 'dart': 'pip install dartpy', 'bullet': 'pip install pybullet', 'pinocchio': 'pip install pin', 'drake': 'pip install drake'}\n"
        "assert sorted(expected) == sorted(e.name for e in ENGINES)\n"
        "for name, pip in expected.items():\n"
        "    try:\n"
        "        he.open_engine(name, d, timestep=1e-3)\n"
        "    except EngineUnavailable as exc:\n"
        "        assert exc.install == pip, exc\n"
        "    else:\n"
        "        raise AssertionError(name)\n"
        "print('ok')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
