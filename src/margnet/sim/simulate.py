"""Database generation: maneuvers (or replayed trajectories) -> bench -> sensors -> HDF5.

Reproducibility: the master seed feeds ``numpy.random.SeedSequence(seed)``; child 0
plans the scenarios (durations, class order), children ``1..n`` are the scenarios'
seeds (stored per scenario, 63-bit integers). A scenario depends only on its own seed
and the config, so the database is the same for any number of worker processes; the
writer stores scenarios in generation order and HDF5 files carry no timestamps, so the
same seed gives the same bytes.

Parallelism: scenarios run in a ``spawn`` process pool (safe with numba and threads)
with a bounded window of scenarios in flight, so memory stays at a few scenarios.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import multiprocessing
import os
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import ConfigError
from margnet.core.frames import (
    G_WORLD_MPS2,
    GRAVITY_MPS2,
    euler_rates_to_body_rates,
    quat_canonical,
    quat_from_euler,
    quat_to_matrix,
)
from margnet.core.records import Scenario, Trajectory, TruthRecord
from margnet.io.database import DatabaseWriter
from margnet.sim.bench import JOINTS, BenchConfig, run_bench
from margnet.sim.magnetic import Disturbances, MagneticConfig, draw_disturbances, earth_field_enu, field_world
from margnet.sim.sensors import SensorConfig, draw_errors, measure
from margnet.trajectories.maneuvers import KINDS, ManeuverConfig, check_kind, generate, resample

#: scale presets: total duration (s), scenario duration range (s), minimum scenario count
PRESETS: dict[str, dict] = {
    # quick: 15 scenarios of 20 s (the shortest that holds a 15-s evaluation window), two or more per class,
    # so a seeded 70/15/15 split rarely leaves a class out of training (docs/sim.md)
    "quick": {"total_duration_s": 300.0, "duration_range_s": (20.0, 24.0), "min_scenarios": 15},
    "paper": {"total_duration_s": 2500.0, "duration_range_s": (30.0, 180.0), "min_scenarios": 25},
}
DEFAULT_CLASSES = ("hover", "random", "elevation", "roll", "flip", "loop", "mixed")
#: Bounds beyond which a config value is a mistake, not a setting: 27.8 h of data, 1-h scenarios,
#: 100 kHz, 10 000 scenarios, 1e8 samples (a database takes ~310 bytes per sample: ~31 GB).
MAX_TOTAL_S = 1e5
MAX_SCENARIO_S = 3600.0
MAX_RATE_HZ = 1e5
MAX_SCENARIOS = 10_000
MAX_SAMPLES = 1e8


@dataclass
class SimConfig:
    """Everything that defines a database. ``None`` fields take the ``scale`` preset's value."""

    scale: Literal["quick", "paper"] = "quick"
    total_duration_s: float | None = None
    duration_range_s: tuple[float, float] | None = None
    min_scenarios: int | None = None
    classes: list[str] = field(default_factory=lambda: list(DEFAULT_CLASSES))
    rate_hz: float = 1000.0
    maneuvers: ManeuverConfig = field(default_factory=ManeuverConfig)
    bench: BenchConfig = field(default_factory=BenchConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    magnetic: MagneticConfig = field(default_factory=MagneticConfig)

    def __post_init__(self):
        if self.scale not in PRESETS:
            raise ConfigError(f"scale must be one of {', '.join(PRESETS)}, got {self.scale!r}")
        if not (self.rate_hz > 0 and math.isfinite(self.rate_hz)):
            raise ConfigError(f"rate_hz must be positive, got {self.rate_hz}")
        if self.rate_hz > MAX_RATE_HZ:
            raise ConfigError(f"rate_hz {self.rate_hz:g} is out of range (at most {MAX_RATE_HZ:g} Hz)")
        if self.rate_hz < self.maneuvers.fit_knot_hz:
            raise ConfigError(f"rate_hz {self.rate_hz} is below maneuvers.fit_knot_hz {self.maneuvers.fit_knot_hz}")
        if not self.classes:
            raise ConfigError("classes is empty (valid: " + ", ".join(KINDS) + ")")
        for k in self.classes:
            check_kind(k)
        if self.total_duration_s is not None and not self.total_duration_s > 0:
            raise ConfigError(f"total_duration_s must be positive, got {self.total_duration_s}")
        if self.total_duration_s is not None and self.total_duration_s > MAX_TOTAL_S:
            raise ConfigError(f"total_duration_s {self.total_duration_s:g} s is out of range "
                              f"(at most {MAX_TOTAL_S:g} s = {MAX_TOTAL_S / 3600:.1f} h)")
        if self.duration_range_s is not None:
            lo, hi = self.duration_range_s
            if not 0 < lo <= hi:
                raise ConfigError(f"duration_range_s: need 0 < low <= high, got ({lo}, {hi})")
            if hi > MAX_SCENARIO_S:
                raise ConfigError(f"duration_range_s: high {hi:g} s is out of range (at most {MAX_SCENARIO_S:g} s)")
        if self.min_scenarios is not None and self.min_scenarios < 1:
            raise ConfigError(f"min_scenarios must be >= 1, got {self.min_scenarios}")
        if self.min_scenarios is not None and self.min_scenarios > MAX_SCENARIOS:
            raise ConfigError(f"min_scenarios {self.min_scenarios} is out of range (at most {MAX_SCENARIOS})")
        if self.total_duration_s is not None and self.total_duration_s * self.rate_hz > MAX_SAMPLES:
            raise ConfigError(f"total_duration_s {self.total_duration_s:g} s at rate_hz {self.rate_hz:g} is "
                              f"{self.total_duration_s * self.rate_hz:.3g} samples (at most {MAX_SAMPLES:g})")

    def resolved(self) -> SimConfig:
        """A copy with the preset's values filled in (what is recorded in the database).

        Checks that the scenario plan is possible (:func:`check_plan`): only here, once the
        scale is final, since keys left out take the preset's values.
        """
        p = PRESETS[self.scale]
        r = dataclasses.replace(
            self,
            total_duration_s=self.total_duration_s if self.total_duration_s is not None else p["total_duration_s"],
            duration_range_s=tuple(self.duration_range_s or p["duration_range_s"]),
            min_scenarios=self.min_scenarios if self.min_scenarios is not None else p["min_scenarios"],
        )
        check_plan(r.total_duration_s, *r.duration_range_s, r.min_scenarios)
        return r


@dataclass
class Task:
    """One scenario to simulate."""

    index: int
    name: str
    kind: str
    duration_s: float
    seed: int
    traj: Trajectory | None = None


def _seed_int(ss: np.random.SeedSequence) -> int:
    a, b = ss.generate_state(2, np.uint32)
    return int((int(a) << 31) ^ int(b)) & ((1 << 63) - 1)


def check_plan(total: float, lo: float, hi: float, n_min: int) -> int:
    """Number of scenarios of a plan (``max(n_min, ceil(total / mid))``); ConfigError when it cannot total ``total``."""
    n = max(n_min, math.ceil(total / (0.5 * (lo + hi))))
    if n * lo > total + 1e-9 or n * hi < total - 1e-9:
        raise ConfigError(f"min_scenarios {n_min}, duration_range_s ({lo:g}, {hi:g}) and total_duration_s {total:g}: "
                          f"impossible scenario plan ({n} scenarios of {lo:g}-{hi:g} s cannot total {total:g} s)")
    return n


def plan_durations(total: float, lo: float, hi: float, n_min: int, rng: np.random.Generator, rate_hz: float):
    """Scenario durations in ``[lo, hi]`` summing to ``total`` (whole samples), at least ``n_min`` of them.

    ``n = max(n_min, ceil(total / mid))``; uniform draws are rescaled to the total and
    clipped into the range until both hold (water filling), then rounded to samples with
    the rounding remainder given to the scenario with the most room.
    """
    n = check_plan(total, lo, hi, n_min)
    d = rng.uniform(lo, hi, n)
    for _ in range(100):
        d = np.clip(d * (total / d.sum()), lo, hi)
        if abs(d.sum() - total) < 1e-9 * total:
            break
    samples = np.round(d * rate_hz).astype(np.int64)
    samples[np.argmax(np.minimum(samples - lo * rate_hz, hi * rate_hz - samples))] += \
        int(round(total * rate_hz)) - int(samples.sum())
    return samples / rate_hz


def plan(cfg: SimConfig, seed: int, trajectories: list[Trajectory] | None = None) -> list[Task]:
    """Scenario list (names, classes, durations, seeds) for a seed; replays ``trajectories`` if given."""
    cfg = cfg.resolved()
    root = np.random.SeedSequence(int(seed))
    if trajectories is not None:
        kids = root.spawn(len(trajectories) + 1)[1:]
        out = []
        for i, tr in enumerate(trajectories):
            tr = resample(tr, cfg.rate_hz)
            kind = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in (tr.kind or "replay")) or "replay"
            out.append(Task(i, f"{i:03d}_{kind}", kind, tr.duration_s, _seed_int(kids[i]), tr))
        return out
    planner = np.random.default_rng(root.spawn(1)[0])
    lo, hi = cfg.duration_range_s
    durs = plan_durations(cfg.total_duration_s, lo, hi, cfg.min_scenarios, planner, cfg.rate_hz)
    classes = list(cfg.classes)
    order: list[str] = []
    while len(order) < len(durs):  # every class appears, in shuffled rounds
        order += [classes[j] for j in planner.permutation(len(classes))]
    kids = np.random.SeedSequence(int(seed)).spawn(len(durs) + 1)[1:]
    return [Task(i, f"{i:03d}_{order[i]}", order[i], float(durs[i]), _seed_int(kids[i])) for i in range(len(durs))]


