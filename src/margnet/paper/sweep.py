"""Sweep runner: many ``(function, config) -> JSON result`` tasks on Dask, cached on disk.

A *task* is an importable function (``"package.module:function"`` or the function
object), a JSON-able config dict and optional ``inputs`` (where its input files are);
the function is called as ``fn({**config, **inputs})`` and returns a JSON-able dict.
Each task is identified by ``provenance.config_hash({"fn": path, "config": config})``
-- ``inputs`` are not part of it: the config names input files by their content
(:func:`content_sha256`), so a folder copied or moved elsewhere keeps its cache -- and
its result is stored as ``<cache_dir>/<hash>.json`` (atomic write), so a re-run, or a
sweep interrupted half-way, computes only the tasks without a valid cache file. Cache
entries are checked on read (format, key, function, config, result); a damaged one is
recomputed and overwritten. The cache key is the function path and config only: after
changing the code behind a task, run with ``fresh=True`` (or delete the cache folder).

Timings: a task result's optional ``"timings"`` dict, the task's wall time and its
worker are kept apart from the result (the cache entry's ``timings``; the ``timings=``
record of :func:`run_sweep`), so the results a sweep returns hold no timing and a
resumed sweep returns exactly what a clean one does.

Execution
---------
* Default: a ``dask.distributed.LocalCluster`` of worker *processes*, one thread
  each, as many workers as the machine has cores (``os.sched_getaffinity``).
* ``scheduler="tcp://host:8786"``: use an existing cluster (``dask scheduler`` plus
  ``dask worker`` on other machines); results come back to this process, which is
  the only one writing the cache, so workers need no shared disk.
* ``no_dask=True``: run in this process, one task after another (tests, debugging,
  ``pdb``).

Each worker runs with ``OMP/MKL/OPENBLAS/NUMBA_NUM_THREADS=1`` and torch limited to
one thread, so N workers use N cores instead of N x N threads. A task that raises is
re-run up to ``retries`` times (dask ``retries=``); a task whose worker *dies*
(segfault, OOM kill, ``os._exit``) is re-scheduled on a fresh worker by the
scheduler, up to ``retries`` deaths on a local cluster (dask's
``distributed.scheduler.allowed-failures``; an external scheduler keeps its own
setting). The dashboard address is printed (it needs the ``bokeh`` package).
Tasks that still fail are reported together at the end in one
:class:`SweepError`; every task that succeeded is cached by then.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import os
import socket
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from margnet.core.config import json_plain
from margnet.core.errors import ConfigError, DataError, MargnetError
from margnet.core.progress import console, progress
from margnet.core.provenance import code_version, config_hash, write_json_atomic

CACHE_FORMAT = "margnet-sweep-task/2"
#: Environment of every worker process: one BLAS / OpenMP / numba thread (no oversubscription).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}


class SweepError(MargnetError):
    """Some tasks of a sweep failed (the others are cached)."""


def fn_path(fn: str | Callable) -> str:
    """``"module:qualname"`` of a task function (the form stored in the cache and hashed)."""
    if isinstance(fn, str):
        if ":" not in fn:
            mod, _, name = fn.rpartition(".")
            if not mod:
                raise ConfigError(f"task function {fn!r}: expected 'package.module:function'")
            return f"{mod}:{name}"
        return fn
    mod, qual = getattr(fn, "__module__", None), getattr(fn, "__qualname__", None)
    if not mod or not qual or "<" in qual:
        raise ConfigError(f"task function {fn!r} is not importable (lambda or nested function)")
    return f"{mod}:{qual}"


def resolve(path: str) -> Callable:
    """Import the function named by ``"module:qualname"``."""
    mod, _, qual = fn_path(path).partition(":")
    try:
        obj: Any = importlib.import_module(mod)
        for part in qual.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as e:
        raise ConfigError(f"cannot import task function {path!r}: {e}") from None
    if not callable(obj):
        raise ConfigError(f"task function {path!r} is not callable")
    return obj


@dataclass
class Task:
    """One unit of a sweep: ``fn(config) -> dict``.

    Attributes
    ----------
    fn : str or callable
        ``"package.module:function"`` or an importable function.
    config : dict
        JSON-able arguments; with ``fn`` it defines the task's identity (hash).
    label : str
        Shown in progress and error messages (defaults to the hash).
    inputs : dict
        Extra arguments that locate the task's inputs (file paths): passed to ``fn`` with
        ``config`` but not hashed nor cached, so ``config`` must identify those inputs by
        content (e.g. ``dataset_sha256``).
    """

    fn: str | Callable
    config: dict
    label: str = ""
    inputs: dict = field(default_factory=dict)
    key: str = field(init=False)

    def __post_init__(self):
        try:
            canon = json.loads(json.dumps(self.config, sort_keys=True))
        except (TypeError, ValueError) as e:
            raise ConfigError(f"task config is not JSON-able: {e}") from None
        self.config = canon
        clash = sorted(set(self.inputs) & set(canon))
        if clash:
            raise ConfigError(f"task inputs and config share the key {clash[0]!r}")
        self.key = config_hash({"fn": fn_path(self.fn), "config": canon})
        if not self.label:
            self.label = self.key

    @property
    def arguments(self) -> dict:
        """What ``fn`` is called with: the config and the inputs."""
        return {**self.config, **self.inputs}


def content_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (remembered per path, size and mtime within a process)."""
    p = Path(path).resolve()
    try:
        st = p.stat()
    except OSError as e:
        raise DataError(f"cannot read input: {e.strerror}", p) from None
    return _sha256(str(p), st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=256)
