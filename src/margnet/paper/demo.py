"""``margnet demo``: the main job end to end on built-in data, in about a minute on 2 cores.

1. simulate a small database of quadcopter maneuvers (the quick sim preset stretched to
   ``duration_s``, seeded), and build its dataset at 100 Hz;
2. train the default estimator on its train split (selection on validation, as ``margnet
   train`` does);
3. score it and the plain and bias-handled filters on the test split, scenarios it has never
   seen (the rows of ``margnet evaluate``), and integrate one test flight from its true
   initial state for the figures;
4. write ``report.md``, ``results.json``, ``model.safetensors`` and two PNGs into ``out``.

Everything is seeded and epoch-bounded: the same seed gives the same numbers; wall times sit
under ``timings`` in ``results.json`` only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import ConfigError
from margnet.core.provenance import code_version, write_json_atomic, write_text_atomic
from margnet.dataset import Dataset, DatasetConfig, build_dataset
from margnet.features.bias import BaroConfig, BiasConfig, correct_channels
from margnet.metrics.evaluate import evaluate_dataset, format_rows
from margnet.metrics.integration import WindowConfig, draw_windows, integrate_window, window_errors
from margnet.nn.hybrid import HybridConfig
from margnet.paper.figures import fig_error_growth, fig_trajectory
from margnet.real.default import train_default
from margnet.sim.simulate import SimConfig, run_simulation


@dataclass
class DemoConfig:
    """Size of the demo.

    Attributes
    ----------
    duration_s : float
        Simulated maneuvers in all (s), split into scenarios of ``scenario_s`` (s).
    scenario_s : tuple of float
        Range of scenario durations (s); at least 20 s so a 15-s window fits.
    seed : int
        Database, split and training seed.
    seeds : int
        Training seeds of the default estimator.
    epochs : int
        Training epochs per seed.
    """

    duration_s: float = 900.0
    scenario_s: tuple[float, float] = (20.0, 40.0)
    seed: int = 0
    seeds: int = 3
    epochs: int = 40

    def __post_init__(self):
        if not (np.isfinite(self.duration_s) and 60.0 <= self.duration_s <= 20000.0):
            raise ConfigError(f"demo duration_s must be within 60-20000 s, got {self.duration_s!r}")
        lo, hi = self.scenario_s
        if not (20.0 <= lo <= hi):
            raise ConfigError(f"demo scenario_s must be a range of at least 20 s, got {self.scenario_s!r}")
        if self.seeds < 1 or self.epochs < 1:
            raise ConfigError("demo seeds and epochs must be >= 1")


def run_demo(out: str | Path, cfg: DemoConfig | None = None, workers: int | None = None, log=print) -> dict:
    """Run the demo into folder ``out``; returns ``results.json``'s content."""
    cfg = cfg or DemoConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t = {}
    t0 = time.perf_counter()
    sim = SimConfig(scale="quick", total_duration_s=cfg.duration_s, duration_range_s=list(cfg.scenario_s),
                    min_scenarios=max(10, round(cfg.duration_s / cfg.scenario_s[1])))
    db, dsp = out / "database.h5", out / "dataset.h5"
    summary = run_simulation(sim, cfg.seed, db, workers=workers)
    t["simulate_s"] = time.perf_counter() - t0
    log(f"simulated {summary['scenarios']} scenarios, {summary['duration_s']:.0f} s ({t['simulate_s']:.1f} s)")
    t1 = time.perf_counter()
    build_dataset(db, dsp, DatasetConfig(), seed=cfg.seed)
    ds = Dataset.open(dsp)
    t["dataset_s"] = time.perf_counter() - t1
    log(f"dataset: {ds.n_samples('train')} / {ds.n_samples('validation')} / {ds.n_samples('test')} samples "
        f"(train / validation / test) at {ds.rate_hz:g} Hz")
    t2 = time.perf_counter()
    res = train_default(ds, HybridConfig(epochs=cfg.epochs), seeds=list(range(cfg.seed, cfg.seed + cfg.seeds)))
    model = res.model
    model.save(out / "model.safetensors")
    t["train_s"] = time.perf_counter() - t2
    log(f"trained the default estimator: {model.n_params} parameters, axes "
        + " ".join(f"{a} {v}" for a, v in model.axes.items()) + f", z {model.z} ({t['train_s']:.1f} s)")

    bias, baro = BiasConfig(), BaroConfig()
    windows = WindowConfig()
    ev = evaluate_dataset(ds, model.predict, model.spec, "test", windows,
                          corrected={"+bias": lambda sc, name, a: correct_channels(sc, name, ds.rate_hz, bias, baro)})

    # one unseen flight, integrated from its true initial state, and the error growth over all test windows
    names = ds.split_names("test")
    X, _, seg = ds.arrays(model.spec, "test")
    pred = model.predict(X, seg)
    est = {"model": {n: pred[seg == i] for i, n in enumerate(names)}}
    scen = {n: ds.scenario(n) for n in names}
    for b in ("GRDa", "EKFa", "VQFa"):
        est[b] = {n: scen[n][b] for n in names}
    name = names[0]
    steps = round(15.0 * ds.rate_hz)
    window = {m: integrate_window(scen[name], est[m][name], 0, steps) for m in est}
    sc = scen[name]
    truth = {"pos": sc["pos_m"][: steps + 1], "vel": sc["vel_mps"][: steps + 1], "acc": sc["target"][: steps + 1]}
    fig1 = fig_trajectory(window["model"]["t_s"], truth, {m: {k: w[k] for k in ("pos", "vel", "acc")}
                                                         for m, w in window.items()},
                          out / "trajectory.png", title=f"unseen test flight {name}: first 15 s from the true state")
    lengths = [len(scen[n]["t_s"]) for n in names]
    wins = draw_windows(lengths, steps, windows.n_windows, windows.seed)
    errs = window_errors(scen, est, wins, steps)
    keep = np.arange(0, steps + 1, max(1, round(0.1 * ds.rate_hz)))
    growth = {"t_s": (keep / ds.rate_hz).tolist(),
              "median_m": {m: np.median(np.linalg.norm(e["pos"][:, keep], axis=-1), axis=0).tolist()
                           for m, e in errs.items()}}
    fig2 = fig_error_growth(growth, out / "error_growth.png", title="Median position error, test split")
    t["total_s"] = time.perf_counter() - t0

    rows = ev.to_dict()
    best = {}
    for h in ("5", "10"):
        plain = np.min([rows["baselines"][b]["pos_err_m"][h] for b in ("EKFa", "GRDa", "VQFa")], axis=0)
        best[h] = (np.asarray(rows["model"]["pos_err_m"][h]) / plain).tolist()
    doc = {"config": to_dict(cfg), "seed": cfg.seed, "code_version": code_version(), "evaluation": rows,
           "ratio_to_best_filter": best, "model": {"parameters": model.n_params, "flops_per_sample": model.flops,
                                                   "axes": model.axes, "z": model.z, "fallback": model.fallback},
           "timings": {k: round(v, 3) for k, v in t.items()}}
    write_json_atomic(out / "results.json", doc)
    lines = [
        "# margnet demo: the default estimator vs the orientation filters",
        "",
        f"Simulated {summary['scenarios']} quadcopter scenarios ({summary['duration_s']:.0f} s, seed {cfg.seed}), "
        f"trained the default estimator on the train split ({cfg.seeds} seeds, {cfg.epochs} epochs each, selected "
        f"on validation position error) and scored it on the {len(names)} **test** scenarios it has never seen. "
        "Every method is integrated twice from the true initial state over the same "
        f"{ev.windows} windows; position errors are medians over windows (m).",
        "",
        "```",
        *format_rows(ev),
        "```",
        "",
        "Ratio of the model's position error to the best plain filter per axis (X / Y / Z): "
        + "; ".join(f"{h} s " + " / ".join(f"{v:.2f}" for v in best[h]) for h in ("5", "10")) + ".",
        "",
        f"Model: {model.n_params} parameters, {model.flops} FLOPs per sample, axes "
        + ", ".join(f"{a} {v}" for a, v in model.axes.items()) + f", Z {model.z}, fallback "
        f"{'yes' if model.fallback else 'no'}.",
        "",
        f"![trajectory]({fig1.name})",
        "",
        f"![error growth]({fig2.name})",
        "",
        f"Code {code_version()}; wall time {t['total_s']:.0f} s (simulate {t['simulate_s']:.0f} s, "
        f"train {t['train_s']:.0f} s).",
        "",
    ]
    write_text_atomic(out / "report.md", "\n".join(lines))
    return doc