def truth_from_state(t_s, q, qd, qdd, field_uT, rate_hz: float) -> TruthRecord:
    """Ground truth of the MARG unit from the bench state ``[x, y, z, roll, pitch, yaw]`` and world field."""
    quat = quat_canonical(quat_from_euler(q[:, 3:6]))
    R = quat_to_matrix(quat)
    acc = qdd[:, :3]
    sf = np.einsum("nji,nj->ni", R, acc - G_WORLD_MPS2)
    mag = np.einsum("nji,nj->ni", R, field_uT)
    return TruthRecord(t_s=np.asarray(t_s, dtype=float), pos_m=q[:, :3].copy(), vel_mps=qd[:, :3].copy(),
                       acc_mps2=acc.copy(), quat_wxyz=quat, gyr_rads=euler_rates_to_body_rates(q[:, 3:], qd[:, 3:]),
                       sf_mps2=sf, mag_uT=mag, joints=q.copy(), rate_hz=rate_hz)


def simulate_scenario(task: Task, cfg: SimConfig) -> Scenario:
    """Simulate one scenario: trajectory -> bench -> field -> sensors."""
    ss_man, ss_dist, ss_err, ss_noise = np.random.SeedSequence(task.seed).spawn(4)
    if task.traj is not None:
        tr = task.traj
    else:
        tr = generate(task.kind, task.duration_s, np.random.default_rng(ss_man), cfg.maneuvers, cfg.rate_hz,
                      name=task.name)
    bench = run_bench(tr.t_s, tr.q_d, tr.qd_d, tr.qdd_d, cfg.bench)
    dist = draw_disturbances(cfg.magnetic, np.random.default_rng(ss_dist), tr.t_s, tr.q_d[:, :3]) \
        if cfg.magnetic.disturbed_share > 0 else Disturbances.none()
    h_world = field_world(bench.t_s, bench.q[:, :3], dist, cfg.magnetic)
    truth = truth_from_state(bench.t_s, bench.q, bench.qd, bench.qdd, h_world, cfg.rate_hz)
    err = draw_errors(cfg.sensors, np.random.default_rng(ss_err))
    marg = measure(truth, cfg.sensors, err, ss_noise)
    marg.source = task.name
    meta = {"seed": task.seed, "tracking_rms": bench.tracking_rms, "disturbed": dist.active,
            "disturbances": dist.as_meta(), "sensor_errors": err.as_meta(),
            "maneuver": {k: v for k, v in tr.meta.items()}}
    return Scenario(name=task.name, kind=task.kind, truth=truth, marg=marg, meta=meta)