def _sha256(path: str, _size: int, _mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _json_ready(obj):
    """Result -> plain JSON types (numpy scalars / arrays allowed), or a TypeError naming the culprit."""
    try:
        return json_plain(obj, allow_nan=False)
    except TypeError as e:
        raise TypeError(f"task result: {e}") from None


def _limit_threads() -> None:
    # BLAS / OpenMP read WORKER_ENV at process start; torch keeps its own pool
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def execute(fn: str | Callable, config: dict, limit_threads: bool = True) -> dict:
    """Run one task; returns ``{"result", "timings"}`` (runs on the worker).

    ``timings`` holds ``wall_s``, ``worker`` and whatever the result's own ``"timings"``
    dict held (taken out of the result).
    """
    func = resolve(fn) if isinstance(fn, str) else fn
    if limit_threads:
        _limit_threads()
    t0 = time.perf_counter()
    result = func(config)
    wall = time.perf_counter() - t0
    if not isinstance(result, dict):
        raise TypeError(f"task function {fn_path(fn)} returned {type(result).__name__}, expected a dict")
    result = dict(result)
    own = result.pop("timings", None) or {}
    timings = {"wall_s": wall, "worker": f"{socket.gethostname()}:{os.getpid()}", **own}
    return {"result": _json_ready(result), "timings": _json_ready(timings)}


class Cache:
    """Folder of ``<hash>.json`` task results (atomic writes; damaged or foreign files are recomputed)."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.damaged = 0  # entries found but unusable since this Cache was made

    def path(self, task: Task) -> Path:
        return self.folder / f"{task.key}.json"

    def entry(self, task: Task) -> dict | None:
        """The cache entry of ``task`` (``result``, ``timings``), or None when missing or damaged.

        Damaged = unreadable, not JSON, another format, or a key / function / config that
        is not this task's, or a result that is not a table; it is counted in ``damaged``
        and recomputed (the new result overwrites it).
        """
        p = self.path(task)
        try:
            doc = json.loads(p.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            self.damaged += 1
            return None
        if (not isinstance(doc, dict) or doc.get("format") != CACHE_FORMAT or doc.get("key") != task.key
                or doc.get("fn") != fn_path(task.fn) or doc.get("config") != task.config
                or not isinstance(doc.get("result"), dict) or not isinstance(doc.get("timings", {}), dict)):
            self.damaged += 1
            return None
        return doc

    def load(self, task: Task) -> dict | None:
        """The cached result of ``task``, or None (missing, damaged or for another task)."""
        doc = self.entry(task)
        return None if doc is None else doc["result"]

    def store(self, task: Task, out: dict) -> None:
        write_json_atomic(self.path(task), {
            "format": CACHE_FORMAT, "key": task.key, "fn": fn_path(task.fn), "label": task.label,
            "config": task.config, "result": out["result"], "timings": out.get("timings", {}),
            "code_version": code_version(),
        })


def default_workers() -> int:
    """Cores available to this process."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class SweepOptions:
    """How a sweep runs (see the module docstring).

    Attributes
    ----------
    scheduler : str or None
        Address of an existing Dask scheduler; None starts a LocalCluster.
    n_workers : int or None
        LocalCluster workers; None = the machine's cores.
    no_dask : bool
        Run in-process, sequentially.
    retries : int
        Re-runs of a task after an exception, and worker deaths tolerated per task.
    fresh : bool
        Ignore (and overwrite) cached results.
    dashboard_address : str
        LocalCluster dashboard (``":0"`` for a random port, ``""`` for none).
    progress : bool
        Show a progress bar (stderr, terminals only).
    """

    scheduler: str | None = None
    n_workers: int | None = None
    no_dask: bool = False
    retries: int = 2
    fresh: bool = False
    dashboard_address: str = ":8787"
    progress: bool = True

    def __post_init__(self):
        if self.retries < 0:
            raise ValueError("retries must be >= 0")
        if self.n_workers is not None and self.n_workers < 1:
            raise ValueError("n_workers must be >= 1")


def run_sweep(tasks: Iterable[Task], cache_dir: str | Path, options: SweepOptions | None = None,
              description: str = "sweep", log: Callable[[str], None] | None = None,
              timings: dict | None = None) -> list[dict]:
    """Run ``tasks`` (cached ones are skipped) and return their results in task order.

    Parameters
    ----------
    tasks : iterable of Task
        Duplicates (same hash) run once.
    cache_dir : path
        Folder of cached results (created).
    options : SweepOptions
    description : str
        Progress-bar label.
    log : callable, optional
        Receives one-line status messages (dashboard address, counts); default: stderr.
    timings : dict, optional
        Filled with ``label -> {"wall_s", "worker", ..., "cached"}`` per task (from the
        cache entry for cached tasks); the results themselves hold no timing.

    Raises
    ------
    SweepError
        After every task has finished, when some failed (the rest are cached).
    """
    opts = options or SweepOptions()
    say = log or (lambda m: console.print(m, highlight=False, soft_wrap=True))
    tasks = list(tasks)
    cache = Cache(cache_dir)
    results: dict[str, dict] = {}
    times: dict[str, dict] = {}
    todo: dict[str, Task] = {}
    for t in tasks:
        if t.key in results or t.key in todo:
            continue
        hit = None if opts.fresh else cache.entry(t)
        if hit is not None:
            results[t.key] = hit["result"]
            times[t.key] = {**hit.get("timings", {}), "cached": True}
        else:
            todo[t.key] = t
    n_total = len(results) + len(todo)
    damaged = f", {cache.damaged} damaged cache entries recomputed" if cache.damaged else ""
    say(f"{description}: {n_total} tasks, {len(results)} cached, {len(todo)} to run{damaged} "
        f"({'in-process' if opts.no_dask else opts.scheduler or 'local Dask cluster'}); cache {cache.folder}")
    failures: list[tuple[Task, BaseException]] = []
    with progress(disable=not opts.progress) as bar:
        job = bar.add_task(description, total=n_total, completed=len(results), info="")

        def done(t: Task, out: dict) -> None:
            cache.store(t, out)
            results[t.key] = out["result"]
            times[t.key] = {**out.get("timings", {}), "cached": False}
            bar.update(job, advance=1, info=t.label[:40])

        if todo and opts.no_dask:
            for t in todo.values():
                try:
                    done(t, execute(t.fn, t.arguments, limit_threads=False))
                except Exception as e:  # noqa: BLE001 - reported together below
                    failures.append((t, e))
                    bar.update(job, advance=1, info=f"FAILED {t.label[:33]}")
        elif todo:
            failures = _run_dask(list(todo.values()), opts, done, say, bar, job)
    if failures:
        t, e = failures[0]
        raise SweepError(f"{len(failures)} of {n_total} tasks failed; first: {t.label}: {type(e).__name__}: "
                         f"{str(e).splitlines()[0] if str(e) else ''} (finished tasks are cached in {cache.folder}; "
                         f"re-run to retry only the failed ones)")
    if timings is not None:
        for t in tasks:
            timings.setdefault(t.label, times[t.key])
    return [results[t.key] for t in tasks]


_ACTIVE: list = []  # [(options, client)] of the innermost open session()


def _connect(opts: SweepOptions, n_tasks: int | None):
    """(client, cluster or None) for ``opts``: the external scheduler or a new LocalCluster."""
    import dask  # lazy: heavy, only a dask sweep needs it
    from distributed import Client, LocalCluster  # lazy: heavy, only a dask sweep needs it

    # allowed-failures is read when the scheduler starts: it must be set around LocalCluster()
    with dask.config.set({"distributed.scheduler.allowed-failures": opts.retries}):
        try:
            if opts.scheduler:
                return Client(opts.scheduler), None
            n = opts.n_workers or default_workers()
            if n_tasks is not None:
                n = min(n, n_tasks)
            # the scheduler always serves HTTP (health routes); with no dashboard asked for, put it on a
            # random port so that it never collides with another cluster's 8787
            dash = {"dashboard_address": opts.dashboard_address} if opts.dashboard_address else {
                "dashboard_address": ":0", "scheduler_kwargs": {"dashboard": False}}
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, env=dict(WORKER_ENV), **dash)
            return Client(cluster), cluster
        except OSError as e:
            raise SweepError(f"cannot reach the Dask scheduler {opts.scheduler or '(local)'}: {e}") from None


