"""The paper's experiments as sweeps of ``train -> score`` tasks (Tables 4, 6, 7; Figs. 9-13, A1, A2).

Every experiment is a list of :class:`~margnet.paper.sweep.Task` s, one per
(configuration, seed), all calling :func:`train_and_score`; the sweep engine runs
them (Dask or in-process) and caches each result by its config hash, so a re-run
only computes what is missing and Table 6's "best from Table 4" row or the
``rate`` experiment's 100-Hz point reuse earlier tasks for free. The drivers
(:func:`run_experiment`) then aggregate seeds (mean +- sd) into
:class:`~margnet.paper.report.Results` rows, next to the paper's numbers.

Models
------
``arch`` is ``cfnn1``, ``cfnn2``, ``ftdnn`` (trained through :mod:`margnet.nn`) or
``linear``: ordinary least squares with an intercept on the same inputs, a
closed-form reference that needs no training loop (it is also what the tests use
to exercise the machinery quickly).

Scores
------
r per split (train / validation / test) as :func:`margnet.metrics.correlation.r_xyza`;
tables report the **test** split as the paper does (rTE). Baselines (Acc, GRDa,
EKFa, VQFa) are scored the same way on the same split.

Reproducibility
---------------
A task's identity is its dataset's SHA-256 (not its path) and the training settings;
the training budget is epochs (and early stopping on the validation split), so the
same seed gives the same network on any machine load. A wall-clock limit
(``trainer_config.max_time_s``) is an explicit opt-in: :func:`training_budget` marks
such results as load-dependent, and the report says so. Timings are kept out of the
results (``results.timings``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from margnet import nn
from margnet.core.config import from_dict
from margnet.core.errors import ConfigError, DataError
from margnet.core.provenance import config_hash, write_text_atomic
from margnet.dataset import Dataset, DatasetConfig, build_dataset
from margnet.features import channels as ch
from margnet.metrics import correlation as metrics
from margnet.metrics.integration import WindowConfig, draw_windows, integrate_window, position_experiment
from margnet.nn.configs import FastConfig, LMConfig
from margnet.paper.report import paper_rows
from margnet.paper.sweep import SweepOptions, Task, content_sha256, run_sweep

SPLITS = ("train", "validation", "test")
ARCHS = ("cfnn1", "cfnn2", "ftdnn", "linear")
TASK_FN = "margnet.paper.experiments:train_and_score"
#: The paper's selected network and its inputs (§3.3).
BEST_SPEC = "AccGyrMagGRDeIMUf"
#: Appendix A divisors of the 1 kHz raw rate (10 -> 100 Hz, the default).
RATE_DIVISORS = (50, 40, 32, 25, 20, 16, 12, 10, 8, 6, 4)
EXPERIMENT_NAMES = ("baselines", "table4", "table6", "neurons", "position", "rate", "channels", "default")
TRAINER_CONFIGS = {"fast": FastConfig, "lm": LMConfig}


@dataclass
class ExperimentConfig:
    """Knobs shared by all experiments.

    Attributes
    ----------
    repeats : int
        Seeds per configuration (mean +- sd over them).
    seed : int
        First seed; seeds are ``seed, seed + 1, ...``.
    trainer : str
        ``"fast"`` or ``"lm"`` (:mod:`margnet.nn`).
    trainer_config : dict
        Trainer keys (:class:`margnet.nn.FastConfig` / :class:`margnet.nn.LMConfig`, e.g.
        ``{"epochs": 60, "patience": 10}``), checked here, before any task runs. A
        ``max_time_s`` makes results depend on the machine's load (opt-in; reported).
    hidden_step : int
        Step of H in the neuron sweep (5; ``--fine`` = 1), from 10 to 50.
    position_hidden : int
        H of the CFNN2 used for Table 7 / Figs. 10-13 (the paper's 34).
    rate_hidden : int
        H of the CFNN2 of Appendix A (the paper used fewer neurons than 34; 15 here).
    rate_divisors : tuple of int
        Divisors of the raw rate for Appendix A.
    channel_hidden : tuple of int
        H of the two CFNN2 of Appendix B (15 and 25).
    windows : WindowConfig
        Table 7 windows (validation split).
    figure_windows : int
        Number of 30-s example windows (Figs. 11-13).
    figure_window_s : float
        Their length (s).
    """

    repeats: int = 1
    seed: int = 0
    trainer: str = "fast"
    trainer_config: dict[str, Any] = field(default_factory=dict)
    hidden_step: int = 5
    position_hidden: int = 34
    rate_hidden: int = 15
    channel_hidden: tuple[int, ...] = (15, 25)
    windows: WindowConfig = field(default_factory=WindowConfig)
    figure_windows: int = 3
    figure_window_s: float = 30.0
    rate_divisors: tuple[int, ...] = RATE_DIVISORS

    def __post_init__(self):
        if self.repeats < 1:
            raise ValueError("repeats must be >= 1")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.hidden_step < 1:
            raise ValueError("hidden_step must be >= 1")
        if self.trainer not in TRAINER_CONFIGS:
            raise ValueError(f"trainer {self.trainer!r} is not one of {', '.join(TRAINER_CONFIGS)}")
        trainer_settings(self.trainer, self.trainer_config)  # unknown keys / bad values: one error, now
        for name in ("position_hidden", "rate_hidden"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.channel_hidden or min(self.channel_hidden) < 1:
            raise ValueError(f"channel_hidden must be a non-empty list of H >= 1, got {list(self.channel_hidden)}")
        if not self.rate_divisors or min(self.rate_divisors) < 1:
            raise ValueError(f"rate_divisors must be a non-empty list of integers >= 1, got {list(self.rate_divisors)}")
        if self.figure_windows < 0:
            raise ValueError(f"figure_windows must be >= 0, got {self.figure_windows}")
        if not self.figure_window_s > 0:
            raise ValueError(f"figure_window_s must be positive, got {self.figure_window_s}")

    @property
    def seeds(self) -> list[int]:
        return [self.seed + k for k in range(self.repeats)]


def trainer_settings(trainer: str, trainer_config: Mapping, where: str = "trainer_config"):
    """The trainer's config dataclass built from ``trainer_config``; ConfigError naming ``where``."""
    if trainer not in TRAINER_CONFIGS:
        raise ConfigError(f"trainer {trainer!r} is not one of {', '.join(TRAINER_CONFIGS)}")
    return from_dict(TRAINER_CONFIGS[trainer], dict(trainer_config or {}), where)


def training_budget(ecfg: ExperimentConfig) -> dict:
    """What bounds each training: epochs, patience, and whether a wall-clock limit makes it load-dependent."""
    t = trainer_settings(ecfg.trainer, ecfg.trainer_config)
    patience = t.patience_or_default if isinstance(t, FastConfig) else t.max_fail
    return {"trainer": ecfg.trainer, "epochs": t.epochs, "patience": patience, "max_time_s": t.max_time_s,
            "deterministic": t.max_time_s is None}


def budget_text(ecfg: ExperimentConfig) -> str:
    """One sentence on the training budget for reports."""
    b = training_budget(ecfg)
    text = (f"Training budget: at most {b['epochs']} epochs, stopping after {b['patience']} epochs without "
            f"validation improvement")
    if b["deterministic"]:
        return text + " (no wall-clock limit: the same seed gives the same networks and tables at any machine load)."
    return (text + f", **and a wall-clock limit of {b['max_time_s']:g} s per network "
            f"(`trainer_config.max_time_s`): the networks depend on the machine's load, so these tables are not "
            f"reproducible**.")


# --- models ------------------------------------------------------------------------------


class LinearModel:
    """Least-squares affine map from the inputs to the 3 outputs (closed form, no seed)."""

    def __init__(self, coef: np.ndarray):
        self.coef = coef  # (d + 1, 3), last row = intercept

    @classmethod
    def fit(cls, X: np.ndarray, Y: np.ndarray) -> LinearModel:
        A = np.hstack([X, np.ones((X.shape[0], 1))])
        coef, *_ = np.linalg.lstsq(A, Y, rcond=None)
        return cls(coef)

    def predict(self, X: np.ndarray, seg=None) -> np.ndarray:
        return X @ self.coef[:-1] + self.coef[-1]

    @property
    def n_params(self) -> int:
        return int(self.coef.size)


def _fit_network(ds, cfg: Mapping, data: Mapping) -> tuple[Any, dict]:
    """Train a CFNN1 / CFNN2 / FTDNN with :func:`margnet.nn.fit`; returns (Estimator, info).

    ``cfg["trainer_config"]`` holds the keys of the chosen trainer's table
    (:class:`margnet.nn.FastConfig` or :class:`margnet.nn.LMConfig`).
    """
    trainer = cfg.get("trainer", "fast")
    tcfg = from_dict(nn.TrainConfig, {"arch": cfg["arch"], "hidden": int(cfg["hidden"]), "trainer": trainer,
                                      trainer: dict(cfg.get("trainer_config") or {})}, "train")
    dataset = {"path": str(ds.path), "sha256_source_db": ds.attrs.get("source_db_sha256"),
               "rate_hz": ds.rate_hz, "config": ds.config}
    est, result = nn.fit(data["train"], data["validation"], tcfg, seed=int(cfg["seed"]), spec=cfg["spec"],
                         columns=ch.columns(cfg["spec"]), dataset=dataset)
    return est, {"parameters": est.n_params, "epochs": result.epochs, "stopped": result.stopped,
                 "best_epoch": result.best_epoch, "train_wall_s": result.wall_s}


def _open_dataset(path: str):
    return Dataset.open(path)


def train_and_score(cfg: Mapping) -> dict:
    """Sweep task: train one model on a dataset and score it (runs on a worker).

    Parameters
    ----------
    cfg : mapping
        ``dataset`` (path), ``spec`` (channel spec), ``arch``, ``hidden``, ``seed``,
        ``trainer``, ``trainer_config``; optional ``position`` (a :class:`WindowConfig`
        dict: also integrate the validation-split predictions, Table 7 / Fig. 10) and
        ``traces`` (``[[scenario, start_sample, n_samples, stride], ...]``: integrated
        pos / vel / acc of those windows, every ``stride``-th sample, Figs. 11-13).

    Returns
    -------
    dict
        ``r`` (split -> ``{"X","Y","Z","A"}``), ``parameters``, ``epochs``, ``stopped``,
        ``best_epoch``, ``timings`` (``fit_s``, ``train_wall_s``: taken out of the result by
        the sweep); plus ``position`` and ``traces`` when asked.
    """
    arch = cfg.get("arch")
    if arch not in ARCHS:
        raise ConfigError(f"unknown arch {arch!r} (valid: {', '.join(ARCHS)})")
    ds = _open_dataset(cfg["dataset"])
    spec = cfg["spec"]
    data = {s: ds.arrays(spec, s) for s in SPLITS}
    t0 = time.perf_counter()
    if arch == "linear":
        model = LinearModel.fit(data["train"][0], data["train"][1])
        info = {"parameters": model.n_params, "epochs": 0, "stopped": "closed form"}
    else:
        model, info = _fit_network(ds, cfg, data)
    wall = time.perf_counter() - t0
    r = {}
    preds = {}
    for s in SPLITS:
        X, Y, seg = data[s]
        preds[s] = np.asarray(model.predict(X, seg), dtype=np.float64)
        if preds[s].shape != Y.shape or not np.all(np.isfinite(preds[s])):
            raise DataError(f"model {arch}/{spec}: predictions on {s} are not finite (N, 3)")
        r[s] = metrics.r_xyza(Y, preds[s], f"{arch} {spec} {s}")
    out = {"r": r, "parameters": int(info.get("parameters", 0)),
           "epochs": int(info.get("epochs", 0)), "stopped": str(info.get("stopped", "")),
           "best_epoch": int(info.get("best_epoch", 0)),
           "timings": {"fit_s": wall, "train_wall_s": float(info.get("train_wall_s", wall))}}
    if cfg.get("position") is not None or cfg.get("traces"):
        names = ds.split_names("validation")
        per_sc = _split_by_scenario(preds["validation"], data["validation"][2], names)
        if cfg.get("position") is not None:
            wcfg = from_dict(WindowConfig, dict(cfg["position"]), "position")
            scen = {n: ds.scenario(n) for n in names}
            out["position"] = position_experiment(scen, {"model": per_sc}, wcfg)
        if cfg.get("traces"):
            out["traces"] = [_trace(ds.scenario(n), per_sc[n], int(k0), int(m), int(st))
                             for n, k0, m, st in cfg["traces"]]
    return out


def _split_by_scenario(pred: np.ndarray, seg: np.ndarray, names: Sequence[str]) -> dict[str, np.ndarray]:
    return {n: pred[seg == i] for i, n in enumerate(names)}


def _trace(sc: Mapping[str, np.ndarray], acc: np.ndarray, start: int, n: int, stride: int) -> dict:
    w = integrate_window(sc, acc, start, n)
    return {k: np.asarray(v)[::stride].tolist() for k, v in w.items()}


# --- dataset-side pieces (no training) ---------------------------------------------------


def baseline_scores(ds, split: str = "test", names: Sequence[str] = metrics.BASELINES) -> dict[str, dict]:
    """r of each baseline available in the dataset on ``split`` (``{"X","Y","Z","A"}`` each)."""
    out = {}
    per = [ds.scenario(n) for n in ds.split_names(split)]
    for b in names:
        if b != "Acc" and b not in ds.tokens:
            continue  # a dataset built without that filter
        arrays = metrics.concat_arrays(per, ["target", b])
        out[b] = metrics.baseline_r(arrays, b)
    return out


def figure_windows(ds, n: int, window_s: float, seed: int, split: str = "validation") -> list[tuple[str, int, int]]:
    """Seeded example windows for Figs. 11-13: ``(scenario, start, n_samples)``, one per scenario.

    The windows last ``window_s`` (the paper: 30 s) or, when no scenario of the split is
    that long, as long as its longest scenario allows.
    """
    names = ds.split_names(split)
    lengths = [ds.lengths[x] for x in names]
    if not lengths or max(lengths) < 2:
        raise DataError(f"no {split} scenario to draw trajectory figures from")
    steps = min(round(window_s * ds.rate_hz), max(lengths) - 1)
    w = draw_windows(lengths, steps, 10 * n, seed)
    picked, seen = [], set()
    for s, k0 in w:
        if int(s) not in seen:
            seen.add(int(s))
            picked.append((names[int(s)], int(k0), steps))
    return picked[:n]


# --- task lists --------------------------------------------------------------------------


def model_name(arch: str, hidden: int) -> str:
    """``CFNN2H34``-style name (``LINEAR`` for the least-squares reference)."""
    return "LINEAR" if arch == "linear" else f"{arch.upper()}H{hidden}"


def _task(dataset: str, spec: str, arch: str, hidden: int, seed: int, ecfg: ExperimentConfig,
          label: str, **extra) -> Task:
    """A ``train_and_score`` task: identified by the dataset's SHA-256, its path passed as an input.

    A dataset rebuilt differently at the same path never hits the old results, and a
    copied or moved folder keeps its cache.
    """
    ch.parse(spec)
    cfg = {"dataset_sha256": content_sha256(dataset), "spec": spec, "arch": arch, "hidden": int(hidden),
           "seed": int(seed), "trainer": ecfg.trainer, "trainer_config": dict(ecfg.trainer_config), **extra}
    return Task(TASK_FN, cfg, label=label, inputs={"dataset": str(Path(dataset).resolve())})


def table_rows(paper: Mapping, table: str) -> list[dict]:
    """Network rows of Table 4 or 6 (specs from the paper's results), in print order."""
    return [r for r in paper_rows(paper, table) if r["group"] != "baseline"]


def table_tasks(dataset: str, paper: Mapping, table: str, ecfg: ExperimentConfig, arch: str | None = None,
                hidden: int | None = None, t4_model: tuple[str, int] = ("cfnn1", 18)) -> list[Task]:
    """Tasks of Table 4 (CFNN1H18) or Table 6 (CFNN2H15, plus Table 4's best row, model ``t4_model``)."""
    arch = arch or ("cfnn1" if table == "table4" else "cfnn2")
    hidden = hidden or (18 if table == "table4" else 15)
    tasks = [_task(dataset, r["spec"], arch, hidden, s, ecfg, f"{table} {r['spec']} s{s}")
             for r in table_rows(paper, table) for s in ecfg.seeds]
    if table == "table6":
        tasks += [_task(dataset, "AccGyrMagGRDe", t4_model[0], t4_model[1], s, ecfg, f"table4 AccGyrMagGRDe s{s}")
                  for s in ecfg.seeds]
    return tasks


def neuron_hiddens(step: int) -> list[int]:
    return list(range(10, 51, step))


# --- drivers -----------------------------------------------------------------------------


def _agg_r(results: Sequence[Mapping], split: str = "test") -> dict:
    return metrics.aggregate([r["r"][split] for r in results])


def _times(results, sweep: str) -> dict:
    """Where ``run_sweep`` records the task timings of one sweep: ``results.timings["tasks"][sweep]``."""
    return results.timings.setdefault("tasks", {}).setdefault(sweep, {})


def run_table(table: str, dataset: str, paper: Mapping, ecfg: ExperimentConfig, cache_dir: str | Path,
              opts: SweepOptions, results, arch: str | None = None, hidden: int | None = None,
              t4_model: tuple[str, int] = ("cfnn1", 18)) -> None:
    """Table 4 or 6: network rows (test r, mean +- sd over seeds) and, for Table 4, the baselines.

    ``arch`` / ``hidden`` default to the paper's (CFNN1H18 for Table 4, CFNN2H15 for Table 6);
    ``t4_model`` is the model of Table 6's first row ("best from Table 4").
    """
    arch = arch or ("cfnn1" if table == "table4" else "cfnn2")
    hidden = hidden or (18 if table == "table4" else 15)
    tname = model_name(arch, hidden)
    if table == "table4":
        run_baselines(dataset, paper, results)
    tasks = table_tasks(dataset, paper, table, ecfg, arch, hidden, t4_model)
    out = run_sweep(tasks, cache_dir, opts, description=table, timings=_times(results, table))
    by_spec: dict[tuple[str, str], list] = {}
    for t, o in zip(tasks, out, strict=True):
        by_spec.setdefault((t.config["arch"], t.config["spec"]), []).append(o)
    if table == "table6":
        best = by_spec[(t4_model[0], "AccGyrMagGRDe")][-len(ecfg.seeds):]
        t4name = model_name(*t4_model)
        results.add_r_row("table6", "best_table4:AccGyrMagGRDe", _agg_r(best), label=f"AccGyrMagGRDe ({t4name})",
                          group="best_from_table4", spec="AccGyrMagGRDe", dim=ch.dim("AccGyrMagGRDe"),
                          paper=paper["table4_cfnn1h18"]["applicable"]["AccGyrMagGRDe"], model=t4name)
    for r in table_rows(paper, table):
        res = by_spec[(arch, r["spec"])][:len(ecfg.seeds)]
        results.add_r_row(table, f"{r['group']}:{r['spec']}", _agg_r(res), label=f"{r['spec']} ({tname})",
                          group=r["group"], spec=r["spec"], dim=ch.dim(r["spec"]), paper=r["r"], model=tname)


def run_baselines(dataset: str, paper: Mapping, results) -> dict[str, dict]:
    """Table 4's baseline rows (Acc, GRDa, EKFa, plus VQFa) on the test split; no training."""
    ds = _open_dataset(dataset)
    pb = paper["table4_cfnn1h18"]["baseline"]
    scores = baseline_scores(ds, "test")
    for b, r in scores.items():
        results.add_r_row("table4", f"baseline:{b}", metrics.aggregate([r]), label=f"{b} (baseline)",
                          group="baseline", spec=b, dim=pb.get(b, {}).get("dim", 3 if b == "Acc" else 9),
                          paper=pb.get(b))
    return scores


def run_neurons(dataset: str, ecfg: ExperimentConfig, cache_dir, opts: SweepOptions, results,
                archs: Sequence[str] = ("cfnn1", "cfnn2", "ftdnn"), spec: str = BEST_SPEC) -> dict:
    """Fig. 9: r (train / validation / test) vs H for each architecture; returns the curves."""
    hs = neuron_hiddens(ecfg.hidden_step)
    tasks = [_task(dataset, spec, a, h, s, ecfg, f"neurons {a} H{h} s{s}") for a in archs for h in hs
             for s in ecfg.seeds]
    out = iter(run_sweep(tasks, cache_dir, opts, description="neurons", timings=_times(results, "neurons")))
    curves: dict[str, dict] = {}
    k = len(ecfg.seeds)
    for a in archs:
        c = {"hidden": hs, "r": {s: {"mean": [], "sd": []} for s in SPLITS}, "parameters": []}
        for h in hs:
            res = [next(out) for _ in range(k)]
            for s in SPLITS:
                agg = _agg_r(res, s)
                c["r"][s]["mean"].append(agg["mean"]["A"])
                c["r"][s]["sd"].append(agg["sd"]["A"])
                if s == "test":
                    results.add_r_row("neurons", f"{a}:H{h}", agg, label=model_name(a, h), spec=spec,
                                      dim=ch.dim(spec), model=model_name(a, h), parameters=res[0]["parameters"],
                                      train_minus_test_A=float(np.mean([o["r"]["train"]["A"] - o["r"]["test"]["A"]
                                                                        for o in res])))
            c["parameters"].append(res[0]["parameters"])
        curves[a] = c
    results.extra["neurons"] = curves
    return curves


def run_position(dataset: str, paper: Mapping, ecfg: ExperimentConfig, cache_dir, opts: SweepOptions, results,
                 arch: str = "cfnn2", spec: str = BEST_SPEC) -> dict:
    """Table 7, Fig. 10 and the Figs. 11-13 traces for GRDa, EKFa (VQFa), the network and the truth."""
    ds = _open_dataset(dataset)
    h = ecfg.position_hidden
    name = model_name(arch, h)
    wins = figure_windows(ds, ecfg.figure_windows, ecfg.figure_window_s, ecfg.windows.seed)
    stride = max(1, round(ds.rate_hz / 20))  # 20 Hz is plenty for plots of 30-s traces
    wdict = asdict(ecfg.windows)
    wdict["horizons_s"] = list(wdict["horizons_s"])
    traces = [[n, k0, m, stride] for n, k0, m in wins]
    tasks = [_task(dataset, spec, arch, h, s, ecfg, f"position {name} s{s}", position=wdict,
                   traces=traces if s == ecfg.seeds[0] else None) for s in ecfg.seeds]
    out = run_sweep(tasks, cache_dir, opts, description="position", timings=_times(results, "position"))
    # baselines and truth: deterministic, computed here on the same windows
    names = ds.split_names("validation")
    scen = {n: ds.scenario(n) for n in names}
    methods = {b: {n: scen[n][b] for n in names} for b in ("GRDa", "EKFa", "VQFa") if b in ds.tokens}
    methods["truth"] = {n: scen[n]["target"] for n in names}
    base = position_experiment(scen, methods, ecfg.windows)
    pt7 = paper["table7_position_error_m"]
    sel = paper.get("cfnn2h34", {})
    results.add_r_row("selected", name, _agg_r(out), label=f"{spec} ({name})", spec=spec, dim=ch.dim(spec),
                      model=name, paper={"A": sel["rTE_A_selected"]} if "rTE_A_selected" in sel else None,
                      parameters=out[0]["parameters"])
    per_method = {m: [base] for m in methods}
    per_method[name] = [o["position"] for o in out]
    for m, runs in per_method.items():
        key = "model" if m == name else m
        for hk in runs[0]["table7"][key]:
            agg = metrics.aggregate_vectors([r["table7"][key][hk] for r in runs])
            results.add_table7(m, hk, agg, paper=pt7.get(m, {}).get(hk))
    growth = {"t_s": base["growth"]["t_s"], "median_m": {m: base["growth"]["median_m"][m] for m in methods}}
    g_nn = np.array([o["position"]["growth"]["median_m"]["model"] for o in out])
    growth["median_m"][name] = g_nn.mean(axis=0).tolist()
    growth["sd_m"] = {name: g_nn.std(axis=0, ddof=1).tolist()} if len(out) > 1 else {}
    tr = []
    for (n, k0, m), t_nn in zip(wins, out[0]["traces"], strict=True):
        sc = scen[n]
        sl = slice(k0, k0 + m + 1, stride)
        tr.append({"scenario": n, "start_s": k0 / ds.rate_hz, "t_s": t_nn["t_s"],
                   "truth": {"pos": sc["pos_m"][sl].tolist(), "vel": sc["vel_mps"][sl].tolist(),
                             "acc": sc["target"][sl].tolist()},
                   "estimates": {name: {k: t_nn[k] for k in ("pos", "vel", "acc")},
                                 **{b: {k: v[::stride].tolist() for k, v in integrate_window(sc, sc[b], k0, m).items()
                                        if k != "t_s"} for b in ("GRDa", "EKFa") if b in methods}}})
    traj = {m: base["trajectory"][m] for m in methods}
    runs = [o["position"]["trajectory"]["model"] for o in out]
    traj[name] = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
    vel = dict(base["table7_vel"])
    vel[name] = {h: np.mean([o["position"]["table7_vel"]["model"][h] for o in out], axis=0).tolist()
                 for h in out[0]["position"]["table7_vel"]["model"]}
    results.extra["position"] = {"model": name, "windows": base["windows"], "rate_hz": base["rate_hz"],
                                 "table7_vel": vel, "trajectory_errors": traj, "growth": growth, "traces": tr}
    return results.extra["position"]


def run_channels(dataset: str, ecfg: ExperimentConfig, cache_dir, opts: SweepOptions, results,
                 spec: str = BEST_SPEC, arch: str = "cfnn2") -> dict:
    """Appendix B: CFNN2 with each input column of ``spec`` skipped (plus the full input)."""
    variants = [("all", spec)] + list(ch.skip_variants(spec))
    tasks = [_task(dataset, v, arch, h, s, ecfg, f"channels H{h} -{c} s{s}")
             for h in ecfg.channel_hidden for c, v in variants for s in ecfg.seeds]
    out = iter(run_sweep(tasks, cache_dir, opts, description="channels", timings=_times(results, "channels")))
    fig = {"channels": [c for c, _ in variants], "nets": {}}
    for h in ecfg.channel_hidden:
        net = model_name(arch, h) if arch != "linear" else f"LINEAR{h}"
        fig["nets"][net] = {ax: [] for ax in metrics.AXES}
        for c, v in variants:
            agg = _agg_r([next(out) for _ in ecfg.seeds])
            results.add_r_row(f"channels_{net}", c, agg, label=f"skip {c}" if c != "all" else "all channels",
                              spec=v, dim=ch.dim(v), model=net)
            for ax in metrics.AXES:
                fig["nets"][net][ax].append(agg["mean"][ax])
    results.extra["channels"] = fig
    return fig


def run_rate(database: str, dataset: str, ecfg: ExperimentConfig, cache_dir, opts: SweepOptions, results,
             divisors: Sequence[int] | None = None, spec: str = BEST_SPEC,
             build: Callable[..., None] | None = None, arch: str = "cfnn2") -> dict:
    """Appendix A: the dataset rebuilt at each divisor of the raw rate, CFNN2 trained on each."""
    ds = _open_dataset(dataset)
    divisors = list(divisors or ecfg.rate_divisors)
    sha = content_sha256(database)
    if ds.attrs.get("source_db_sha256") not in (None, sha):
        raise DataError(f"dataset {dataset} was not built from this database (SHA-256 differs)", database)
    work = Path(cache_dir) / "rate_datasets"
    paths = {}
    for d in divisors:
        if d == ds.decimation:
            paths[d] = dataset
            continue
        # named by what defines it, so a changed database or config never reuses a stale file
        p = work / f"d{d:03d}-{config_hash({'db': sha, 'config': ds.config, 'seed': ds.seed, 'd': d})}.h5"
        cached_dataset(p, lambda p=p, d=d: (build or _build_at_divisor)(database, str(p), d, ds.config, ds.seed))
        paths[d] = str(p)
    tasks = [_task(paths[d], spec, arch, ecfg.rate_hidden, s, ecfg, f"rate d{d} s{s}")
             for d in divisors for s in ecfg.seeds]
    out = iter(run_sweep(tasks, cache_dir, opts, description="rate", timings=_times(results, "rate")))
    raw = ds.rate_hz * ds.decimation
    fig = {"divisors": list(divisors), "rates_hz": [raw / d for d in divisors], "r": {}}
    rows = {ax: {"mean": [], "sd": []} for ax in metrics.AXES}
    for d in divisors:
        agg = _agg_r([next(out) for _ in ecfg.seeds])
        results.add_r_row("rate", f"d{d}", agg, label=f"{raw / d:g} Hz (÷{d})", spec=spec, dim=ch.dim(spec),
                          model=model_name(arch, ecfg.rate_hidden), divisor=d)
        for ax in metrics.AXES:
            rows[ax]["mean"].append(agg["mean"][ax])
            rows[ax]["sd"].append(agg["sd"][ax])
    fig["r"] = rows
    results.extra["rate"] = fig
    return fig


def cached_dataset(path: Path, build: Callable[[], Any]) -> bool:
    """Make sure the cache file ``path`` is whole: rebuild it unless its SHA-256 matches its ``.sha256`` stamp.

    ``build()`` writes ``path`` (atomically); the stamp ``<path>.sha256`` is written after it,
    so a file without a matching stamp (truncated, damaged, or left by an older version)
    is rebuilt, never read. Returns True when it was (re)built.
    """
    stamp = path.with_name(path.name + ".sha256")
    if path.exists() and stamp.exists():
        try:
            if stamp.read_text().strip() == content_sha256(path):
                return False
        except (OSError, DataError):
            pass
    for f in (stamp, path):
        f.unlink(missing_ok=True)
    build()
    write_text_atomic(stamp, content_sha256(path) + "\n")
    return True


def _build_at_divisor(database: str, out: str, divisor: int, base_config: Mapping, seed: int) -> None:
    cfg = dict(base_config)
    cfg["rate_hz"] = None
    cfg["decimation"] = int(divisor)
    build_dataset(database, out, from_dict(DatasetConfig, cfg, "dataset"), seed=seed)