def _run_one(args):
    task, cfg = args
    return simulate_scenario(task, cfg)


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    """Make spawned workers use one BLAS / OpenMP thread each (no oversubscription)."""
    keys = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
    old = {k: os.environ.get(k) for k in keys}
    os.environ.update({k: "1" for k in keys})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def iter_scenarios(tasks: list[Task], cfg: SimConfig, workers: int = 1) -> Iterator[Scenario]:
    """Yield simulated scenarios in task order, computed by ``workers`` processes."""
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield simulate_scenario(t, cfg)
        return
    window = 2 * workers
    # the environment must hold while workers start (they are spawned on demand)
    with _single_threaded_children():
        ex = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
        try:
            pending: deque = deque()
            it = iter(tasks)
            for t in it:
                pending.append(ex.submit(_run_one, (t, cfg)))
                if len(pending) >= window:
                    break
            while pending:
                sc = pending.popleft().result()
                nxt = next(it, None)
                if nxt is not None:
                    pending.append(ex.submit(_run_one, (nxt, cfg)))
                yield sc
        finally:
            ex.shutdown(wait=True, cancel_futures=True)


def overall_tracking(per_scenario: list[tuple[int, dict]]) -> dict[str, float]:
    """Sample-weighted RMS tracking error per joint over all scenarios, plus the position / angle maxima."""
    n_tot = sum(n for n, _ in per_scenario)
    out = {j: float(np.sqrt(sum(n * d[j] ** 2 for n, d in per_scenario) / n_tot)) for j in JOINTS}
    out["max_pos_m"] = max(out[j] for j in JOINTS[:3])
    out["max_ang_rad"] = max(out[j] for j in JOINTS[3:])
    return out


