"""Speed of the generated C network (``margnet_forward``) against the C filter steps, and its Cortex-M4 cost.

For CFNN1H18 (Table 4), CFNN2H15 (Table 6), CFNN2H34 (the paper's proposal) and FTDNNH34 on
``AccGyrMagGRDeIMUf`` with the default chain settings (1000 Hz / 10, block mean, GRD), Nguyen-Widrow
weights scaled on the ranges the chain produces (``tests/_export_models.chain_model``, as the export
tests), the exported chain is written twice: the exported (vectorised) network and the plain scalar
loops with libm ``expf`` (``model_code(vectorised=False)``, the form before the vectorisation) as the
baseline. Each is built with the export's flags (gcc ``-std=c99 -O2`` + warnings) and timed by the
export's harness (``margnet.export.cbuild.measure``: ns per call of ``margnet_forward``, of the C EKF
and GRD steps and of ``margnet_step`` per raw sample, inputs cycling through 64 vectors), the two
forms alternating ``--rounds`` times; every figure is the median over all repetitions of that
binary (the filter steps: over both binaries, same code). Printed per network: forward ns (plain,
exported), EKF and GRD step ns, forward / EKF, speed-up; with ``arm-none-eabi-gcc``: the model
object's Cortex-M4 text / rodata bytes, instructions and estimated cycles of one forward pass
(``cbuild.m4_forward_cost``) and the time at ``--mhz``.

Usage::

    python benchmarks/bench_c.py [--rounds 3] [--iterations 100000] [--reps 5] [--json FILE] [--quick]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from _export_models import chain_model  # noqa: E402
from margnet.dataset import DatasetConfig  # noqa: E402
from margnet.export import c_model as xc  # noqa: E402
from margnet.export import cbuild as xb  # noqa: E402
from margnet.export import chain as xch  # noqa: E402
from margnet.export import verify as xv  # noqa: E402

SPEC = "AccGyrMagGRDeIMUf"
NETS = {"CFNN1H18": ("cfnn1", 18), "CFNN2H15": ("cfnn2", 15), "CFNN2H34": ("cfnn2", 34), "FTDNNH34": ("ftdnn", 34)}


def _write(est, settings, d: Path, vectorised: bool):
    m = xc.model_code(est, vectorised=vectorised)
    c = xch.chain_code(est, m, settings)
    xb.write_files({**m.files, **c.files}, d)
    xb.run_selftest(d)
    return m, xv.bench_source(m, c, settings)


def bench_net(name: str, arch: str, hidden: int, args, tmp: Path) -> dict:
    settings = xch.ChainSettings(DatasetConfig(), 1000.0, "defaults")
    est = chain_model(SPEC, arch, hidden, settings=settings)
    forms = {}
    for form, vec in (("plain", False), ("exported", True)):
        d = tmp / f"{name}_{form}"
        forms[form] = (d, *_write(est, settings, d, vec))
    runs: dict[str, dict[str, list[float]]] = {f: {} for f in forms}
    for _ in range(args.rounds):
        for form, (d, _m, src) in forms.items():
            t = xb.measure(d, src, iterations=args.iterations, reps=args.reps)
            for k in ("forward_ns", "ekf_ns", "grd_ns", "chain_raw_ns"):
                runs[form].setdefault(k, []).append(t[k])
    med = {f: {k: statistics.median(v) for k, v in r.items()} for f, r in runs.items()}
    m = forms["exported"][1]
    row = {"arch": arch, "hidden": hidden, "parameters": m.parameters, "flops": m.flops,
           "flops_executed": m.flops_executed, "forward_ns_plain": med["plain"]["forward_ns"],
           "forward_ns": med["exported"]["forward_ns"],
           "ekf_ns": statistics.median(runs["plain"]["ekf_ns"] + runs["exported"]["ekf_ns"]),
           "grd_ns": statistics.median(runs["plain"]["grd_ns"] + runs["exported"]["grd_ns"]),
           "chain_raw_ns_plain": med["plain"]["chain_raw_ns"], "chain_raw_ns": med["exported"]["chain_raw_ns"],
           "runs": runs}
    row["forward_over_ekf"] = row["forward_ns"] / row["ekf_ns"]
    row["forward_over_ekf_plain"] = row["forward_ns_plain"] / row["ekf_ns"]
    row["speedup"] = row["forward_ns_plain"] / row["forward_ns"]
    arm = shutil.which("arm-none-eabi-gcc")
    if arm:
        for form, (d, _m, _src) in forms.items():
            obj = xb.object_report(d, arm, xb.PEDANTIC + xb.CORTEX_M4, groups={"model": [xc.MODEL_C]})["model"]
            cost = xb.m4_forward_cost(d, arm)
            suffix = "" if form == "exported" else "_plain"
            row.update({f"m4_text_bytes{suffix}": obj["text"], f"m4_rodata_bytes{suffix}": obj["rodata"],
                        f"m4_forward_instructions{suffix}": cost["instructions"],
                        f"m4_forward_cycles_est{suffix}": cost["cycles"], f"m4_calls{suffix}": cost["calls"]})
        row["m4_forward_us_at_mhz"] = row["m4_forward_cycles_est"] / args.mhz
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3, help="alternations of the two forms")
    ap.add_argument("--iterations", type=int, default=100000, help="calls per timing repetition")
    ap.add_argument("--reps", type=int, default=5, help="repetitions per harness run")
    ap.add_argument("--mhz", type=float, default=168.0, help="Cortex-M4 clock for the time per forward pass")
    ap.add_argument("--nets", default=",".join(NETS), help="comma-separated subset of " + ",".join(NETS))
    ap.add_argument("--json", type=Path, help="write the figures (and every repetition's median) here")
    ap.add_argument("--quick", action="store_true", help="1 round of 20000 calls x 3 (a smoke run)")
    args = ap.parse_args()
    if args.quick:
        args.rounds, args.iterations, args.reps = 1, 20000, 3
    if xb.find_cc() is None:
        print("bench_c: no gcc, nothing to measure")
        return 1
    t0 = time.perf_counter()
    rows = {}
    with tempfile.TemporaryDirectory(prefix="bench-c-") as tmp:
        for name in args.nets.split(","):
            arch, hidden = NETS[name]
            rows[name] = r = bench_net(name, arch, hidden, args, Path(tmp))
            m4 = (f"  M4: text {r['m4_text_bytes']} B rodata {r['m4_rodata_bytes']} B, "
                  f"{r['m4_forward_instructions']} instructions, ~{r['m4_forward_cycles_est']} cycles "
                  f"({r['m4_forward_us_at_mhz']:.1f} us at {args.mhz:g} MHz; plain loops "
                  f"{r['m4_forward_cycles_est_plain']} + {r['m4_calls_plain']} calls)") if "m4_text_bytes" in r else \
                "  M4: arm-none-eabi-gcc not installed"
            print(f"{name}: {r['parameters']} parameters, {r['flops']} FLOPs ({r['flops_executed']} executed); "
                  f"forward {r['forward_ns']:.0f} ns (plain {r['forward_ns_plain']:.0f}, x{r['speedup']:.2f}), "
                  f"EKF {r['ekf_ns']:.0f} ns, GRD {r['grd_ns']:.0f} ns, forward/EKF {r['forward_over_ekf']:.2f} "
                  f"(plain {r['forward_over_ekf_plain']:.2f})\n{m4}", flush=True)
    wall = time.perf_counter() - t0
    print(f"bench_c: {len(rows)} networks, {args.rounds} rounds x {args.reps} x {args.iterations} calls, {wall:.0f} s")
    if args.json:
        doc = {"spec": SPEC, "rounds": args.rounds, "iterations": args.iterations, "reps": args.reps,
               "mhz": args.mhz, "cc": xb.find_cc(), "arm": shutil.which("arm-none-eabi-gcc"), "wall_s": wall,
               "nets": rows}
        args.json.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
