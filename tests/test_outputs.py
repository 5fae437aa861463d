"""Outputs: checked before the work (one ``error:`` line), one writer at a time, nothing left by
SIGTERM / SIGKILL, a finished output never lost (issue 15, points 3 and 5)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from margnet.cli import main
from margnet.core.provenance import (
    OutputBusyError,
    OutputError,
    atomic_path,
    check_writable,
    claim_output,
    release_outputs,
    remove_stale_temps,
    write_text_atomic,
)

TINY = """
total_duration_s = 8.0
duration_range_s = [4.0, 4.0]
min_scenarios = 2
classes = ["random", "roll"]
"""

#: the CLI in a fresh interpreter (what a user's shell starts)
MARGNET = [sys.executable, "-c", "import sys; from margnet.cli import main; sys.exit(main(sys.argv[1:]))"]


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


def _leftovers(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir() if p.name.startswith("."))


def _wait_for(pred, timeout: float = 60.0, what: str = "condition"):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        got = pred()
        if got:
            return got
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def _temps(d: Path, name: str) -> list[Path]:
    return sorted(d.glob(f".{name}.*.tmp"))


# ---- unwritable outputs: one line, before the work, for every command -------------------------------

def _file_targets(tmp: Path) -> list[tuple[str, str, str]]:
    (tmp / "adir").mkdir(parents=True)
    (tmp / "afile").write_text("a file")
    return [
        ("dir-in-place", str(tmp / "adir"), "is a directory, expected a file"),
        ("file-as-parent", str(tmp / "afile" / "out.h5"), f"{tmp / 'afile'} is a file, not a directory"),
        ("file-as-grandparent", str(tmp / "afile" / "sub" / "out.h5"), f"{tmp / 'afile'} is a file, not a directory"),
        ("proc", "/proc/margnet-test/out.h5", "cannot create files in /proc"),
        ("proc-top", "/proc/out.h5", "cannot create files in /proc"),
        ("special-file", "/dev/null", "is not a regular file"),
    ]


def _dir_targets(tmp: Path) -> list[tuple[str, str, str]]:
    tmp.mkdir(parents=True)
    (tmp / "afile").write_text("a file")
    return [
        ("file-in-place", str(tmp / "afile"), "is a file, expected a directory"),
        ("file-as-parent", str(tmp / "afile" / "sub"), f"{tmp / 'afile'} is a file, not a directory"),
        ("proc", "/proc/margnet-test", "cannot create files in /proc"),
    ]


#: command -> argv with OUT for the output; the inputs do not exist, so an error naming the output
#: (not the input) shows that the output is checked before any input is read or any work is done
FILE_COMMANDS = {
    "simulate": ["simulate", "--config", "{tiny}", "--quiet", "--out", "OUT"],
    "simulate --json": ["simulate", "--config", "{tiny}", "--quiet", "--out", "{tmp}/db.h5", "--json", "OUT"],
    "database stats --figure": ["database", "stats", "missing.h5", "--figure", "OUT"],
    "dataset build": ["dataset", "build", "missing.h5", "--out", "OUT", "--quiet"],
    "dataset info --json": ["dataset", "info", "missing.h5", "--json", "OUT"],
    "rough log": ["rough", "log", "missing.csv", "--out", "OUT"],
    "filters run": ["filters", "run", "--log", "missing.csv", "--out", "OUT"],
    "filters tune": ["filters", "tune", "--db", "missing.h5", "--out", "OUT"],
    "validate broad-dataset": ["validate", "broad-dataset", "--data", "missing", "--out", "OUT"],
    "train": ["train", "missing.h5", "--out", "OUT", "--quiet"],
    "predict --out": ["predict", "missing.safetensors", "missing.h5", "--out", "OUT"],
    "evaluate --json": ["evaluate", "missing.h5", "missing.safetensors", "--json", "OUT"],
    "export --onnx": ["export", "missing.safetensors", "--onnx", "OUT"],
}
DIR_COMMANDS = {
    "estimate": ["estimate", "missing.csv", "--model", "missing.safetensors", "--out", "OUT"],
    "export --c": ["export", "missing.safetensors", "--c", "OUT"],
    "filters broad": ["filters", "broad", "--data", "missing", "--out", "OUT"],
    "rough fig7": ["rough", "fig7", "--data", "missing", "--out", "OUT"],
    "experiment": ["experiment", "baselines", "missing.h5", "--out", "OUT"],
    "reproduce": ["reproduce", "--scale", "quick", "--out", "OUT"],
}


def _argv(template: list[str], out: str, tmp: Path, tiny: Path) -> list[str]:
    return [out if a == "OUT" else a.format(tmp=tmp, tiny=tiny) for a in template]


def _check_one_line(capsys, rc: int, out: str, problem: str, case: str):
    err = capsys.readouterr().err.strip()
    assert rc == 2, (case, err)
    assert len(err.splitlines()) == 1 and "Traceback" not in err, (case, err)
    assert err.startswith(f"error: {Path(out)}: ") and problem in err, (case, err)


@pytest.mark.parametrize("command", list(FILE_COMMANDS))
def test_unwritable_file_outputs_are_one_line_before_the_work(tmp_path, tiny, capsys, command):
    for case, out, problem in _file_targets(tmp_path / command.replace(" ", "_")):
        rc = main(_argv(FILE_COMMANDS[command], out, tmp_path, tiny))
        _check_one_line(capsys, rc, out, problem, case)
    assert not (tmp_path / "db.h5").exists()
    assert not list(tmp_path.rglob(".*.tmp")) and not list(tmp_path.rglob(".*.lock"))
    assert not list(tmp_path.rglob(".margnet-probe.*"))


@pytest.mark.parametrize("command", list(DIR_COMMANDS))
def test_unwritable_dir_outputs_are_one_line_before_the_work(tmp_path, tiny, capsys, command):
    for case, out, problem in _dir_targets(tmp_path / command.replace(" ", "_")):
        rc = main(_argv(DIR_COMMANDS[command], out, tmp_path, tiny))
        _check_one_line(capsys, rc, out, problem, case)
    assert not list(tmp_path.rglob(".margnet-probe.*"))


def test_missing_parents_are_created_where_they_can_be(tmp_path, tiny, capsys):
    out = tmp_path / "new" / "sub" / "db.h5"
    assert main(["simulate", "--config", str(tiny), "--quiet", "--workers", "1", "--out", str(out)]) == 0
    assert out.is_file() and _leftovers(out.parent) == []


def _unshare_ok() -> bool:
    if shutil.which("unshare") is None or os.geteuid() != 0:
        return False
    r = subprocess.run(["unshare", "-m", "sh", "-c", "d=$(mktemp -d) && mount -t tmpfs -o ro tmpfs $d"],
                       capture_output=True)
    return r.returncode == 0


needs_mounts = pytest.mark.skipif(not _unshare_ok(), reason="needs root and unshare -m for a private tmpfs mount")


def _in_mount(mnt: Path, options: str, argv: list[str], after: str = "") -> subprocess.CompletedProcess:
    """Run the CLI with a tmpfs (``options``) mounted on ``mnt`` in a private mount namespace."""
    cmd = " ".join(f"'{a}'" for a in MARGNET + argv)
    script = f"mount -t tmpfs -o {options} tmpfs '{mnt}' && {cmd}; rc=$?; {after} exit $rc"
    return subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=120)


@needs_mounts
def test_read_only_mount(tmp_path, tiny):
    mnt = tmp_path / "ro"
    mnt.mkdir()
    for argv, out in ((["simulate", "--config", str(tiny), "--quiet", "--out", f"{mnt}/db.h5"], f"{mnt}/db.h5"),
                      (["simulate", "--config", str(tiny), "--quiet", "--out", f"{mnt}/new/db.h5"], f"{mnt}/new/db.h5"),
                      (["estimate", "missing.csv", "--model", "m.safetensors", "--out", f"{mnt}/est"], f"{mnt}/est"),
                      (["dataset", "build", "missing.h5", "--out", f"{mnt}/ds.h5"], f"{mnt}/ds.h5"),
                      (["train", "missing.h5", "--out", f"{mnt}/m.safetensors"], f"{mnt}/m.safetensors"),
                      (["export", "m.safetensors", "--c", f"{mnt}/c"], f"{mnt}/c")):
        r = _in_mount(mnt, "ro", argv)
        err = r.stderr.strip()
        assert r.returncode == 2 and err == f"error: {out}: cannot create files in {mnt} (read-only file system)", err


@needs_mounts
def test_disk_full_while_writing_is_one_line_and_leaves_nothing(tmp_path, tiny):
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = _in_mount(mnt, "size=256k", ["simulate", "--config", str(tiny), "--quiet", "--workers", "1",
                                     "--out", f"{mnt}/db.h5"], after=f"echo left: $(ls -A '{mnt}');")
    err = r.stderr.strip()
    assert r.returncode == 2 and err == f"error: {mnt}/db.h5: cannot write the HDF5 file (no space left on device)", err
    assert r.stdout.strip() == "left:"


def test_check_writable_library(tmp_path):
    (tmp_path / "f").write_text("x")
    assert check_writable(tmp_path / "a" / "b" / "c.h5") == tmp_path / "a" / "b" / "c.h5"
    assert not (tmp_path / "a").exists()  # checked, not created
    assert check_writable(tmp_path / "d", kind="dir") == tmp_path / "d"
    with pytest.raises(OutputError, match="is a file, expected a directory"):
        check_writable(tmp_path / "f", kind="dir")
    with pytest.raises(OutputError, match="is a directory, expected a file"):
        check_writable(tmp_path, kind="file")
    with pytest.raises(OutputError, match="is a directory, expected a file"):
        check_writable(f"{tmp_path}/new/", kind="file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


def test_atomic_writes_name_the_output_on_failure(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match=r"f/sub/out.json: .*f is a file, not a directory"):
        write_text_atomic(tmp_path / "f" / "sub" / "out.json", "{}")
    (tmp_path / "d").mkdir()
    with pytest.raises(OutputError, match=r"d: cannot write \(is a directory\)"):
        write_text_atomic(tmp_path / "d", "{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d", "f"] and list((tmp_path / "d").iterdir()) == []


# ---- a finished output is never lost --------------------------------------------------------------

def test_kept_in_the_current_directory_when_its_directory_is_gone(tmp_path, monkeypatch):
    cwd, models = tmp_path / "cwd", tmp_path / "models"
    cwd.mkdir()
    models.mkdir()
    monkeypatch.chdir(cwd)
    target = models / "m.safetensors"
    claim_output(target, keep=True)
    try:
        shutil.rmtree(models)  # while "training": the output folder is replaced by a file
        models.write_text("in the way")
        with pytest.raises(OutputError) as ei, atomic_path(target) as tmp:
            tmp.write_bytes(b"weights")
    finally:
        release_outputs()
    kept = cwd / "m.safetensors"
    assert kept.read_bytes() == b"weights"
    assert str(ei.value) == (f"{target}: cannot write ({models} is a file, not a directory); "
                             f"the finished file was kept at {kept}")
    assert _leftovers(cwd) == []


def test_kept_beside_the_target_when_it_cannot_be_renamed(tmp_path):
    target = tmp_path / "m.safetensors"
    claim_output(target, keep=True)
    try:
        target.mkdir()  # a directory appeared where the file goes
        with pytest.raises(OutputError, match=r"cannot write \(is a directory\); the finished file was kept at"):
            with atomic_path(target) as tmp:
                tmp.write_bytes(b"weights")
    finally:
        release_outputs()
    assert (tmp_path / f"m.kept-{os.getpid()}.safetensors").read_bytes() == b"weights"
    assert _leftovers(tmp_path) == []


def _tiny_dataset(tmp_path: Path) -> Path:
    db, ds = tmp_path / "db.h5", tmp_path / "ds.h5"
    cfg = tmp_path / "six.toml"
    cfg.write_text(TINY.replace("total_duration_s = 8.0", "total_duration_s = 24.0").replace(
        "min_scenarios = 2", "min_scenarios = 6"))
    assert main(["simulate", "--config", str(cfg), "--quiet", "--workers", "1", "--out", str(db)]) == 0
    assert main(["dataset", "build", str(db), "--rate", "100", "--out", str(ds), "--quiet"]) == 0
    return ds


def test_train_keeps_a_finished_model_it_cannot_write(tmp_path, monkeypatch, capsys):
    import margnet.nn

    ds = _tiny_dataset(tmp_path)
    cwd, models = tmp_path / "cwd", tmp_path / "models"
    cwd.mkdir()
    models.mkdir()
    monkeypatch.chdir(cwd)
    real = margnet.nn.train_repeats

    def train_then_lose_the_folder(*a, **k):
        runs = real(*a, **k)
        shutil.rmtree(models)  # after the check at parse time: the folder is gone, a file in its place
        models.write_text("in the way")
        return runs

    monkeypatch.setattr(margnet.nn, "train_repeats", train_then_lose_the_folder)
    capsys.readouterr()
    target = models / "m.safetensors"
    rc = main(["train", str(ds), "--arch", "cfnn1", "--hidden", "3", "--inputs", "AccGyr", "--max-epochs", "2",
               "--quiet", "--out", str(target)])
    err = capsys.readouterr().err.strip().splitlines()
    kept = cwd / "m.safetensors"
    assert rc == 2 and err[-1] == (f"error: {target}: cannot write ({models} is a file, not a directory); "
                                   f"the finished file was kept at {kept}"), err
    assert "Traceback" not in "\n".join(err) and _leftovers(cwd) == []
    assert main(["info", str(kept)]) == 0  # a complete model file


@needs_mounts
def test_kept_when_the_folder_is_remounted_read_only(tmp_path):
    mnt, cwd = tmp_path / "models", tmp_path / "cwd"
    mnt.mkdir()
    cwd.mkdir()
    code = (
        "import subprocess, sys\n"
        "from margnet.core.provenance import atomic_path, claim_output, OutputError\n"
        f"claim_output('{mnt}/m.safetensors', keep=True)\n"
        f"subprocess.run(['mount', '-t', 'tmpfs', '-o', 'ro', 'tmpfs', '{mnt}'], check=True)\n"
        "try:\n"
        f"    with atomic_path('{mnt}/m.safetensors') as tmp:\n"
        "        tmp.write_bytes(b'weights')\n"
        "except OutputError as e:\n"
        "    print(e)\n"
    )
    r = subprocess.run(["unshare", "-m", sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == (f"{mnt}/m.safetensors: cannot write (read-only file system); "
                                f"the finished file was kept at {cwd}/m.safetensors")
    assert (cwd / "m.safetensors").read_bytes() == b"weights" and _leftovers(cwd) == []


# ---- one writer at a time -------------------------------------------------------------------------

def test_two_simulate_runs_on_one_output(tmp_path):
    out = tmp_path / "db.h5"
    first = subprocess.Popen(MARGNET + ["simulate", "--scale", "quick", "--workers", "1", "--quiet",
                                        "--out", str(out)], stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: (tmp_path / ".db.h5.lock").exists(), what="the first writer's lock")
        t0 = time.monotonic()
        second = subprocess.run(MARGNET + ["simulate", "--scale", "quick", "--workers", "1", "--quiet", "--seed", "7",
                                           "--out", str(out)], capture_output=True, text=True, timeout=120)
        assert time.monotonic() - t0 < 20  # at once, not after simulating
        assert second.returncode == 2
        assert second.stderr.strip() == f"error: {out}: another margnet process (pid {first.pid}) is writing this file"
        assert first.wait(timeout=300) == 0, first.stderr.read()
    finally:
        if first.poll() is None:
            first.kill()
    from margnet.io.database import open_database

    with open_database(out) as db:
        assert db.attrs["seed"] == 0  # the first run's file
    assert _leftovers(tmp_path) == []


def test_writer_lock_library(tmp_path):
    target = tmp_path / "x.json"
    code = (f"from margnet.core.provenance import claim_output; import time; claim_output('{target}'); "
            "print('locked', flush=True); time.sleep(60)")
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(OutputBusyError, match=rf"another margnet process \(pid {holder.pid}\)"):
            write_text_atomic(target, "{}")
        with pytest.raises(OutputBusyError):
            claim_output(target)
    finally:
        holder.kill()
        holder.wait()
    assert _leftovers(tmp_path) == [".x.json.lock"]  # the killed holder's lock file, no longer locked
    write_text_atomic(target, "{}")  # reused, then removed
    assert target.read_text() == "{}" and _leftovers(tmp_path) == []
    claim_output(target)
    release_outputs()
    assert _leftovers(tmp_path) == []


# ---- interrupted runs leave nothing ---------------------------------------------------------------

def _start_simulate(out: Path, workers: int) -> subprocess.Popen:
    proc = subprocess.Popen(MARGNET + ["simulate", "--scale", "quick", "--workers", str(workers), "--quiet",
                                       "--out", str(out)], stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: _temps(out.parent, out.name) or proc.poll() is not None, what="the temporary file")
    assert proc.poll() is None, proc.stderr.read()
    return proc


@pytest.mark.parametrize("workers", [1, 2])
def test_sigterm_during_simulate_cleans_up(tmp_path, workers):
    out = tmp_path / "db.h5"
    proc = _start_simulate(out, workers)
    try:
        tmp = _temps(tmp_path, "db.h5")
        assert [p.name.split(".")[3] for p in tmp] == [str(proc.pid)]  # .db.h5.<pid>.<random>.tmp
        time.sleep(0.5 if workers == 1 else 2.0)  # inside the work (the pool started)
        children = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=120)
        err = proc.stderr.read().strip()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 143 and err.splitlines()[-1] == "aborted (SIGTERM)" and "Traceback" not in err, err
    assert not out.exists() and _leftovers(tmp_path) == []
    gone, alive = psutil.wait_procs(children, timeout=30)
    assert alive == []


def test_sigkill_leftovers_are_removed_by_the_next_run(tmp_path, tiny, capsys):
    out = tmp_path / "db.h5"
    proc = _start_simulate(out, 1)
    time.sleep(0.5)
    proc.kill()
    proc.wait()
    stale = _temps(tmp_path, "db.h5")
    assert len(stale) == 1 and stale[0].stat().st_size > 0
    old_style = tmp_path / ".db.h5.abcd1234.tmp"  # what versions before the pid in the name left
    old_style.write_bytes(b"half")
    other = tmp_path / ".db.h5.old.12345.abcd1234.tmp"  # another target's temporary file
    other.write_bytes(b"keep")
    assert main(["simulate", "--config", str(tiny), "--quiet", "--workers", "1", "--out", str(out)]) == 0
    assert out.is_file() and _leftovers(tmp_path) == [other.name]


def test_stale_temps_without_a_lock_are_judged_by_their_pid(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    target = tmp_path / "x.h5"
    live = tmp_path / f".x.h5.{os.getppid()}.abcd1234.tmp"
    gone = tmp_path / f".x.h5.{dead_pid}.abcd1234.tmp"
    old = tmp_path / ".x.h5.abcd1234.tmp"
    for p in (live, gone, old):
        p.write_text("")
    if psutil.pid_exists(dead_pid):
        pytest.skip("the pid was reused")
    assert remove_stale_temps(target, locked=False) == [gone]
    assert sorted(remove_stale_temps(target, locked=True)) == sorted([live, old])


def test_sigterm_during_a_dask_sweep_shuts_the_cluster_down(tmp_path):
    from conftest import PAPER_RESULTS

    if not PAPER_RESULTS.is_file():
        pytest.skip(f"margnet experiment reads the paper's numbers first: {PAPER_RESULTS} is absent")
    ds = _tiny_dataset(tmp_path)
    out = tmp_path / "exp"
    proc = subprocess.Popen(MARGNET + ["experiment", "table4", str(ds), "--out", str(out), "--workers", "2",
                                       "--dashboard", ""], stderr=subprocess.PIPE, text=True)
    try:
        lines = []
        _wait_for(lambda: lines.append(proc.stderr.readline()) or "dask: scheduler" in lines[-1] or proc.poll(),
                  timeout=120, what="the cluster")
        assert proc.poll() is None, "".join(lines)
        children = psutil.Process(proc.pid).children(recursive=True)
        assert len(children) >= 2
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=120)
        err = proc.stderr.read().strip()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 143 and err.splitlines()[-1] == "aborted (SIGTERM)", err
    gone, alive = psutil.wait_procs(children, timeout=30)
    assert alive == []
    assert not list(out.rglob(".*.tmp")) and not list(out.rglob(".*.lock"))


def test_sigterm_handler_is_restored_after_main(tiny, tmp_path):
    before = signal.getsignal(signal.SIGTERM)
    assert main(["simulate", "--config", str(tiny), "--quiet", "--workers", "1", "--out", str(tmp_path / "a.h5")]) == 0
    assert signal.getsignal(signal.SIGTERM) is before


def test_a_swallowed_termination_still_never_publishes(tmp_path):
    # Python drops an exception raised in a GC / weakref callback: a SIGTERM landing there is only
    # recorded, and the next commit point (the rename of an output) raises it instead
    from margnet.core.provenance import Terminated, atomic_path, note_termination

    out = tmp_path / "x.bin"
    note_termination(15)
    try:
        with pytest.raises(Terminated), atomic_path(out) as tmp:
            tmp.write_bytes(b"done")
    finally:
        note_termination(None)
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with atomic_path(out) as tmp:  # no termination recorded: published as usual
        tmp.write_bytes(b"done")
    assert out.read_bytes() == b"done"


def test_a_signal_swallowed_by_a_gc_callback_prints_no_traceback(capsys):
    # SIGTERM can land inside a weakref / GC callback, whose exception Python reports through
    # sys.unraisablehook (a traceback on stderr) instead of raising: the CLI records it and aborts
    # later, so the hook stays silent for it and hands anything else on
    import types

    from margnet.cli import _terminate_as_interrupt
    from margnet.core.provenance import Terminated

    seen = []
    prev, sys.unraisablehook = sys.unraisablehook, seen.append
    try:
        with _terminate_as_interrupt():
            sys.unraisablehook(types.SimpleNamespace(exc_value=Terminated(15)))
            other = types.SimpleNamespace(exc_value=ValueError("x"))
            sys.unraisablehook(other)
        assert seen == [other] and sys.unraisablehook == seen.append
    finally:
        sys.unraisablehook = prev
