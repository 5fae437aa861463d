"""Database generation speed: paper scale (2500 s at 1 kHz) with N worker processes vs one process.

Times :func:`margnet.sim.simulate.run_simulation` end to end (maneuvers, bench, sensors,
HDF5 write) for ``--workers`` processes and, in the same run, the single-process baseline
on the same plan. A small warm-up run first loads (or compiles) the numba kernels so JIT
time is excluded; the spawned workers' start-up (imports, numba cache load) is included,
since every real run pays it. Also prints the per-stage split of one scenario and checks
that both databases are byte-identical (results do not depend on the worker count).

Usage::

    .venv/bin/python benchmarks/bench_sim.py [--scale paper] [--workers 2] [--no-baseline] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path


def _stage_split(cfg, seed: int) -> dict[str, float]:
    """CPU seconds of each stage for the first scenario of the plan."""
    import numpy as np

    from margnet.sim.bench import run_bench
    from margnet.sim.magnetic import draw_disturbances, field_world
    from margnet.sim.sensors import draw_errors, measure
    from margnet.sim.simulate import plan, truth_from_state
    from margnet.trajectories.maneuvers import generate

    task = plan(cfg, seed)[0]
    out = {"scenario_s": task.duration_s}
    c = time.process_time()
    tr = generate(task.kind, task.duration_s, np.random.default_rng(1), cfg.maneuvers, cfg.rate_hz)
    out["maneuver_s"], c = time.process_time() - c, time.process_time()
    b = run_bench(tr.t_s, tr.q_d, tr.qd_d, tr.qdd_d, cfg.bench)
    out["bench_s"], c = time.process_time() - c, time.process_time()
    d = draw_disturbances(cfg.magnetic, np.random.default_rng(2), tr.t_s, tr.q_d[:, :3])
    truth = truth_from_state(b.t_s, b.q, b.qd, b.qdd, field_world(b.t_s, b.q[:, :3], d, cfg.magnetic), cfg.rate_hz)
    out["truth_field_s"], c = time.process_time() - c, time.process_time()
    measure(truth, cfg.sensors, draw_errors(cfg.sensors, np.random.default_rng(3)), 4)
    out["sensors_s"] = time.process_time() - c
    return {k: round(v, 3) for k, v in out.items()}


def _cpu_s() -> float:
    """CPU seconds used so far by this process and its finished children (the spawned workers)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def accuracy_checks(seconds: float = 60.0) -> dict:
    """The issue's must-show checks: noise-off equality and measured vs configured noise density."""
    import dataclasses

    import numpy as np
    from scipy.signal import welch

    from margnet.core.frames import GRAVITY_MPS2
    from margnet.core.records import Trajectory
    from margnet.sim.magnetic import MagneticConfig, earth_field_enu
    from margnet.sim.sensors import SensorConfig, draw_errors, measure
    from margnet.sim.simulate import SimConfig, Task, simulate_scenario, truth_from_state

    rate = 1000.0
    ideal = SimConfig(sensors=SensorConfig(ideal=True), magnetic=MagneticConfig(disturbed_share=0.0)).resolved()
    ideal = dataclasses.replace(ideal, bench=dataclasses.replace(ideal.bench, model_error=0.0))
    n = int(10 * rate)
    t = np.arange(n) / rate
    hE = earth_field_enu(ideal.magnetic)
    out = {}
    for label, q0, v in (("constant_velocity", [1, 2, 3, 0, 0, 0.4], [2, -1, 0.5, 0, 0, 0]),
                         ("rotation_roll_2rads", [0] * 6, [0, 0, 0, 2.0, 0, 0]),
                         ("rotation_yaw_2rads", [0] * 6, [0, 0, 0, 0, 0, 2.0])):
        q0, v = np.array(q0, float), np.array(v, float)
        q = q0 + t[:, None] * v
        tr = Trajectory("000_check", "check", rate, t, q, np.tile(v, (n, 1)), np.zeros((n, 6)))
        sc = simulate_scenario(Task(0, "000_check", "check", 10.0, 1, tr), ideal)
        # analytic values from the *desired* motion (independent of the bench integration)
        an = truth_from_state(t, q, np.tile(v, (n, 1)), np.zeros((n, 6)), np.tile(hE, (n, 1)), rate)
        rel = lambda a, b: float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))  # noqa: E731
        out[label] = {"acc_rel": rel(sc.marg.acc_mps2, an.sf_mps2), "mag_rel": rel(sc.marg.mag_uT, an.mag_uT),
                      "gyr_abs_rads" if label == "constant_velocity" else "gyr_rel":
                      float(np.abs(sc.marg.gyr_rads).max()) if label == "constant_velocity"
                      else rel(sc.marg.gyr_rads, an.gyr_rads)}
    cfg = SensorConfig().white_noise_only()
    m_static = int(seconds * rate)
    z = np.zeros((m_static, 6))
    static = truth_from_state(np.arange(m_static) / rate, z, z, z, np.tile(hE, (m_static, 1)), rate)
    m = measure(static, cfg, draw_errors(cfg, np.random.default_rng(3)), 7)
    sig = cfg.noise_sigma(rate)
    want = {"gyr_rads": cfg.gyr_noise_dps_rthz * np.pi / 180, "acc_mps2": cfg.acc_noise_ug_rthz * 1e-6 * GRAVITY_MPS2,
            "mag_uT": sig["mag_uT"] / np.sqrt(rate / 2), "baro_m": sig["baro_m"] / np.sqrt(rate / 2)}
    dens = {}
    for key, w in want.items():
        x = np.atleast_2d(getattr(m, key).T).T
        _, p = welch(x - x.mean(0), fs=rate, nperseg=4096, axis=0)
        got = np.sqrt(p[5:-5].mean(0))
        dens[key] = {"configured": float(w), "measured": [float(g) for g in got],
                     "ratio": [round(float(g / w), 4) for g in got]}
    out["noise_density"] = dens
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", choices=["quick", "paper"], default="paper")
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the timed run (default 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-baseline", action="store_true", help="skip the single-process baseline")
    ap.add_argument("--keep", default=None, help="keep the timed database at this path")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    ap.add_argument("--checks-only", action="store_true", help="only the noise-off / noise-density checks")
    args = ap.parse_args(argv)
    if args.checks_only:
        chk = accuracy_checks()
        print(json.dumps(chk, indent=1))
        if args.json:
            Path(args.json).write_text(json.dumps(chk, indent=2) + "\n")
        return 0

    from margnet.sim.simulate import SimConfig, run_simulation

    cfg = SimConfig(scale=args.scale).resolved()
    res: dict = {"scale": args.scale, "workers": args.workers, "cpu_count": os.cpu_count(),
                 "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None}
    with tempfile.TemporaryDirectory() as td:
        t0 = time.perf_counter()
        run_simulation(SimConfig(total_duration_s=2.0, duration_range_s=(2.0, 2.0), min_scenarios=1), 0,
                       Path(td) / "warm.h5", workers=1)
        res["warmup_s"] = round(time.perf_counter() - t0, 2)
        res["stages_cpu_s"] = _stage_split(cfg, args.seed)
        out = Path(args.keep) if args.keep else Path(td) / "par.h5"
        c0 = _cpu_s()
        s = run_simulation(cfg, args.seed, out, workers=args.workers)
        res.update(samples=s["samples"], duration_s=s["duration_s"], scenarios=s["scenarios"],
                   wall_s=s["wall_s"], cpu_s=round(_cpu_s() - c0, 2), samples_per_s=round(s["samples"] / s["wall_s"]),
                   tracking_rms=s["tracking_rms"], loadavg_1min=round(os.getloadavg()[0], 2))
        print(f"{args.scale}: {s['scenarios']} scenarios, {s['duration_s']:.0f} s, {s['samples']} samples "
              f"(load average {res['loadavg_1min']})")
        print(f"  {args.workers} workers : {s['wall_s']:7.2f} s wall, {res['cpu_s']:7.2f} s CPU, "
              f"{res['samples_per_s']:>10,d} samples/s")
        if not args.no_baseline:
            one = Path(td) / "one.h5"
            c0 = _cpu_s()
            b = run_simulation(cfg, args.seed, one, workers=1)
            res.update(baseline_wall_s=b["wall_s"], baseline_cpu_s=round(_cpu_s() - c0, 2),
                       baseline_samples_per_s=round(b["samples"] / b["wall_s"]),
                       speedup=round(b["wall_s"] / s["wall_s"], 2), identical=one.read_bytes() == out.read_bytes())
            print(f"  1 process : {b['wall_s']:7.2f} s wall, {res['baseline_cpu_s']:7.2f} s CPU, "
                  f"{res['baseline_samples_per_s']:>10,d} samples/s "
                  f"(speed-up {res['speedup']:.2f}x, byte-identical: {res['identical']})")
    print("  stage CPU split of scenario 0: " + ", ".join(f"{k} {v}" for k, v in res["stages_cpu_s"].items()))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
