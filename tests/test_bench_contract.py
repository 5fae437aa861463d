"""The benchmark's JSON contract (issue 17): ``bench_nn.py --skip lm,fast,inference --json FILE``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_nn.py"


def test_bench_nn_epoch_json(tmp_path):
    out = tmp_path / "bench.json"
    subprocess.run([sys.executable, str(BENCH), "--scenarios", "6", "--skip", "lm,fast,inference",
                    "--lm-epochs-timed", "1", "--lm-quality-epochs", "1", "--gemm-size", "800", "--json", str(out)],
                   check=True, capture_output=True, text=True, timeout=600)
    ep = json.loads(out.read_text())["epoch"]
    for key in ("float64_s", "fast_s", "factored64_s"):
        assert ep[key] > 0
    assert ep["speedup"] == ep["float64_s"] / ep["fast_s"]
    # the factored path does the dense update's work in 4.5x fewer multiply-adds (same samples)
    assert ep["float64_jtj_multiply_adds"] / ep["fast_jtj_multiply_adds"] > 4.5
    assert ep["machine"]["sgemm_flops"] > 0 and ep["machine"]["dgemm_flops"] > 0
    q = ep["quality"]
    assert q["epochs"] == 1 and len(q["float64"]["perf"]) == len(q["fast"]["perf"]) == 2
    assert isinstance(q["same_accepted_steps"], bool) and q["max_rel_perf_diff"] >= 0
