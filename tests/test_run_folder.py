"""Output folders are never a user's loss (issue 12, items 1 and 2).

* A non-empty folder xval did not write, ``/``, ``.``, home and the project
  folder are refused before any work, exit 2, one line, nothing touched.
* SIGKILL between any two mutating system calls of publishing leaves a
  complete run under the final name (the old or the new), and the next run
  cleans or recovers the leftovers; folders without xval's marker are never
  touched.
* A second writer is told the truth; identify, report and sweep keep the
  manifest valid.

Crash tests fork the test process and kill the child with SIGKILL just before
its k-th mutating system call (mkdir, rename, replace, unlink, rmdir,
renameat2), for every k until the child finishes.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import string
import subprocess
import sys
import tempfile
import traceback
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from xval.harness.cli import main

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--duration", "0.1", "--static-states", "0", "--no-mcap", "--engines", "reference,mujoco", "--scenario", "passive"]
COMMANDS = {
    "compare": (["compare", *SHORT], "xval.harness.compare", "run_compare"),
    "sweep": (["sweep", "--engines", "mujoco", "--integrators", "euler", "--substeps", "1,2", "--scenario", "passive", "--duration", "0.1", "--jobs", "1"], "xval.harness.sweep", "run_sweep"),
    "identify": (["identify", "--engines", "mujoco", "--model", "dynamic", "--noise", "0", "--duration", "0.5"], "xval.harness.identify", "identify"),
}


def _cli(capsys, argv: list[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def _one_error_line(err: str) -> str:
    assert "Traceback" not in err, err
    lines = [s for s in err.splitlines() if s.strip()]
    assert len(lines) == 1 and lines[0].startswith("xval: error:"), err
    return lines[0]


def _files(folder: Path) -> dict[str, bytes]:
    """Every regular file under ``folder`` (relative path -> bytes), hidden ones included."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file() and not p.is_symlink()}


def _leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if re.fullmatch(re.escape(f".{out.name}.") + r"(tmp|old)-\d+|" + re.escape(f".{out.name}.lock"), p.name))


