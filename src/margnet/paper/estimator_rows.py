"""The reproduction's default-estimator section: the rows of ``margnet evaluate`` on the test split.

The paper's networks are reproduced as they are; next to them the report shows what the product
ships: the default estimator (:func:`margnet.real.default.train_default`, seeds of the
experiment config) against the plain filters and the same filters with its bias handling, per-axis
r and median position error after 5 / 10 / 15 s over the same windows.
"""

from __future__ import annotations

import time

import numpy as np

from margnet.dataset import Dataset
from margnet.features.bias import BaroConfig, BiasConfig, correct_channels
from margnet.metrics.evaluate import evaluate_dataset
from margnet.metrics.integration import WindowConfig
from margnet.nn.hybrid import HybridConfig
from margnet.real.default import train_default

#: results.extra key and the experiment's name
NAME = "default"


def run_default(dataset: str, seeds, results, cfg: HybridConfig | None = None) -> dict:
    """Train the default estimator on ``dataset`` and put its test rows into ``results.extra["default"]``."""
    t0 = time.perf_counter()
    ds = Dataset.open(dataset)
    res = train_default(ds, cfg, seeds=list(seeds), windows=results_windows())
    model = res.model
    bias, baro = BiasConfig(), BaroConfig()
    ev = evaluate_dataset(ds, model.predict, model.spec, "test", results_windows(),
                          corrected={"+bias": lambda sc, name, a: correct_channels(sc, name, ds.rate_hz, bias, baro)})
    doc = ev.to_dict()
    plain = [b for b in ("EKFa", "GRDa", "VQFa") if b in doc["baselines"]]
    doc["ratio_to_best_filter"] = {
        h: (np.asarray(doc["model"]["pos_err_m"][h])
            / np.min([doc["baselines"][b]["pos_err_m"][h] for b in plain], axis=0)).tolist()
        for h in doc["model"]["pos_err_m"]} if plain else {}
    doc["estimator"] = {"spec": model.spec, "parameters": model.n_params, "flops_per_sample": model.flops,
                        "axes": model.axes, "z": model.z, "gain": model.gain, "fallback": model.fallback,
                        "seeds": list(seeds), "selected_seed": res.fit.best.seed}
    results.extra[NAME] = doc
    results.timings.setdefault("tasks", {})["default"] = {"wall_s": round(time.perf_counter() - t0, 3)}
    return doc


def results_windows() -> WindowConfig:
    """The windows of ``margnet evaluate`` (5 / 10 / 15 s, 100 windows, seed 0)."""
    return WindowConfig()


def markdown(doc: dict) -> str:
    """The section's table: one row per method, r X / Y / Z and position error per horizon."""
    hs = list(doc["model"]["pos_err_m"])
    head = "| method | r X / Y / Z | " + " | ".join(f"{h} s (m, X / Y / Z)" for h in hs) + " |"
    lines = [head, "|---|---|" + "---|" * len(hs)]
    for name, row in [("**default estimator**", doc["model"]), *doc["baselines"].items()]:
        r = row["r"]
        lines.append(f"| {name} | {r['X']:.3f} / {r['Y']:.3f} / {r['Z']:.3f} | "
                     + " | ".join(" / ".join(f"{v:.2f}" for v in row["pos_err_m"][h]) for h in hs) + " |")
    e = doc["estimator"]
    ratio = doc.get("ratio_to_best_filter") or {}
    text = (f"\nTest split, {doc['windows']} windows integrated from the true initial state. The default "
            f"estimator reads `{e['spec']}`: {e['parameters']} parameters, {e['flops_per_sample']} FLOPs per "
            f"sample; axes " + ", ".join(f"{a} {v}" for a, v in e["axes"].items()) + f"; Z {e['z']}; network gain "
            f"{e['gain']:g}; fallback {'yes' if e['fallback'] else 'no'}.")
    if ratio:
        text += " Ratio to the best plain filter per axis: " + "; ".join(
            f"{h} s " + " / ".join(f"{v:.2f}" for v in ratio[h]) for h in ratio) + "."
    return "\n".join(lines) + "\n" + text + "\n"
