"""Benchmark of the networks and trainers (issue 5), CFNN2H34 on 16 inputs.

Prints, all measured in this run:

1. LM time per epoch on the training split (175 000 samples by default): the ``J^T J``
   accumulation plus the accepted step, for the float64 reference (full Jacobian, ``dsyrk``),
   the factored path in float64 and the fast path (factored, float32 chunk products), and on
   CUDA when torch sees a GPU; each with its fraction of this run's large-GEMM rate; then
   ``--lm-quality-epochs`` epochs of LM on the reference and the fast path from the same
   start: accepted steps, MSE and test r(A) of both;
2. LM quality: LM trained until it stops or ``--lm-max-time`` s, its test r(A);
3. the fast trainer's time to reach within ``--tol`` (0.005) of LM's test r(A), for each
   method (subsampled LM, Adam, L-BFGS) — the test r is probed after every epoch for this
   purpose only — and its final test r;
4. batch inference throughput (samples/s) of ``Estimator.predict`` in float32 and float64,
   and of a torch float32 forward pass, same weights.

Data: ``--dataset PATH`` (a margnet dataset, ``--inputs`` spec) or, by default, the
realistic synthetic task of ``tests/_nn_synth.py`` at the paper's sizes.

    .venv/bin/python benchmarks/bench_nn.py                      # synthetic, defaults
    .venv/bin/python benchmarks/bench_nn.py --dataset ds.h5 --lm-max-time 3600 --json bench.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np


def load_data(args):
    if args.dataset:
        from margnet.dataset import Dataset

        ds = Dataset.open(args.dataset)
        return {s: ds.arrays(args.inputs, s) for s in ("train", "validation", "test")}, f"dataset {args.dataset}"
    # the synthetic task is a test helper (tests/_nn_synth.py), not part of the package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from _nn_synth import make_task

    task = make_task(n_scenarios=args.scenarios, samples=500, seed=args.seed)
    return {s: task.arrays(s) for s in ("train", "validation", "test")}, "synthetic task (tests/_nn_synth.py)"


def r_all(Y, P) -> float:
    from margnet.metrics.correlation import pearson_r

    return pearson_r(Y.ravel(order="F"), P.ravel(order="F"))


def _lm_problem(data, device: str, **cfg):
    from margnet.nn import MinMax, Network, architecture, initialize
    from margnet.nn.lm import LMConfig, LMTrainer

    X, Y, _ = data["train"]
    s_in, s_out = MinMax.fit(X), MinMax.fit(Y, remove_constant=False)
    U, T = s_in.apply(X), s_out.apply(Y)
    net = Network(architecture("cfnn2", 34), U.shape[1], 3)
    initialize(net, np.stack([U.min(0), U.max(0)], 1), 0)
    return LMTrainer(net, s_out.gain, (U, T), None, LMConfig(device=device, **cfg)), net, (s_in, s_out)


def lm_epoch_time(data, device: str, epochs: int, **cfg) -> dict:
    """Seconds per LM epoch (J^T J over the training split + the mu loop), median of ``epochs``.

    ``cfg``: LMConfig keys selecting the path (``jtj``, ``jtj_dtype``).
    """
    import torch

    lm, net, _ = _lm_problem(data, device, **cfg)
    x = torch.as_tensor(net.get_flat(), device=lm.device)
    mu, times, jj_times = 1e-3, [], []
    threads = torch.get_num_threads()
    if lm.device.type == "cpu":
        torch.set_num_threads(1)
    try:
        perf = lm.perf(x, lm.train)
        if lm.factored is not None:
            lm.jejj(x)  # untimed: loads (or compiles) the numba kernels for this dtype
        for _ in range(epochs):
            t0 = time.perf_counter()
            perf, je, jj, _ = lm.jejj(x)
            if lm.device.type == "cuda":
                torch.cuda.synchronize()
            jj_times.append(time.perf_counter() - t0)
            while mu <= 1e10:
                dx, ok = lm.step(jj, je, mu)
                if ok and lm.perf(x + dx, lm.train) < perf:
                    x, mu = x + dx, mu * 0.1
                    break
                mu *= 10
            if lm.device.type == "cuda":
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(threads)
    mads = lm.factored.multiply_adds_per_sample() if lm.factored is not None else 3 * net.n_params ** 2 // 2
    return {"device": str(lm.device), "samples": int(lm.train.n), "parameters": net.n_params,
            "s_per_epoch": float(np.median(times)), "s_jtj": float(np.median(jj_times)), "epochs_timed": epochs,
            "jtj_multiply_adds": int(mads) * int(lm.train.n)}


def machine_rate(n: int = 3000) -> dict:
    """Attainable BLAS rate of this machine now: a large float64 and float32 GEMM (FLOP/s, best of 3)."""
    rng = np.random.default_rng(0)
    out = {}
    for name, dt in (("dgemm_flops", np.float64), ("sgemm_flops", np.float32)):
        A, B = rng.random((n, n)).astype(dt), rng.random((n, n)).astype(dt)
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            A @ B
            best = min(best, time.perf_counter() - t0)
        out[name] = 2 * n ** 3 / best
    return out


def lm_quality(data, epochs: int) -> dict:
    """The same LM epochs on the dense float64 path and the fast path: steps, MSE, test r(A)."""
    from margnet.nn import Estimator

    out = {"epochs": epochs}
    Xt, Yt, seg = data["test"]
    for key, cfg in (("float64", {"jtj": "dense"}), ("fast", {"jtj": "factored", "jtj_dtype": "float32"})):
        lm, net, (s_in, s_out) = _lm_problem(data, "cpu", epochs=epochs, **cfg)
        t0 = time.perf_counter()
        res = lm.run()
        wall = time.perf_counter() - t0
        net.set_flat(res.flat)
        perf = [h["perf"] for h in res.history]
        out[key] = {"perf": perf, "mu": [h["mu"] for h in res.history], "wall_s": wall, "final_perf": perf[-1],
                    "test_r": r_all(Yt, Estimator(net, s_in, s_out).predict(Xt, seg))}
    ref, fast = out["float64"], out["fast"]
    out["same_accepted_steps"] = ref["mu"] == fast["mu"]
    out["max_rel_perf_diff"] = float(np.max(np.abs(np.array(fast["perf"]) - ref["perf"]) / np.array(ref["perf"])))
    return out


def train_lm(data, args) -> dict:
    from margnet.nn import LMConfig, TrainConfig, fit

    cfg = TrainConfig("cfnn2", 34, "lm", lm=LMConfig(max_time_s=args.lm_max_time, device=args.device))
    t0 = time.perf_counter()
    est, res = fit(data["train"], data["validation"], cfg, seed=args.seed)
    wall = time.perf_counter() - t0
    X, Y, seg = data["test"]
    return {"test_r": r_all(Y, est.predict(X, seg)), "epochs": res.epochs, "stopped": res.stopped, "wall_s": wall}


def train_fast(data, target: float, args, method: str = "adam") -> dict:
    """Fast trainer with the test r probed per epoch; time (training clock) to reach ``target``."""
    from margnet.nn import FastConfig, TrainConfig, fit

    X, Y, seg = data["test"]
    trace = []
    cfg = TrainConfig("cfnn2", 34, "fast", fast=FastConfig(method=method, max_time_s=args.fast_max_time))
    t0 = time.perf_counter()
    est, res = fit(data["train"], data["validation"], cfg, seed=args.seed, probe={"test": data["test"]},
                   callback=lambda rec: trace.append((rec["epoch"], rec["time_s"], rec["r_test"])))
    wall = time.perf_counter() - t0
    hit = next((t for _, t, r in trace if r >= target), None)
    return {"test_r": r_all(Y, est.predict(X, seg)), "epochs": res.epochs, "stopped": res.stopped, "wall_s": wall,
            "time_to_target_s": hit, "target": target, "trace": trace}


def inference(data, n: int) -> dict:
    """Samples/s of Estimator.predict (float32, float64) and of a torch float32 forward, CFNN2H34."""
    import torch

    from margnet.nn import Estimator, MinMax, Network, architecture, initialize
    from margnet.nn import _torchnet as tn

    X = data["train"][0]
    X = np.tile(X, (int(np.ceil(n / len(X))), 1))[:n]
    s_in, s_out = MinMax.fit(X), MinMax.fit(data["train"][1], remove_constant=False)
    net = Network(architecture("cfnn2", 34), s_in.n_kept, 3)
    initialize(net, np.tile([-1.0, 1.0], (net.n_in, 1)), 0)
    est = Estimator(net, s_in, s_out)
    X32 = X.astype(np.float32)
    out = {"samples": n}

    def best(f, reps=3):
        f()
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t0)
        return n / min(ts)

    for batch in (4096, 16384, 65536):
        out[f"numpy_float32_b{batch}"] = best(lambda b=batch: est.predict(X32, dtype=np.float32, batch=b))
    out["numpy_float64_b16384"] = best(lambda: est.predict(X, batch=16384))
    fused = est.fused(np.float32)
    P = {k: torch.from_numpy(v.astype(np.float32)) for k, v in fused.params.items()}
    Ut = torch.from_numpy(X32)

    def torch_fwd(b=16384):
        with torch.no_grad():
            for s in range(0, n, b):
                tn.forward(net.arch, P, Ut[s:s + b])

    out["torch_float32_b16384"] = best(torch_fwd)
    out["torch_threads"] = torch.get_num_threads()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", default=None, help="margnet dataset file (default: synthetic task)")
    ap.add_argument("--inputs", default="AccGyrMagGRDeIMUf", help="channel spec with --dataset")
    ap.add_argument("--scenarios", type=int, default=500, help="synthetic: scenarios of 500 samples (500 = paper)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--device", default="auto", help="LM device: auto, cpu, cuda")
    ap.add_argument("--lm-epochs-timed", type=int, default=2)
    ap.add_argument("--gemm-size", type=int, default=3000, help="n of the n^3 GEMMs timed as the machine's rate")
    ap.add_argument("--lm-quality-epochs", type=int, default=5,
                    help="epochs of full LM on the float64 and the fast path, compared (0 = skip)")
    ap.add_argument("--lm-max-time", type=float, default=900.0, help="time cap of the LM reference run, s")
    ap.add_argument("--lm-r", type=float, default=None, help="skip the LM run and use this test r(A) as reference")
    ap.add_argument("--fast-max-time", type=float, default=300.0, help="time cap of the fast trainer, s")
    ap.add_argument("--tol", type=float, default=0.005)
    ap.add_argument("--fast-methods", default="adam,lm", help="comma list of fast-trainer methods: adam, lm, lbfgs")
    ap.add_argument("--inference-samples", type=int, default=2_000_000)
    ap.add_argument("--skip", default="", help="comma list of parts to skip: epoch,lm,fast,inference")
    ap.add_argument("--json", default=None, help="also write the results as JSON")
    args = ap.parse_args()
    skip = {x for x in args.skip.split(",") if x}

    from margnet.core.provenance import code_version
    from margnet.nn._torchnet import default_threads

    data, source = load_data(args)
    sizes = {s: int(v[0].shape[0]) for s, v in data.items()}
    res = {"source": source, "samples": sizes, "code_version": code_version(), "cpus": default_threads()}
    print(f"data: {source}, samples {sizes}, {res['cpus']} CPUs, code {res['code_version']}", flush=True)
    if "epoch" not in skip:
        import torch

        rate = machine_rate(args.gemm_size)
        ep = {"machine": rate}
        paths = {"float64": ("cpu", {"jtj": "dense"}),  # the reference: full Jacobian, dsyrk, float64
                 "factored64": ("cpu", {"jtj": "factored", "jtj_dtype": "float64"}),
                 "fast": ("cpu", {"jtj": "factored", "jtj_dtype": "float32"})}
        if torch.cuda.is_available():
            paths["cuda"] = ("cuda", {"jtj": "dense"})
        print(f"machine: dgemm {rate['dgemm_flops'] / 1e9:.0f} GFLOP/s, sgemm {rate['sgemm_flops'] / 1e9:.0f} GFLOP/s "
              f"({args.gemm_size}^3, best of 3, this run)", flush=True)
        for key, (dev, cfg) in paths.items():
            e = lm_epoch_time(data, dev, args.lm_epochs_timed, **cfg)
            ep[f"{key}_s"] = e["s_per_epoch"]
            ep[f"{key}_jtj_s"] = e["s_jtj"]
            ep[f"{key}_jtj_multiply_adds"] = e["jtj_multiply_adds"]
            # the attainable rate around this path's timing: a shared VM's rate drifts (seen
            # here: sgemm 94-172 GFLOP/s within one hour), so the GEMM is timed again after it
            # and the better of the two is the reference
            after = machine_rate(args.gemm_size)
            name = "sgemm_flops" if key == "fast" else "dgemm_flops"
            peak = max(rate[name], after[name])
            ep[f"{key}_gemm_flops"] = peak
            rate = after
            frac = 2 * e["jtj_multiply_adds"] / e["s_jtj"] / peak
            ep[f"{key}_fraction_of_gemm"] = frac
            ep.update(samples=e["samples"], parameters=e["parameters"], epochs_timed=e["epochs_timed"])
            print(f"LM epoch [{key}] CFNN2H34 ({e['parameters']} parameters), {e['samples']} samples, {e['device']}: "
                  f"{e['s_per_epoch']:.2f} s/epoch (J^T J {e['s_jtj']:.2f} s, {e['jtj_multiply_adds'] / 1e12:.2f} T "
                  f"multiply-adds = {frac:.0%} of the {'s' if key == 'fast' else 'd'}gemm rate around it, "
                  f"{peak / 1e9:.0f} GFLOP/s)", flush=True)
        ep["speedup"] = ep["float64_s"] / ep["fast_s"]
        print(f"LM epoch: fast path {ep['speedup']:.1f}x faster than the float64 reference", flush=True)
        if args.lm_quality_epochs > 0:
            q = lm_quality(data, args.lm_quality_epochs)
            ep["quality"] = q
            f64, fa = q["float64"], q["fast"]
            print(f"LM quality after {q['epochs']} epochs: float64 MSE {f64['final_perf']:.6g} test r(A) "
                  f"{f64['test_r']:.4f} ({f64['wall_s']:.0f} s); fast MSE {fa['final_perf']:.6g} "
                  f"test r(A) {fa['test_r']:.4f} ({fa['wall_s']:.0f} s); same accepted steps: "
                  f"{q['same_accepted_steps']}, max relative MSE difference {q['max_rel_perf_diff']:.1e}", flush=True)
        res["epoch"] = ep
    lm_r = args.lm_r
    if lm_r is None and "lm" not in skip:
        lm = train_lm(data, args)
        res["lm"] = lm
        lm_r = lm["test_r"]
        print(f"LM trained: test r(A) {lm_r:.4f}, {lm['epochs']} epochs, stopped: {lm['stopped']}, "
              f"{lm['wall_s']:.0f} s", flush=True)
    if "fast" not in skip:
        target = (lm_r - args.tol) if lm_r is not None else float("inf")
        for method in args.fast_methods.split(","):
            fa = train_fast(data, target, args, method)
            res[f"fast_{method}"] = fa
            hit = "not reached" if fa["time_to_target_s"] is None else f"{fa['time_to_target_s']:.1f} s"
            print(f"fast ({method}) trained: test r(A) {fa['test_r']:.4f}, {fa['epochs']} epochs, "
                  f"stopped: {fa['stopped']}, {fa['wall_s']:.0f} s; time to LM r - {args.tol} ({target:.4f}): {hit}",
                  flush=True)
    if "inference" not in skip:
        inf = inference(data, args.inference_samples)
        res["inference"] = inf
        for k, v in inf.items():
            if k.startswith(("numpy", "torch_float")):
                print(f"inference {k}: {v / 1e6:.2f} M samples/s", flush=True)
    if args.json:
        from margnet.core.provenance import write_json_atomic

        write_json_atomic(args.json, res)


if __name__ == "__main__":
    main()