def _sentinel(monkeypatch, module: str, name: str) -> list[int]:
    """Record whether the command's real work started (it still runs, so the test also fails honestly)."""
    import importlib

    mod = importlib.import_module(module)
    real, calls = getattr(mod, name), []

    def wrapper(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(mod, name, wrapper)
    return calls


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


@pytest.fixture(scope="module")
def compare_run(tmp_path_factory) -> Path:
    """A complete short `xval compare` run folder (copy it before changing it)."""
    out = tmp_path_factory.mktemp("compare") / "run"
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--out", str(out), *SHORT])
    assert exc.value.code == 0
    return out


# --------------------------------------------------------------------------- refusals before any work

@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_users_folder_is_refused_before_any_work(tmp_path, capsys, monkeypatch, command):
    user = tmp_path / "thesis"
    (user / "sub").mkdir(parents=True)
    (user / "thesis.txt").write_text("three years of work\n")
    (user / "sub" / "data.csv").write_text("t,q\n0,1\n")
    before = _files(user)
    argv, module, name = COMMANDS[command]
    calls = _sentinel(monkeypatch, module, name)
    code, out, err = _cli(capsys, [*argv, "--out", str(user)])
    assert _files(user) == before, "the user's files changed"
    assert code == 2, (code, err)
    line = _one_error_line(err)
    assert str(user) in line and "did not write" in line and "empty or new folder" in line, line
    assert calls == [], "the run started before the folder was refused"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis"]


def _forbidden_case(case: str, tmp_path: Path, monkeypatch) -> tuple[str, Path]:
    """(the --out argument, the folder whose listing must not change)."""
    if case == "root":
        return "/", Path("/")
    if case == "cwd":
        here = tmp_path / "here"
        here.mkdir()
        (here / "notes.txt").write_text("mine\n")
        monkeypatch.chdir(here)
        return ".", here
    if case == "home":
        home = tmp_path / "home"
        home.mkdir()
        (home / "notes.txt").write_text("mine\n")
        monkeypatch.setenv("HOME", str(home))
        return str(home), home
    if case == "project":
        return str(ROOT), ROOT.parent
    assert case == "project-parent"
    return str(ROOT.parent), ROOT.parent.parent


@pytest.mark.parametrize("case", ["root", "cwd", "home", "project", "project-parent"])
def test_dangerous_out_folders_are_refused_before_the_run(tmp_path, capsys, monkeypatch, case):
    arg, watched = _forbidden_case(case, tmp_path, monkeypatch)
    names_before = sorted(os.listdir(watched))
    notes = _files(watched) if case in ("cwd", "home") else None
    calls = _sentinel(monkeypatch, "xval.harness.compare", "run_compare")
    code, out, err = _cli(capsys, ["compare", *SHORT, "--out", arg])
    assert code == 2, (code, err)
    line = _one_error_line(err)
    assert f"--out {arg} is " in line and "folder of its own" in line, line
    assert calls == []
    new = set(os.listdir(watched)) - set(names_before)
    assert not {n for n in new if n.startswith(".") and (".tmp-" in n or ".old-" in n or n.endswith(".lock"))}, new
    if notes is not None:
        assert _files(watched) == notes
    assert (ROOT / "pyproject.toml").is_file()


def test_changed_linked_or_forged_runs_are_not_xvals(tmp_path):
    from xval.harness.run_folder import RunFolderRefused, claim, publishing
    from xval.harness.run_manifest import MANIFEST, inspect_folder

    out = tmp_path / "run"
    with publishing(out, "test") as work:
        (work / "a.txt").write_text("a\n")
    assert inspect_folder(out).status == "xval"
    (out / "a.txt").write_text("edited by hand\n")
    with pytest.raises(RunFolderRefused, match="a.txt changed since xval wrote it"):
        claim(out)
    (out / "a.txt").write_text("a\n")
    (out / "link").symlink_to(tmp_path)
    with pytest.raises(RunFolderRefused, match="link is a link"):
        claim(out)
    (out / "link").unlink()
    doc = json.loads((out / MANIFEST).read_text())
    doc["files"]["../escape.txt"] = doc["files"]["a.txt"]
    (out / MANIFEST).write_text(json.dumps(doc))
    with pytest.raises(RunFolderRefused, match="not valid"):
        claim(out)
    alias = tmp_path / "alias"
    alias.symlink_to(out)
    with pytest.raises(RunFolderRefused, match="symbolic link"):
        claim(alias)
    assert (out / "a.txt").read_text() == "a\n" and _leftovers(out) == []


_NAME = st.text(alphabet=string.ascii_letters + string.digits + "._-", min_size=1, max_size=12).filter(lambda s: s not in (".", "..", ".xval-run.json", "a.txt"))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=_NAME, sub=st.sampled_from(["", "sub/", "new/deeper/"]))
def test_an_extra_file_in_a_run_is_never_deleted(name, sub):
    from xval.harness.run_folder import RunFolderRefused, claim, publishing

    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "run"
        with publishing(out, "test") as work:
            (work / "a.txt").write_text("a\n")
            (work / "sub").mkdir()
            (work / "sub" / "b.txt").write_text("b\n")
        extra = out / sub / name
        if extra.exists():
            return
        extra.parent.mkdir(parents=True, exist_ok=True)
        extra.write_text("the user's\n")
        with pytest.raises(RunFolderRefused):
            claim(out)
        with pytest.raises(RunFolderRefused):
            with publishing(out, "test") as work:
                (work / "a.txt").write_text("new\n")
        assert extra.read_text() == "the user's\n" and (out / "a.txt").read_text() == "a\n"
        assert _leftovers(out) == []


# --------------------------------------------------------------------------- SIGKILL at every step

def _mutators():
    import xval.harness.run_folder as rf

    return [(os, "mkdir"), (os, "rename"), (os, "replace"), (os, "unlink"), (os, "rmdir"), (rf, "_renameat2")]


