"""Throughput of the orientation filters (samples/s, one core) against the ahrs package.

A 250 000-sample 100 Hz MARG sequence (:func:`margnet.filters.synth.synthetic_marg`) is
filtered by our batch GRD, EKF (numba) and VQF (C++ through the ``vqf`` package) after a
warm-up call (JIT compilation excluded); the best of ``--repeat`` runs is reported. The pure
Python ``ahrs`` Madgwick and EKF are timed in the same run on the first ``--ahrs-samples``
samples only (they run at ~10^4 samples/s) and the ratio is ours / theirs.

Usage::

    .venv/bin/python benchmarks/bench_filters.py [--n 250000] [--ahrs-samples 5000] [--json out.json]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time


def _best(fn, repeat: int) -> tuple[float, float]:
    """Best wall time and best CPU time (s) of ``repeat`` calls.

    CPU time (``time.process_time``) is what one core spends on the work; on a shared,
    loaded machine it stays close to the quiet-machine wall time while the wall time
    also counts the periods the process waited for a core.
    """
    wall = cpu = math.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def _rate(n: int, times: tuple[float, float]) -> dict[str, float]:
    return {"wall": n / times[0], "cpu": n / times[1]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=250_000, help="samples of the sequence (default 250000)")
    ap.add_argument("--rate", type=float, default=100.0, help="sampling rate, Hz (default 100)")
    ap.add_argument("--ahrs-samples", type=int, default=5000, help="samples given to the slow ahrs filters")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per filter; the best counts")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)

    # one core: numba loops are single-threaded; keep BLAS from spreading over the others
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from ahrs.filters import EKF as AhrsEKF
    from ahrs.filters import Madgwick as AhrsMadgwick

    from margnet.core.provenance import code_version
    from margnet.filters import EKFConfig, GRDConfig, VQFConfig
    from margnet.filters.ekf import run_ekf
    from margnet.filters.grd import run_grd
    from margnet.filters.synth import synthetic_marg
    from margnet.filters.vqf_filter import run_vqf

    rec, _, _ = synthetic_marg(args.n, args.rate, seed=0)
    g, a, m = rec.gyr_rads, rec.acc_mps2, rec.mag_uT
    grd, ekf, vq = GRDConfig(), EKFConfig(), VQFConfig()
    # warm-up: compile (or load the numba cache) outside the timed region
    run_grd(g[:100], a[:100], m[:100], args.rate, grd)
    run_ekf(g[:100], a[:100], m[:100], args.rate, ekf)
    run_vqf(g[:100], a[:100], m[:100], args.rate, vq)
    res = {"n": args.n, "rate_hz": args.rate, "code_version": code_version(), "python": sys.version.split()[0]}
    res["GRD"] = _rate(args.n, _best(lambda: run_grd(g, a, m, args.rate, grd), args.repeat))
    res["EKF"] = _rate(args.n, _best(lambda: run_ekf(g, a, m, args.rate, ekf), args.repeat))
    res["VQF"] = _rate(args.n, _best(lambda: run_vqf(g, a, m, args.rate, vq), args.repeat))
    k = min(args.ahrs_samples, args.n)
    res["ahrs_samples"] = k
    res["ahrs_Madgwick"] = _rate(k, _best(lambda: AhrsMadgwick(gyr=g[:k], acc=a[:k], mag=m[:k], frequency=args.rate,
                                                              gain=grd.beta), 1))
    dip = math.degrees(math.atan2(44.0, 21.0))  # field of synth.EARTH_FIELD_UT
    res["ahrs_EKF"] = _rate(k, _best(lambda: AhrsEKF(gyr=g[:k], acc=a[:k], mag=m[:k], frequency=args.rate,
                                                    frame="ENU", magnetic_ref=-dip), 1))
    for ours, theirs in (("GRD", "ahrs_Madgwick"), ("EKF", "ahrs_EKF")):
        res[f"ratio_{ours}_vs_{theirs}"] = {t: res[ours][t] / res[theirs][t] for t in ("wall", "cpu")}
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    res["load_avg_1min"] = load
    res["cpu_count"] = os.cpu_count()
    print(f"{args.n} samples at {args.rate:g} Hz, best of {args.repeat} (ahrs: first {k} samples, 1 run); "
          f"load average {load:.1f} on {os.cpu_count()} cores")
    print(f"  {'':14s} {'wall M/s':>10s} {'CPU M/s':>10s}")
    for key in ("GRD", "EKF", "VQF", "ahrs_Madgwick", "ahrs_EKF"):
        print(f"  {key:14s} {res[key]['wall'] / 1e6:10.3f} {res[key]['cpu'] / 1e6:10.3f}")
    for key in ("ratio_GRD_vs_ahrs_Madgwick", "ratio_EKF_vs_ahrs_EKF"):
        print(f"  {key:28s} wall {res[key]['wall']:7.0f}x  CPU {res[key]['cpu']:7.0f}x")
    for key, goal in (("GRD", 5e6), ("EKF", 1e6)):
        print(f"  goal {key} >= {goal / 1e6:g} M/s: wall {'met' if res[key]['wall'] >= goal else 'NOT met'}, "
              f"CPU {'met' if res[key]['cpu'] >= goal else 'NOT met'}")
    if args.json:
        from margnet.core.provenance import write_json_atomic

        write_json_atomic(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
