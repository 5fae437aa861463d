"""Throughput of the whole estimator chain (``margnet estimate``) on a long 1 kHz log, per stage.

The default estimator (:mod:`margnet.nn.hybrid`) on an ``--minutes``-long 1 kHz MARG + baro log
(default 60: 3.6 M raw samples). Without ``--log`` / ``--model`` both are made first, seeded: a
small simulated database (``--sim-s`` s of quadcopter maneuvers at 1 kHz, the quick preset), its
dataset and a default estimator trained on it for a few epochs, and the log = the database's
scenarios one after another (repeated until ``--minutes`` is reached) written as a generic HDF5
(``ts`` s, ``acc`` m/s^2, ``gyr`` rad/s, ``mag`` uT, ``baro`` m), the ``margnet estimate`` input.

Stages, each timed on its own (best of ``--repeat``), rates in raw log samples per second:

* ``read``: :func:`margnet.io.logs.read_log` (HDF5, unit and plausibility checks);
* ``channels``: the model's channels at the NN rate (:func:`margnet.real.inputs.model_channels`:
  anti-alias decimation, the filters at the NN rate, IMUf);
* ``features``: the default estimator's causal features (bias handler, EMA bank, baro Kalman filter);
* ``network``: its output from the features (linear path, CFNN when it has one, fallbacks);
* ``integration``: rest detection and windowed double integration;
* ``write``: ``estimate.csv``, ``estimate.h5``, ``trajectory.tum`` (no plot);
* ``estimate_record``: the library call end to end (channels to integration), and ``total`` =
  read + estimate_record + write;
* ``baseline``: the plain GRD filter alone (:func:`margnet.run_filter`) over the same raw samples
  at 1 kHz, so the chain's figure is relative to one filter's.

Peak memory: the largest traced allocation (:mod:`tracemalloc`, numpy included) of one ``read_log``,
of one ``estimate_record`` call on the record read (above the record), and of one ``estimate_log``
(what ``margnet estimate`` runs: the read, then the record handed over, its raw-rate arrays freed
once decimated), and the process's peak resident set size (``ru_maxrss``, everything this process
held, the log itself and the timing runs included). ``--cli`` also times the ``margnet estimate``
command in a subprocess (imports included) with its peak RSS (``ru_maxrss`` of the child, as
``/usr/bin/time -v`` reports it).

Usage::

    .venv/bin/python benchmarks/bench_chain.py [--minutes 60] [--log LOG --model MODEL] [--work DIR]
                                               [--repeat 3] [--cli] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

RATE_HZ = 1000.0


def _best(fn, repeat: int):
    """(best wall s, best CPU s, last result) of ``repeat`` calls; CPU time is what one core spent."""
    wall = cpu = math.inf
    out = None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu, out


def make_model(work: Path, sim_s: float, seed: int = 0) -> Path:
    """A default estimator trained briefly on a small simulated dataset (seeded); returns the model file."""
    from margnet.dataset import Dataset, DatasetConfig, build_dataset
    from margnet.nn.hybrid import HybridConfig
    from margnet.real.default import train_default
    from margnet.sim.simulate import SimConfig, run_simulation

    model = work / "model.safetensors"
    if model.is_file():
        return model
    sim = SimConfig(scale="quick", total_duration_s=sim_s, duration_range_s=[20.0, 40.0],
                    min_scenarios=max(10, round(sim_s / 40.0)))
    run_simulation(sim, seed, work / "db.h5", workers=1)
    build_dataset(work / "db.h5", work / "ds.h5", DatasetConfig(), seed=seed)
    res = train_default(Dataset.open(work / "ds.h5"), HybridConfig(epochs=8), seeds=[seed])
    res.model.save(model)
    return model


def make_log(work: Path, minutes: float) -> Path:
    """The database's scenarios one after another (repeated) up to ``minutes`` at 1 kHz, as a generic HDF5."""
    import h5py
    import numpy as np

    from margnet.io.database import open_database

    n_total = int(round(minutes * 60.0 * RATE_HZ))
    out = work / f"log_{minutes:g}min.h5"
    if out.is_file():
        return out
    parts: dict[str, list] = {k: [] for k in ("acc", "gyr", "mag", "baro")}
    n = 0
    with open_database(work / "db.h5") as db:
        names = list(db)
        while n < n_total:
            for name in names:
                m = db.load(name).marg
                for k, a in (("acc", m.acc_mps2), ("gyr", m.gyr_rads), ("mag", m.mag_uT), ("baro", m.baro_m)):
                    parts[k].append(a)
                n += m.acc_mps2.shape[0]
                if n >= n_total:
                    break
    tmp = out.with_suffix(".tmp")
    with h5py.File(tmp, "w") as f:
        f["ts"] = np.arange(n_total) / RATE_HZ
        for k, v in parts.items():
            f[k] = np.concatenate(v)[:n_total]
    tmp.replace(out)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="length of the generated log (default 60)")
    ap.add_argument("--log", default=None, help="a log to use instead (any margnet estimate input)")
    ap.add_argument("--model", default=None, help="a model file to use instead of the quickly trained one")
    ap.add_argument("--work", default=None, help="folder for the generated files (kept; default a temp folder)")
    ap.add_argument("--sim-s", type=float, default=300.0,
                    help="simulated seconds for the model / log, >= 200 (default 300)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per stage; the best counts")
    ap.add_argument("--cli", action="store_true", help="also time the margnet estimate command (subprocess)")
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    if args.sim_s < 200.0:
        ap.error("--sim-s must be at least 200 (10 scenarios of 20-40 s, split into train / validation / test)")

    # one core: the numba loops are single-threaded; keep BLAS from spreading over the others
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import numpy as np

    from margnet.core.provenance import code_version
    from margnet.filters import run_filter
    from margnet.io.logs import read_log
    from margnet.real.estimate import EstimateConfig, detect_rest, estimate_record, integrate_windows, write_outputs
    from margnet.real.estimate import estimate_log as estimate_log_
    from margnet.real.estimator import Estimator
    from margnet.real.inputs import channel_matrix, model_channels, model_dataset_config, model_tokens

    tmpdir = None
    if args.work:
        work = Path(args.work)
        work.mkdir(parents=True, exist_ok=True)
    else:
        tmpdir = tempfile.TemporaryDirectory(prefix="bench_chain_")
        work = Path(tmpdir.name)
    t0 = time.perf_counter()
    model_path = Path(args.model) if args.model else make_model(work, args.sim_s)
    log_path = Path(args.log) if args.log else make_log(work, args.minutes)
    prep_s = time.perf_counter() - t0
    est = Estimator.load(model_path)
    toks = model_tokens(est)
    need = ("acc", "gyr") + (("mag",) if rec_needs(toks, "mag") else ()) + (("baro",) if "Baro" in toks else ())
    cfg = EstimateConfig(plot=False)

    # warm-up on a short piece: numba compilation / cache loading outside the timed region
    rec = read_log(log_path, None, required=need)
    n = int(rec.t_s.shape[0])
    from margnet.core.records import MargRecord

    short = MargRecord(t_s=rec.t_s[:20000], acc_mps2=rec.acc_mps2[:20000], gyr_rads=rec.gyr_rads[:20000],
                       mag_uT=None if rec.mag_uT is None else rec.mag_uT[:20000], rate_hz=rec.rate_hz,
                       baro_m=None if rec.baro_m is None else rec.baro_m[:20000], source="warm-up")
    write_outputs(estimate_record(est, short, cfg), work / "warm", plot=False)
    run_filter("GRD", short)

    st: dict[str, tuple[float, float]] = {}
    w, c, rec = _best(lambda: read_log(log_path, None, required=need), args.repeat)
    st["read"] = (w, c)
    dcfg, _ = model_dataset_config(est)
    # a uniform 1 kHz log: estimate_record's preparation (uniform grid) leaves it as it is
    w, c, (arrs, _, _) = _best(lambda: model_channels(est, rec, path=log_path), args.repeat)
    st["channels"] = (w, c)
    X = channel_matrix(arrs, est.spec)
    seg = np.zeros(X.shape[0], dtype=np.int64)
    if hasattr(est, "features"):
        from margnet.nn.hybrid import combine

        w, c, feats = _best(lambda: est.features(X, seg), args.repeat)
        st["features"] = (w, c)
        w, c, parts = _best(lambda: [combine(d, est.W, est.cfnn, est.gain, est.axes, est.plan.baro) for d in feats],
                            args.repeat)
        st["network"] = (w, c)
        acc = np.concatenate(parts)
    else:
        w, c, acc = _best(lambda: est.predict(X, seg), args.repeat)
        st["network"] = (w, c)
    nn_rate = float(dcfg.rate_hz)
    t_nn = np.round(arrs["t_s"] - arrs["t_s"][0], 9)

    def integ():
        rest = detect_rest(arrs["Acc"], arrs["Gyr"], nn_rate, cfg)
        return integrate_windows(t_nn, acc, rest=rest)

    w, c, _ = _best(integ, args.repeat)
    st["integration"] = (w, c)
    w, c, res = _best(lambda: estimate_record(est, rec, cfg, log=log_path), args.repeat)
    st["estimate_record"] = (w, c)
    w, c, _ = _best(lambda: write_outputs(res, work / "out", plot=False), args.repeat)
    st["write"] = (w, c)
    st["total"] = tuple(st["read"][i] + st["estimate_record"][i] + st["write"][i] for i in range(2))
    w, c, _ = _best(lambda: run_filter("GRD", rec), args.repeat)
    st["baseline_GRD_1kHz"] = (w, c)

    tracemalloc.start()
    read_log(log_path, None, required=need)
    _, read_peak = tracemalloc.get_traced_memory()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    estimate_record(est, rec, cfg, log=log_path)
    peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    estimate_log_(log_path, est, cfg)
    log_peak = tracemalloc.get_traced_memory()[1] - base
    tracemalloc.stop()
    raw_bytes = sum(a.nbytes for a in (rec.t_s, rec.acc_mps2, rec.gyr_rads, rec.mag_uT, rec.baro_m) if a is not None)
    out = {
        "log": str(log_path), "model": str(model_path), "samples": n, "rate_hz": float(rec.rate_hz),
        "duration_s": n / float(rec.rate_hz), "nn_samples": int(res.t_s.shape[0]), "spec": est.spec,
        "code_version": code_version(), "python": sys.version.split()[0], "repeat": args.repeat,
        "prepare_s": prep_s,
        "stages": {k: {"wall_s": w, "cpu_s": c, "samples_per_s_wall": n / w, "samples_per_s_cpu": n / c}
                   for k, (w, c) in st.items()},
        "memory": {"log_arrays_MB": raw_bytes / 1e6, "read_peak_traced_MB": read_peak / 1e6,
                   "estimate_record_peak_traced_MB": peak / 1e6, "estimate_log_peak_traced_MB": log_peak / 1e6,
                   "process_peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3},
    }
    out["chain_cpu_over_GRD_cpu"] = st["estimate_record"][1] / st["baseline_GRD_1kHz"][1]
    if args.cli:
        cmd = [sys.executable, "-c", "import sys; from margnet.cli import main; sys.exit(main())", "estimate",
               str(log_path), "--model", str(model_path), "--out", str(work / "cli"), "--no-plot"]
        # through a small Python in between: a child forked from this (large) process and exec'ed
        # inherits its peak RSS on Linux; the grandchild, forked from a fresh interpreter, does not
        wrap = ("import resource, subprocess, sys, time; t0 = time.perf_counter(); "
                "subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL); w = time.perf_counter() - t0; "
                "r = resource.getrusage(resource.RUSAGE_CHILDREN); "
                "print(w, r.ru_utime + r.ru_stime, r.ru_maxrss)")
        line = subprocess.run([sys.executable, "-c", wrap, *cmd], check=True, capture_output=True, text=True)
        wall, cpu, rss = (float(x) for x in line.stdout.split())
        out["cli"] = {"wall_s": wall, "cpu_s": cpu, "samples_per_s_wall": n / wall, "peak_rss_MB": rss / 1e3}
    print(f"chain on {log_path.name}: {n} samples at {rec.rate_hz:g} Hz ({n / rec.rate_hz / 60:.1f} min), "
          f"{est.spec}")
    print(f"{'stage':<20}{'wall s':>9}{'cpu s':>9}{'Msamples/s (wall)':>20}{'(cpu)':>9}")
    for k, v in out["stages"].items():
        print(f"{k:<20}{v['wall_s']:>9.3f}{v['cpu_s']:>9.3f}{v['samples_per_s_wall'] / 1e6:>20.2f}"
              f"{v['samples_per_s_cpu'] / 1e6:>9.2f}")
    mem = out["memory"]
    print(f"memory: log arrays {mem['log_arrays_MB']:.0f} MB; peak traced: read {mem['read_peak_traced_MB']:.0f} MB, "
          f"estimate_record {mem['estimate_record_peak_traced_MB']:.0f} MB above the record, estimate_log (read "
          f"included) {mem['estimate_log_peak_traced_MB']:.0f} MB; process peak RSS "
          f"{mem['process_peak_rss_MB']:.0f} MB")
    print(f"estimate_record takes {out['chain_cpu_over_GRD_cpu']:.2f}x the CPU time of the GRD filter alone at 1 kHz")
    if "cli" in out:
        c = out["cli"]
        print(f"margnet estimate (subprocess): {c['wall_s']:.2f} s wall, {c['cpu_s']:.2f} s cpu, "
              f"{c['samples_per_s_wall'] / 1e6:.2f} M samples/s, peak RSS {c['peak_rss_MB']:.0f} MB")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    if tmpdir is not None:
        tmpdir.cleanup()
    return 0


def rec_needs(tokens, channel: str) -> bool:
    """Whether the model's channel tokens need the magnetometer (``channel = "mag"``)."""
    from margnet.features import channels as ch

    return any(ch.needs_mag(t) for t in tokens) if channel == "mag" else False


if __name__ == "__main__":
    sys.exit(main())