def _killed_at(k: int, body: Callable[[], None], *, matches: Callable[[tuple], bool] = lambda a: True,
               targets: list[tuple] | None = None, patches: tuple = ()) -> bool:
    """Run ``body`` in a forked child that SIGKILLs itself just before its k-th matching call of ``targets``.

    ``targets`` defaults to every mutating system call of publishing;
    ``patches`` are (owner, name, value) set in the child only.  Returns True
    when the child was killed, False when it finished first.
    """
    targets = _mutators() if targets is None else targets
    pid = os.fork()
    if pid == 0:  # the child
        try:
            count = [0]

            def guard(fn):
                def wrapper(*a, **kw):
                    if matches(a):
                        count[0] += 1
                        if count[0] == k:
                            os.kill(os.getpid(), signal.SIGKILL)
                    return fn(*a, **kw)
                return wrapper

            for owner, name in targets:
                if hasattr(owner, name):
                    setattr(owner, name, guard(getattr(owner, name)))
            for owner, name, value in patches:
                setattr(owner, name, value)
            body()
            os._exit(0)
        except SystemExit as exc:
            os._exit(exc.code if isinstance(exc.code, int) else 1)
        except BaseException:
            traceback.print_exc()
            os._exit(3)
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        assert os.WTERMSIG(status) == signal.SIGKILL
        return True
    assert os.WEXITSTATUS(status) == 0, f"the child failed (exit {os.WEXITSTATUS(status)})"
    return False


OLD = {"report.json": b'{"old": 1}\n', "sub/a.csv": b"1,2\n", "plots/p.png": b"\x89PNG old"}
NEW = {"report.json": b'{"new": 2}\n', "sub/a.csv": b"3,4\n", "sub/b.csv": b"5\n", "deep/er/x.bin": b"\x00" * 100}
ADDED = {"identification.json": b"{}\n", "plots/q.png": b"\x89PNG new"}


def _publish(out: Path, files: dict[str, bytes], *, update: bool = False) -> None:
    from xval.harness.atomic import write_bytes
    from xval.harness.run_folder import publishing, updating

    with (updating if update else publishing)(out, "test") as work:
        for rel, data in files.items():
            (work / rel).parent.mkdir(parents=True, exist_ok=True)
            write_bytes(work / rel, data)


def _content(out: Path) -> dict[str, bytes] | None:
    from xval.harness.run_manifest import MANIFEST, inspect_folder

    if not os.path.lexists(out):
        return None
    assert inspect_folder(out).status == "xval", inspect_folder(out).reason
    return {k: v for k, v in _files(out).items() if k != MANIFEST}


def _next_run_cleans(out: Path) -> None:
    from xval.harness.run_folder import claim, release

    claim(out)
    release(out)
    assert _leftovers(out) == [], _leftovers(out)


@pytest.mark.parametrize("scenario", ["replace", "first", "update"])
def test_sigkill_at_every_step_leaves_a_complete_run(tmp_path, scenario):
    before = None if scenario == "first" else OLD
    after = {**OLD, **ADDED} if scenario == "update" else NEW
    k, steps_killed = 1, 0
    while True:
        out = tmp_path / f"k{k}" / "run"
        out.parent.mkdir()
        if before is not None:
            _publish(out, before)
        killed = _killed_at(k, lambda: _publish(out, ADDED if scenario == "update" else NEW, update=scenario == "update"))
        got = _content(out)
        if scenario == "first":
            assert got in (None, after), f"k={k}: a partial run under the final name"
        else:
            assert got in (before, after), f"k={k}: the final name holds neither the old nor the new run: {got and sorted(got)}"
        _next_run_cleans(out)
        assert _content(out) == got, f"k={k}: the recovery changed the published run"
        if not killed:
            assert got == after
            break
        steps_killed += 1
        k += 1
    assert steps_killed >= 8, steps_killed  # every file write, the swap and the clean-up were tried


def test_sigkill_in_the_two_rename_fallback_is_recovered_by_the_next_run(tmp_path):
    """Without renameat2 the final name can be missing for a moment; the next run puts the old run back."""
    import xval.harness.run_folder as rf

    k, missing_seen = 1, 0
    while True:
        out = tmp_path / f"k{k}" / "run"
        out.parent.mkdir()
        _publish(out, OLD)
        killed = _killed_at(k, lambda: _publish(out, NEW), patches=((rf, "_exchange", lambda tmp, dst: False), (rf, "_RENAMEAT2", None)))
        got = None if not os.path.lexists(out) else _content(out)
        missing_seen += got is None
        _next_run_cleans(out)
        assert _content(out) in (OLD, NEW), f"k={k}: not recovered"
        if got is None:
            assert _content(out) == OLD
        if not killed:
            assert _content(out) == NEW
            break
        k += 1
    assert missing_seen == 1  # exactly the moment between the two renames