def run_simulation(cfg: SimConfig, seed: int, out: str | Path, *, workers: int | None = None,
                   trajectories: list[Trajectory] | None = None, source: str = "maneuvers",
                   on_scenario: Callable[[int, int, Scenario], None] | None = None) -> dict:
    """Simulate the whole database into ``out`` (atomically); returns the JSON summary.

    ``workers=None`` uses one process per 600 s of data, at most the CPU count.

    Returns
    -------
    dict
        ``{"scenarios", "duration_s", "samples", "wall_s", "tracking_rms"}``, the last
        being :func:`overall_tracking` (m for x, y, z; rad for roll, pitch, yaw).
    """
    t0 = time.perf_counter()
    cfg = cfg.resolved()
    tasks = plan(cfg, seed, trajectories)
    if workers is None:
        # one worker per 600 s of data: a spawned worker's start-up outweighs a smaller share (docs/sim.md)
        total = sum(t.duration_s for t in tasks)
        workers = min(os.cpu_count() or 1, max(1, math.ceil(total / 600.0)))
    workers = max(1, min(int(workers), len(tasks)))
    record = {**to_dict(cfg), "source": source}
    tracking: list[tuple[int, dict]] = []
    samples = 0
    with DatabaseWriter(out, record, seed, rate_hz=cfg.rate_hz, earth_field_uT=earth_field_enu(cfg.magnetic),
                        gravity_mps2=GRAVITY_MPS2) as w:
        for i, sc in enumerate(iter_scenarios(tasks, cfg, workers)):
            w.add(sc)
            n = sc.truth.t_s.shape[0]
            samples += n
            tracking.append((n, sc.meta["tracking_rms"]))
            if on_scenario is not None:
                on_scenario(i + 1, len(tasks), sc)
    return {"scenarios": len(tasks), "duration_s": samples / cfg.rate_hz, "samples": samples,
            "wall_s": round(time.perf_counter() - t0, 3), "tracking_rms": overall_tracking(tracking)}
