"""MuJoCo's warnings go to the engine that raised them (its ``info()["warnings"]``, so the run's
report), never into ``MUJOCO_LOG.TXT`` in the current directory and never onto stdout."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from xval.harness.engines.mujoco import MujocoEngine  # noqa: E402
from xval.symbolic.description import load_description  # noqa: E402
from xval.symbolic.model import DEFAULT_ROBOT  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
UNSTABLE = "Nan, Inf or huge value in QACC"


@pytest.fixture(scope="module")
def desc():
    return load_description(DEFAULT_ROBOT)


def _poisoned(desc) -> MujocoEngine:
    """An engine stepped once with a NaN torque: MuJoCo warns that the simulation is unstable."""
    eng = MujocoEngine(desc, timestep=1e-3)
    eng.reset(desc.op[: desc.n], desc.op[desc.n :])
    tau = np.zeros(desc.n)
    tau[0] = np.nan
    eng.apply(tau)
    eng.step(2)
    return eng


def test_a_warning_is_kept_by_the_engine_not_written_to_cwd(desc, tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    eng = _poisoned(desc)
    out, err = capfd.readouterr()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert os.listdir(tmp_path) == []
    assert any(UNSTABLE in w for w in eng.info()["warnings"]), eng.info()["warnings"]
    assert UNSTABLE not in out + err


def test_warnings_belong_to_the_engine_that_raised_them(desc, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    calm = MujocoEngine(desc, timestep=1e-3)
    calm.reset(desc.op[: desc.n], desc.op[desc.n :])
    bad = _poisoned(desc)
    calm.step(5)
    assert calm.info()["warnings"] == []
    assert any(UNSTABLE in w for w in bad.info()["warnings"])


def test_a_warning_outside_any_engine_goes_to_the_logger(tmp_path, monkeypatch, caplog):
    import mujoco

    import xval.harness.engines.mujoco as adapter

    monkeypatch.chdir(tmp_path)
    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint type='hinge'/><geom size='0.1'/></body></worldbody></mujoco>")
    d = mujoco.MjData(m)
    d.qfrc_applied[0] = np.nan
    with caplog.at_level(logging.WARNING, logger=adapter.__name__):
        mujoco.mj_step(m, d)
    assert any(UNSTABLE in r.getMessage() for r in caplog.records), caplog.records
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_a_fresh_process_writes_no_log_file(tmp_path):
    """The handler is installed when the adapter is imported: a new process, a NaN step, a clean cwd."""
    code = (
        "import numpy as np\n"
        "from xval.harness.engines.mujoco import MujocoEngine\n"
        "from xval.symbolic.description import load_description\n"
        "from xval.symbolic.model import DEFAULT_ROBOT\n"
        "d = load_description(DEFAULT_ROBOT)\n"
        "e = MujocoEngine(d, timestep=1e-3)\n"
        "t = np.zeros(d.n); t[1] = np.inf\n"
        "e.apply(t); e.step(3)\n"
        "print(len(e.info()['warnings']))\n"
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] != "0"
    assert UNSTABLE not in proc.stdout + proc.stderr
    assert os.listdir(tmp_path) == []