def test_sigkill_between_the_folder_renames_of_a_real_compare(compare_run, tmp_path):
    """The issue's case: kill `xval compare` at each rename of the run folder itself."""
    import xval.harness.run_folder as rf

    def folder_level(args: tuple) -> bool:
        names = [Path(os.fsdecode(a)).name for a in args[:2] if isinstance(a, (str, bytes, os.PathLike))]
        return any(n == "run" or re.fullmatch(r"\.run\.(tmp|old)-\d+", n) for n in names)

    targets = [(os, "rename"), (os, "replace"), (os, "rmdir"), (rf, "_renameat2")]
    old_report = (compare_run / "report.json").read_bytes()
    k = 1
    while True:
        out = tmp_path / f"k{k}" / "run"
        shutil.copytree(compare_run, out, symlinks=True)
        killed = _killed_at(k, lambda: main(["compare", "--out", str(out), *SHORT]), matches=folder_level, targets=targets)
        assert out.is_dir(), f"k={k}: no run under the final name"
        report = (out / "report.json").read_bytes()
        json.loads(report)
        assert _content(out) is not None  # a complete, valid run (old or new)
        _next_run_cleans(out)
        if not killed:
            assert report != old_report
            break
        k += 1
    assert k >= 3  # the swap, the rename of the old run, its removal


# --------------------------------------------------------------------------- leftovers

def _marked(folder: Path, pid: int, state: str, files: dict[str, bytes]) -> None:
    from xval.harness.run_manifest import FileEntry, Manifest, sha256_of, write_manifest

    folder.mkdir()
    for rel, data in files.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_bytes(data)
    entries = {rel: FileEntry(len(d), sha256_of(folder / rel)) for rel, d in files.items()} if state == "complete" else {}
    write_manifest(folder, Manifest(kind="compare", state=state, pid=pid, files=entries))


def test_leftovers_of_killed_runs_are_cleaned_by_the_next_compare(compare_run, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(compare_run, out)
    dead = [_dead_pid() for _ in range(4)]
    _marked(tmp_path / f".run.tmp-{dead[0]}", dead[0], "building", {"passive/mujoco.csv": b"half a fi"})
    _marked(tmp_path / f".run.tmp-{dead[1]}", dead[1], "complete", {"report.json": b"{}\n"})
    _marked(tmp_path / f".run.old-{dead[2]}", dead[2], "complete", {"report.json": b"{}\n", "plots/a.png": b"png"})
    foreign = tmp_path / f".run.tmp-{dead[3]}"  # no marker: not xval's, whatever its name
    foreign.mkdir()
    (foreign / "mine.txt").write_text("keep\n")
    alive = tmp_path / f".run.tmp-{os.getppid()}"
    _marked(alive, os.getppid(), "building", {"x": b"y"})  # its process is alive: left alone
    extra = tmp_path / f".run.old-{_dead_pid()}"
    _marked(extra, int(extra.name.rsplit("-", 1)[1]), "complete", {"report.json": b"{}\n"})
    (extra / "dropped-by-user.txt").write_text("keep\n")  # not listed: left alone
    code, o, e = _cli(capsys, ["compare", "--out", str(out), *SHORT])
    assert code == 0, e
    left = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".run."))
    assert left == sorted([foreign.name, alive.name, extra.name]), left
    assert (foreign / "mine.txt").read_text() == "keep\n" and (extra / "dropped-by-user.txt").read_text() == "keep\n"
    assert _content(out) is not None


