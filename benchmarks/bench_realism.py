"""How hard is a database? Baselines, attitude errors, in-band sensor errors and (optionally) two networks.

Runs, for one simulator configuration (``--config sim.toml``, default: the shipped defaults)::

    margnet simulate --scale S --seed K [--config C] --out OUT/db.h5
    margnet dataset build OUT/db.h5 --out OUT/ds.h5 --seed 0
    # test-split (and all-scenario) r of Acc, GRDa, EKFa, VQFa and of ANGa = R(q_true) Acc - g (the true-attitude
    # ceiling of eq. 7), attitude RMSE (tilt / heading) of each filter, RMS of the NN-rate
    # accelerometer error in the world frame (what no attitude can remove)
    margnet train OUT/ds.h5 --arch cfnn2 --hidden 34 --inputs AccGyrMagGRDeIMUf --trainer fast   (--train)
    margnet train OUT/ds.h5 --arch cfnn1 --hidden 18 --inputs AccGyrMagANGe --trainer fast       (--train)

and prints one JSON summary (also written to ``OUT/realism.json``). The baselines are scored
exactly as ``margnet reproduce --experiments baselines`` scores them (``evaluate.metrics``).

Usage::

    .venv/bin/python benchmarks/bench_realism.py --out /tmp/realism/TAG [--config sim.toml] [--scale paper]
                                                 [--seed 0] [--train] [--max-time 600]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MARGNET = str(REPO / ".venv" / "bin" / "margnet")


def _run(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)
    return round(time.perf_counter() - t0, 1)


def _tilt_heading_deg(q_est, q_true):
    """RMS tilt and heading error (deg) of body->world quaternions (error in the world frame)."""
    from margnet.core.frames import quat_conj, quat_mul

    e = quat_mul(q_est, quat_conj(q_true))
    w, z = np.abs(e[:, 0]), np.abs(e[:, 3])
    heading = 2 * np.arctan2(z, w)
    tilt = 2 * np.arccos(np.clip(np.sqrt(w**2 + z**2), 0, 1))
    return float(np.degrees(np.sqrt(np.mean(tilt**2)))), float(np.degrees(np.sqrt(np.mean(heading**2))))


def score(ds_path: Path, split: str = "test") -> dict:
    """Baseline r, true-attitude ceiling, filter attitude errors and in-band accelerometer error."""
    from margnet.core.frames import GRAVITY_MPS2, quat_to_matrix
    from margnet.dataset import Dataset
    from margnet.metrics.correlation import r_xyza

    ds = Dataset.open(ds_path)
    cols = {}
    for name in ds.split_names(split):
        s = ds.scenario(name)
        for k in ("Acc", "GRDa", "EKFa", "VQFa", "GRDq", "EKFq", "VQFq", "ANGq", "target"):
            cols.setdefault(k, []).append(s[k])
    a = {k: np.concatenate(v) for k, v in cols.items()}
    y = a["target"]
    out = {"samples": int(y.shape[0]), "target_std": np.round(y.std(axis=0), 3).tolist()}
    for b in ("Acc", "GRDa", "EKFa", "VQFa"):
        out[b] = {k: round(v, 4) for k, v in r_xyza(y, a[b]).items()}
    ang_a = np.einsum("nij,nj->ni", quat_to_matrix(a["ANGq"]), a["Acc"]) - [0, 0, GRAVITY_MPS2]
    out["ANGa"] = {k: round(v, 4) for k, v in r_xyza(y, ang_a).items()}
    err = ang_a - y  # world-frame accelerometer error at the NN rate (vibration, bias, scale, noise)
    out["acc_err_rms_world"] = np.round(np.sqrt(np.mean(err**2, axis=0)), 3).tolist()
    for f in ("GRD", "EKF", "VQF"):
        tilt, head = _tilt_heading_deg(a[f + "q"], a["ANGq"])
        out[f + "_att_rms_deg"] = {"tilt": round(tilt, 2), "heading": round(head, 2)}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--config", type=Path)
    p.add_argument("--scale", default="paper", choices=("quick", "paper"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--train", action="store_true", help="also train CFNN2H34 and the CFNN1H18 ANGe reference")
    p.add_argument("--max-time", type=float, default=900.0, help="training time limit per network, s")
    p.add_argument("--reuse", action="store_true", help="keep an existing OUT/db.h5 and OUT/ds.h5")
    a = p.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    db, ds = a.out / "db.h5", a.out / "ds.h5"
    res: dict = {"scale": a.scale, "seed": a.seed, "config": str(a.config) if a.config else None, "wall_s": {}}
    if not (a.reuse and db.exists()):
        cmd = [MARGNET, "simulate", "--scale", a.scale, "--seed", str(a.seed), "--out", str(db), "--quiet",
               "--json", str(a.out / "sim.json")]
        res["wall_s"]["simulate"] = _run(cmd + (["--config", str(a.config)] if a.config else []))
    if not (a.reuse and ds.exists()):
        res["wall_s"]["dataset"] = _run([MARGNET, "dataset", "build", str(db), "--out", str(ds), "--seed", "0",
                                         "--quiet"])
    res["test"] = score(ds)
    res["all"] = score(ds, "all")  # no training involved: every scenario is a fair test of the baselines
    if a.train:
        for tag, arch, hid, spec in (("CFNN2H34", "cfnn2", 34, "AccGyrMagGRDeIMUf"),
                                     ("ref_CFNN1H18_AccGyrMagANGe", "cfnn1", 18, "AccGyrMagANGe")):
            js = a.out / f"{tag}.json"
            res["wall_s"][tag] = _run([MARGNET, "train", str(ds), "--arch", arch, "--hidden", str(hid), "--inputs",
                                       spec, "--trainer", "fast", "--seed", "0", "--max-time", str(a.max_time),
                                       "--out", str(a.out / f"{tag}.safetensors"), "--json", str(js), "--quiet"])
            r = json.loads(js.read_text())["r"]
            res[tag] = {s: {k: round(v, 4) for k, v in r[s].items()} for s in r}
    (a.out / "realism.json").write_text(json.dumps(res, indent=1))
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