def _announce(client, opts: SweepOptions, say) -> None:
    link = client.dashboard_link if (opts.scheduler or opts.dashboard_address) else None
    try:
        import bokeh  # noqa: F401
    except ImportError:
        link = f"{link} (install bokeh to serve it)" if link else None
    nw = len(client.scheduler_info().get("workers", {}))
    say(f"dask: scheduler {client.scheduler.address}, {nw} workers" + (f", dashboard {link}" if link else ""))


@contextlib.contextmanager
def session(opts: SweepOptions, log: Callable[[str], None] | None = None):
    """Keep one cluster (or scheduler connection) open for every :func:`run_sweep` with ``opts`` inside.

    Starting a LocalCluster costs seconds; a reproduction runs six sweeps. With
    ``no_dask`` this does nothing.
    """
    if opts.no_dask:
        yield None
        return
    client, cluster = _connect(opts, None)
    _announce(client, opts, log or (lambda m: console.print(m, highlight=False, soft_wrap=True)))
    _ACTIVE.append((opts, client))
    try:
        yield client
    finally:
        _ACTIVE.pop()
        client.close()
        if cluster is not None:
            cluster.close()


def _run_dask(todo: Sequence[Task], opts: SweepOptions, done, say, bar, job) -> list[tuple[Task, BaseException]]:
    from distributed import as_completed  # lazy: heavy, only a dask sweep needs it

    failures: list[tuple[Task, BaseException]] = []
    shared = next((c for o, c in reversed(_ACTIVE) if o is opts), None)
    client, cluster = (shared, None) if shared is not None else _connect(opts, len(todo))
    try:
        if shared is None:
            _announce(client, opts, say)
        futures = {}
        for t in todo:
            f = client.submit(execute, t.fn, t.arguments, key=f"margnet-{t.key}", retries=opts.retries, pure=False)
            futures[f] = t
        resubmits: dict[str, int] = {}
        ac = as_completed(futures)
        for f in ac:
            t = futures.pop(f)
            if f.status == "finished":
                done(t, f.result())
            elif f.status == "error":
                failures.append((t, f.exception()))
                bar.update(job, advance=1, info=f"FAILED {t.label[:33]}")
            else:
                # "cancelled" / "lost": the scheduler dropped the task (e.g. its worker died while the
                # scheduler was busy); submit it again under a fresh key, within the retry budget
                k = resubmits.get(t.key, 0) + 1
                resubmits[t.key] = k
                say(f"task {t.label}: {f.status} on the scheduler (try {k} of {opts.retries})")
                if k > opts.retries:
                    failures.append((t, RuntimeError(f"task {f.status} {k} times (workers lost?)")))
                    bar.update(job, advance=1, info=f"FAILED {t.label[:33]}")
                else:
                    nf = client.submit(execute, t.fn, t.arguments, key=f"margnet-{t.key}-r{k}",
                                       retries=opts.retries, pure=False)
                    futures[nf] = t
                    ac.add(nf)
            f.release()
    finally:
        if shared is None:
            client.close()
            if cluster is not None:
                cluster.close()
    return failures