def test_an_orphaned_old_run_is_put_back_when_the_final_name_is_missing(tmp_path):
    from xval.harness.run_folder import claim, release

    out = tmp_path / "run"
    pid_old, pid_new = _dead_pid(), _dead_pid()
    _marked(tmp_path / f".run.old-{pid_old}", pid_old, "complete", OLD)
    _marked(tmp_path / f".run.tmp-{pid_new}", pid_new, "complete", NEW)  # never published: not put back
    claim(out)
    release(out)
    assert _content(out) == OLD
    assert _leftovers(out) == []


# --------------------------------------------------------------------------- two writers

def test_a_second_writer_is_told_who_is_writing(compare_run, tmp_path, capsys):
    from xval.harness.run_folder import RunFolderBusy, claim, publishing

    out = tmp_path / "run"
    shutil.copytree(compare_run, out)
    before = _files(out)
    ready_r, ready_w = os.pipe()
    done_r, done_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the first writer: holds the folder until told to stop
        try:
            os.close(ready_r)
            os.close(done_w)
            claim(out)
            os.write(ready_w, b"1")
            os.read(done_r, 1)
        finally:
            os._exit(0)
    os.close(ready_w)
    os.close(done_r)
    try:
        assert os.read(ready_r, 1) == b"1"
        code, o, e = _cli(capsys, ["compare", "--out", str(out), *SHORT])
        assert code == 2, e
        assert _one_error_line(e) == f"xval: error: another xval run is writing {out} (pid {pid}); wait for it or choose another --out"
        with pytest.raises(RunFolderBusy, match=f"pid {pid}"):
            with publishing(out, "compare"):
                pass
        assert _files(out) == before
    finally:
        os.write(done_w, b"1")
        os.waitpid(pid, 0)
    code, o, e = _cli(capsys, ["compare", "--out", str(out), *SHORT])  # the lock is free again
    assert code == 0, e
    assert _leftovers(out) == []


# --------------------------------------------------------------------------- identify, report, sweep

def test_identify_into_a_compare_run_keeps_the_manifest_valid(compare_run, tmp_path, capsys):
    from xval.harness.run_manifest import read_manifest

    out = tmp_path / "run"
    shutil.copytree(compare_run, out)
    before = _files(out)
    code, o, e = _cli(capsys, [*COMMANDS["identify"][0], "--out", str(out)])
    assert code == 0, e
    man = read_manifest(out)
    assert _content(out) is not None and man.kind == "compare" and man.updated_by == ["identify"]
    assert {"identification.json", "identification.html"} <= set(man.files)
    assert "identification" in (out / "report.md").read_text()
    after = _files(out)
    for rel in ("report.json", "ctrl.json", "passive/mujoco.npz"):
        assert after[rel] == before[rel]
    assert _leftovers(out) == []
    code, o, e = _cli(capsys, ["compare", "--out", str(out), *SHORT])  # still xval's: replaced
    assert code == 0, e
    assert not (out / "identification.json").exists()


def test_report_rerender_keeps_the_manifest_valid(compare_run, tmp_path, capsys):
    out = tmp_path / "run"
    shutil.copytree(compare_run, out)
    code, o, e = _cli(capsys, ["report", str(out)])
    assert code == 0, e
    assert str(out / "report.html") in o
    assert _content(out) is not None and _leftovers(out) == []


def test_sweep_replaces_only_a_folder_it_wrote(tmp_path):
    pytest.importorskip("mujoco")
    from xval.harness.run_folder import RunFolderRefused
    from xval.harness.run_manifest import read_manifest
    from xval.harness.sweep import SweepOptions, run_sweep

    out = tmp_path / "sweep"
    opts = dict(engines=("mujoco",), integrators=("euler",), substeps=(1, 2), scenarios=("passive",), duration=0.1, jobs=1, out=out)
    first = run_sweep(SweepOptions(**opts))
    assert read_manifest(out).kind == "sweep" and _content(out) is not None
    assert all(Path(p).parent == out for p in first["files"])
    run_sweep(SweepOptions(**opts))
    assert _content(out) is not None and _leftovers(out) == []
    (out / "notes.txt").write_text("mine\n")
    before = _files(out)
    with pytest.raises(RunFolderRefused, match="notes.txt is not a file xval wrote"):
        run_sweep(SweepOptions(**opts))
    assert _files(out) == before and _leftovers(out) == []
