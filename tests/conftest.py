"""Shared fixtures.  Keep this minimal: no engine imports here."""

from __future__ import annotations

import pytest

from xval.symbolic.model import ROBOTS

PENDULUM = ROBOTS / "scara_pendulum.toml"
PENDULUM_PAPER = ROBOTS / "scara_pendulum_paper.toml"


@pytest.fixture(scope="session", autouse=True)
def xval_cache_dir(tmp_path_factory):
    """Every test session derives into its own cache, never into ~/.cache."""
    path = tmp_path_factory.mktemp("xval-cache")
    mp = pytest.MonkeyPatch()
    mp.setenv("XVAL_CACHE_DIR", str(path))
    yield path
    mp.undo()


@pytest.fixture(scope="session")
def pendulum_desc():
    """The checked description of the SCARA arm with the spherical pendulum."""
    from xval.symbolic.description import load_description

    return load_description(PENDULUM)


@pytest.fixture(scope="session")
def pendulum_model(xval_cache_dir):
    """The compiled model of scara_pendulum.toml (derived once per session)."""
    from xval.symbolic.model import load_model

    return load_model(PENDULUM)


@pytest.fixture(scope="session")
def pendulum_bundle():
    """The pendulum's bundle: description, scenarios and controller weights."""
    from xval.harness.bundle import load_bundle

    return load_bundle(PENDULUM)


@pytest.fixture()
def private_two_r(tmp_path, monkeypatch):
    """The 2R description of ``tests/two_r.py`` (with friction) in a private, empty cache."""
    from two_r import two_r_toml

    monkeypatch.setenv("XVAL_CACHE_DIR", str(tmp_path / "cache"))
    path = tmp_path / "private_2r.toml"
    path.write_text(two_r_toml("private_2r"))
    return path
