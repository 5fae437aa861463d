"""Run every speed benchmark in turn and print their figures (``make bench``).

Each benchmark measures its baseline in the same run and prints ratios; this script only
sequences them so one command gives all the speed figures of the README. Pass ``--quick``
to use smaller sizes (a smoke run, not the reported figures).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

BENCHES = {
    "sim": (["bench_sim.py", "--scale", "paper", "--workers", "2"], ["bench_sim.py", "--scale", "quick"]),
    "filters": (["bench_filters.py"], ["bench_filters.py", "--n", "50000", "--ahrs-samples", "1000"]),
    "nn": (["bench_nn.py"], ["bench_nn.py", "--scenarios", "40", "--lm-epochs-timed", "1", "--lm-quality-epochs", "2",
                             "--lm-max-time", "30", "--fast-max-time", "30"]),
    "c": (["bench_c.py"], ["bench_c.py", "--quick"]),
    "chain": (["bench_chain.py", "--repeat", "3", "--cli"],
              ["bench_chain.py", "--minutes", "1", "--sim-s", "200", "--repeat", "1"]),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="small sizes (smoke run)")
    ap.add_argument("--only", choices=sorted(BENCHES), action="append", help="run only these benchmarks")
    args = ap.parse_args()
    failed = []
    for name, (full, quick) in BENCHES.items():
        if args.only and name not in args.only:
            continue
        cmd = [sys.executable, str(HERE / (quick if args.quick else full)[0]), *(quick if args.quick else full)[1:]]
        print(f"\n=== {name}: {' '.join(cmd[1:])}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(cmd)
        print(f"=== {name}: exit {rc} after {time.perf_counter() - t0:.1f} s", flush=True)
        if rc != 0:
            failed.append(name)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
