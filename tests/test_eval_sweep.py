"""Sweep engine: hashing, cache resume, in-process mode, and a real Dask LocalCluster
(two worker processes) including a task that kills its worker once and is retried."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from margnet.core.errors import ConfigError, DataError
from margnet.paper import sweep
from margnet.paper.sweep import SweepError, SweepOptions, Task


def square(cfg):
    if "log" in cfg:  # record each real execution, to prove cached tasks do not run again
        with open(cfg["log"], "a") as f:
            f.write(f"{cfg['x']}\n")
    return {"y": cfg["x"] ** 2, "pid": os.getpid(), "threads": os.environ.get("OMP_NUM_THREADS")}


def die_once(cfg):
    marker = Path(cfg["marker"])
    if not marker.exists():
        marker.write_text("died")
        os._exit(13)  # hard worker death: no exception, the process just vanishes
    return {"survived": True, "pid": os.getpid()}


def fail(cfg):
    if "log" in cfg:
        with open(cfg["log"], "a") as f:
            f.write("call\n")
    raise RuntimeError(f"bad config {cfg['x']}")


def not_a_dict(cfg):
    return [cfg["x"]]


def test_task_identity():
    a = Task(square, {"x": 1, "y": [1, 2]})
    b = Task("test_eval_sweep:square", {"y": [1, 2], "x": 1})
    assert a.key == b.key and len(a.key) == 16
    assert Task(square, {"x": 2}).key != a.key
    assert Task(fail, {"x": 1}).key != Task(square, {"x": 1}).key
    assert sweep.fn_path("margnet.metrics.correlation.pearson_r") == "margnet.metrics.correlation:pearson_r"
    with pytest.raises(ConfigError, match="not importable"):
        Task(lambda c: c, {})
    with pytest.raises(ConfigError, match="JSON"):
        Task(square, {"x": object()})
    with pytest.raises(ConfigError, match="cannot import"):
        sweep.resolve("margnet.nope:f")


def test_in_process_sweep_caches_and_resumes(tmp_path):
    log = tmp_path / "calls.txt"
    opts = SweepOptions(no_dask=True, progress=False)
    tasks = [Task(square, {"x": x, "log": str(log)}, label=f"x={x}") for x in range(4)]
    out = sweep.run_sweep(tasks[:2], tmp_path / "cache", opts, log=lambda m: None)
    assert [r["y"] for r in out] == [0, 1]
    # "interrupted" after two tasks: the re-run computes only the two missing ones
    out = sweep.run_sweep(tasks + tasks[:1], tmp_path / "cache", opts, log=lambda m: None)
    assert [r["y"] for r in out] == [0, 1, 4, 9, 0]
    assert log.read_text().split() == ["0", "1", "2", "3"]
    doc = json.loads((tmp_path / "cache" / f"{tasks[3].key}.json").read_text())
    assert doc["format"] == sweep.CACHE_FORMAT and doc["config"]["x"] == 3 and doc["result"]["y"] == 9
    assert doc["fn"] == "test_eval_sweep:square" and doc["timings"]["wall_s"] >= 0 and "code_version" in doc
    # a corrupt cache file is recomputed, fresh=True recomputes everything
    (tmp_path / "cache" / f"{tasks[0].key}.json").write_text("{truncated")
    sweep.run_sweep(tasks, tmp_path / "cache", opts, log=lambda m: None)
    assert log.read_text().split() == ["0", "1", "2", "3", "0"]
    sweep.run_sweep(tasks, tmp_path / "cache", SweepOptions(no_dask=True, progress=False, fresh=True),
                    log=lambda m: None)
    assert len(log.read_text().split()) == 9


def timed(cfg):
    # a result with its own timing fields, and an input path that is not part of the identity
    return {"y": cfg["x"] + 1, "seen": Path(cfg["path"]).name, "timings": {"inner_s": 0.25}}


def test_timings_kept_apart_and_inputs_not_hashed(tmp_path):
    opts = SweepOptions(no_dask=True, progress=False)
    a = Task(timed, {"x": 1}, label="t1", inputs={"path": str(tmp_path / "a.h5")})
    b = Task(timed, {"x": 1}, label="t1", inputs={"path": "/elsewhere/a.h5"})
    assert a.key == b.key == Task(timed, {"x": 1}).key  # where the input lies is not what the task is
    rec: dict = {}
    out = sweep.run_sweep([a], tmp_path / "c", opts, log=lambda m: None, timings=rec)
    assert out == [{"y": 2, "seen": "a.h5"}]  # the result holds no timing
    assert set(rec["t1"]) == {"wall_s", "worker", "inner_s", "cached"} and rec["t1"]["cached"] is False
    doc = json.loads((tmp_path / "c" / f"{a.key}.json").read_text())
    assert "path" not in doc["config"] and doc["timings"]["inner_s"] == 0.25 and "timings" not in doc["result"]
    # resumed from the cache (moved inputs): the same results, the timing record says cached
    rec2: dict = {}
    assert sweep.run_sweep([b], tmp_path / "c", opts, log=lambda m: None, timings=rec2) == out
    assert rec2["t1"]["cached"] is True and rec2["t1"]["inner_s"] == 0.25
    with pytest.raises(ConfigError, match="share the key 'x'"):
        Task(timed, {"x": 1}, inputs={"x": 2})


@pytest.mark.parametrize("damage", ["{truncated", "", '{"format": "margnet-sweep-task/1"}', "LIST", "OTHER"])
def test_damaged_cache_entries_are_recomputed(tmp_path, damage):
    log = tmp_path / "calls.txt"
    opts = SweepOptions(no_dask=True, progress=False)
    t = Task(square, {"x": 5, "log": str(log)})
    sweep.run_sweep([t], tmp_path / "c", opts, log=lambda m: None)
    p = tmp_path / "c" / f"{t.key}.json"
    doc = json.loads(p.read_text())
    if damage == "LIST":  # valid JSON, right task, but a result that is not a table
        p.write_text(json.dumps({**doc, "result": [25]}))
    elif damage == "OTHER":  # another task's entry under this name (a copied or renamed file)
        p.write_text(json.dumps({**doc, "config": {"x": 6}}))
    else:
        p.write_text(damage)
    msgs = []
    assert sweep.run_sweep([t], tmp_path / "c", opts, log=msgs.append)[0]["y"] == 25
    assert "1 damaged cache entries recomputed" in msgs[0] and log.read_text().split() == ["5", "5"]
    assert json.loads(p.read_text())["result"]["y"] == 25  # rewritten whole
    msgs.clear()
    sweep.run_sweep([t], tmp_path / "c", opts, log=msgs.append)
    assert "1 cached, 0 to run (" in msgs[0]


def test_content_sha256_follows_bytes(tmp_path):
    import hashlib

    p = tmp_path / "f.bin"
    p.write_bytes(b"abc")
    assert sweep.content_sha256(p) == hashlib.sha256(b"abc").hexdigest()
    p.write_bytes(b"abcd")
    os.utime(p, ns=(1, 2))  # a new size and mtime: hashed again
    assert sweep.content_sha256(p) == hashlib.sha256(b"abcd").hexdigest()
    q = tmp_path / "g.bin"
    q.write_bytes(b"abcd")
    assert sweep.content_sha256(q) == sweep.content_sha256(p)  # same bytes, same identity, any path
    with pytest.raises(DataError, match="missing.bin"):
        sweep.content_sha256(tmp_path / "missing.bin")


def test_in_process_failures_reported_after_others_cached(tmp_path):
    opts = SweepOptions(no_dask=True, progress=False)
    tasks = [Task(square, {"x": 1}), Task(fail, {"x": 7}, label="bad-one"), Task(not_a_dict, {"x": 2})]
    with pytest.raises(SweepError, match=r"2 of 3 tasks failed; first: bad-one: RuntimeError: bad config 7"):
        sweep.run_sweep(tasks, tmp_path, opts, log=lambda m: None)
    assert (tmp_path / f"{tasks[0].key}.json").exists()
    assert not (tmp_path / f"{tasks[1].key}.json").exists()


def test_dask_local_cluster_retry_and_resume(tmp_path):
    """Real LocalCluster: results, worker thread env, a worker killed once, cache resume."""
    messages = []
    opts = SweepOptions(n_workers=2, retries=2, progress=False, dashboard_address=":0")
    tasks = [Task(square, {"x": x}) for x in range(5)] + [Task(die_once, {"marker": str(tmp_path / "m")})]
    out = sweep.run_sweep(tasks, tmp_path / "cache", opts, log=messages.append)
    assert [r["y"] for r in out[:5]] == [0, 1, 4, 9, 16]
    assert {r["threads"] for r in out[:5]} == {"1"}
    assert all(r["pid"] != os.getpid() for r in out)  # ran in worker processes
    assert out[5]["survived"] and (tmp_path / "m").read_text() == "died"
    assert any("dashboard" in m for m in messages) and any("2 workers" in m for m in messages)
    # every task is cached now: the second run needs no cluster at all
    messages.clear()
    again = sweep.run_sweep(tasks, tmp_path / "cache", opts, log=messages.append)
    assert again == out and "6 cached, 0 to run" in messages[0]


def test_dask_exception_retried_then_reported(tmp_path):
    opts = SweepOptions(n_workers=1, retries=1, progress=False, dashboard_address="")
    with pytest.raises(SweepError, match="1 of 2 tasks failed.*RuntimeError"):
        sweep.run_sweep([Task(square, {"x": 3}), Task(fail, {"x": 1, "log": str(tmp_path / "calls")})],
                        tmp_path / "cache", opts, log=lambda m: None)
    assert len(list((tmp_path / "cache").glob("*.json"))) == 1
    assert (tmp_path / "calls").read_text().split() == ["call", "call"]  # ran once + 1 retry


def always_die(cfg):
    os._exit(9)


def test_dask_worker_that_always_dies_is_reported(tmp_path):
    opts = SweepOptions(n_workers=1, retries=1, progress=False, dashboard_address="")
    with pytest.raises(SweepError, match="KilledWorker"):
        sweep.run_sweep([Task(always_die, {})], tmp_path, opts, log=lambda m: None)


def test_existing_scheduler_address(tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cl:
        msgs = []
        out = sweep.run_sweep([Task(square, {"x": 6})], tmp_path, SweepOptions(scheduler=cl.scheduler_address,
                              progress=False), log=msgs.append)
    assert out[0]["y"] == 36
    assert cl.scheduler_address in msgs[0]


def test_session_reuses_one_cluster(tmp_path):
    msgs = []
    opts = SweepOptions(n_workers=2, progress=False, dashboard_address="")
    with sweep.session(opts, log=msgs.append):
        a = sweep.run_sweep([Task(square, {"x": x}) for x in range(4)], tmp_path, opts, log=msgs.append)
        b = sweep.run_sweep([Task(square, {"x": x}) for x in range(4, 8)], tmp_path, opts, log=msgs.append)
    assert [r["y"] for r in a + b] == [x * x for x in range(8)]
    assert sum("dask: scheduler" in m for m in msgs) == 1
    assert len({r["pid"] for r in a + b}) <= 2  # the same two worker processes ran both sweeps
