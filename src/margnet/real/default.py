"""The product's default estimator trained on a dataset, selected and scored as ``margnet evaluate`` scores.

::

    res = train_default("ds.h5", seeds=(0, 1, 2))      # DefaultResult
    res.model.save("model.safetensors")                 # a HybridEstimator (margnet.nn.hybrid)
    res.r["test"]["A"], res.pos_err_m["test"]["5"], res.fallback, res.summary()
    train_default("quad.h5", HybridConfig(no_mag=True))                      # magnetometer-free (6-axis bases)
    train_default("quad.h5", init="sim.safetensors", mix=["ds0_6.h5"])       # fine-tuning, sim + real mixed

The network layer trains (:func:`margnet.nn.hybrid_train.fit_hybrid`); this module injects the
validation score it selects by: the median position error per axis after each horizon of
:class:`~margnet.metrics.integration.WindowConfig` (5, 10, 15 s, 100 windows, seed 0 -- the
windows of ``margnet evaluate``), every prediction integrated from the true initial state
over the same windows (:func:`margnet.metrics.evaluate.rows_for`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import DataError
from margnet.dataset import Dataset
from margnet.dataset.splits import SPLITS
from margnet.metrics.evaluate import horizon_key, rows_for
from margnet.metrics.integration import WindowConfig
from margnet.nn.hybrid import HybridConfig, HybridEstimator, base_candidates, plan_for
from margnet.nn.hybrid_train import HybridFit, ScoreFn, fit_hybrid, init_config, init_plan
from margnet.nn.training import stack_tables

TRUTH_KEYS = ("t_s", "pos_m", "vel_mps", "target")


def default_spec(tokens, cfg: HybridConfig | None = None, init: HybridEstimator | None = None) -> str:
    """Channel spec the default estimator trains on, from a dataset's tokens (e.g. ``ds.tokens``): what its
    base reads, for ``base="auto"`` the union over the candidate bases; with ``init`` what a fine-tuning
    run from that model reads."""
    cfg = cfg or HybridConfig()
    if init is not None:
        icfg = init_config(init, cfg)
        plans = [init_plan(init, tokens, icfg)]
        cfnn = init.cfnn is not None or (icfg.hidden > 0 and "IMUf" in tokens)
    else:
        plans = [plan_for(tokens, cfg, b) for b in base_candidates(tokens, cfg)]
        cfnn = cfg.hidden > 0
    return "".join(dict.fromkeys(t for p in plans for t in p.tokens(cfnn)))


def position_score(scenarios: Mapping[str, Mapping[str, np.ndarray]], names: Sequence[str], seg,
                   windows: WindowConfig | None = None) -> ScoreFn:
    """``score(pred) -> (H, 3)`` median position errors (m) of a prediction on the rows of ``names``.

    ``seg`` gives each row's position in ``names`` (a ChannelTable's ``seg``).
    """
    windows = windows or WindowConfig()
    sc = {n: scenarios[n] for n in names}
    seg = np.asarray(seg)
    masks = [seg == i for i in range(len(names))]

    def score(pred: np.ndarray) -> np.ndarray:
        rows, _ = rows_for(sc, {"m": {n: pred[m] for n, m in zip(names, masks, strict=True)}}, windows)
        pe = rows["m"]["pos_err_m"]
        return np.array([pe[horizon_key(h)] for h in windows.horizons_s])

    return score


@dataclass
class DefaultResult:
    """A trained default estimator and its scores (ROW layout of :mod:`margnet.metrics.evaluate`).

    Attributes
    ----------
    model : the selected :class:`~margnet.nn.hybrid.HybridEstimator`
    fit : every seed's run and the selection record
    r : split -> ``{"X", "Y", "Z", "A"}`` Pearson r
    pos_err_m : split -> ``{"5": [x, y, z], "10": ..., "15": ...}`` median position error (m)
    runs : per seed: validation score, gain, axes, best epoch, training wall time, and its own
        ``r`` / ``pos_err_m`` on validation and test (the seed spread)
    windows : integration windows of every score
    wall_s : training and selection wall time (s)
    total_wall_s : including the dataset reads and the per-split scores (s)
    """

    model: HybridEstimator
    fit: HybridFit
    r: dict
    pos_err_m: dict
    runs: list[dict]
    windows: WindowConfig
    wall_s: float
    total_wall_s: float

    @property
    def parameters(self) -> int:
        return self.model.n_params

    @property
    def flops_per_sample(self) -> int:
        return self.model.flops

    @property
    def fallback(self) -> bool:
        return self.model.fallback

    @property
    def axes(self) -> dict[str, str]:
        return dict(self.model.axes)

    @property
    def seeds(self) -> list[int]:
        return self.fit.seeds

    def summary(self) -> dict:
        """What ``margnet train --json`` writes for the default estimator."""
        m = self.model
        return {"estimator": "hybrid", "spec": m.spec, "r": self.r, "pos_err_m": self.pos_err_m,
                "parameters": self.parameters, "flops_per_sample": self.flops_per_sample,
                "flops": m.flops_breakdown(), "fallback": self.fallback, "axes": self.axes, "gain": m.gain,
                "z": m.z, "base": m.plan.base, "seeds": self.seeds, "selected_seed": self.fit.best.seed,
                "best_epoch": self.fit.best.best_epoch, "epochs": int(m.meta["training"]["epochs"]),
                "validation_score": self.fit.best.score, "axis_scores": self.fit.best.axis_scores,
                "windows": to_dict(self.windows), "wall_s": self.wall_s, "total_wall_s": self.total_wall_s,
                "runs": self.runs}


def _columns(table_cols: list[str], model_cols: list[str]) -> np.ndarray:
    return np.array([table_cols.index(c) for c in model_cols], dtype=np.int64)


def _open(d) -> Dataset:
    return d if isinstance(d, Dataset) else Dataset.open(d)


def train_default(dataset: str | Path | Dataset, cfg: HybridConfig | None = None, seeds: Sequence[int] = (0, 1, 2),
                  windows: WindowConfig | None = None, callback: Callable[[dict], None] | None = None, *,
                  init: str | Path | HybridEstimator | None = None, mix: Sequence[str | Path | Dataset] = (),
                  validation: str | Path | Dataset | None = None) -> DefaultResult:
    """Train the default estimator on a dataset's train split, select on validation, score every split.

    Parameters
    ----------
    dataset : dataset file or an open :class:`~margnet.dataset.Dataset`; its validation split selects
        the model and its splits are scored
    cfg : :class:`~margnet.nn.hybrid.HybridConfig`
    seeds : training seeds (the design uses at least 3)
    windows : integration windows of the validation score and the reported ``pos_err_m``
        (default: ``margnet evaluate``'s 5/10/15 s, 100 windows, seed 0)
    callback : per-epoch progress record ``{"seed", "epoch", "loss"}``
    init : fine-tuning: a default-estimator model (file or loaded) to continue from
        (:func:`margnet.nn.hybrid_train.fit_hybrid`); its base, taus, Z filter and bias settings are kept
    mix : more datasets whose **train** splits join the training set (e.g. the simulator's next to
        real flights); they need the same channels and rate; their validation / test splits are unused
    validation : a dataset whose validation split selects the model (base, epoch, gain, per-axis
        fallback) and whose splits are scored, instead of ``dataset``'s; ``dataset``'s (and ``mix``'s)
        train splits train (e.g. simulator data, selected on the target vehicle's real flights). The
        model's ``dataset`` entry is then this one (its channel settings, its flight splits)

    Raises
    ------
    DataError
        A dataset without the base channels, or a split with no scenario long enough for the windows.
    """
    t0 = time.perf_counter()
    ds = _open(dataset)
    extra = [_open(d) for d in mix]
    sel = ds if validation is None else _open(validation)
    cfg = cfg or HybridConfig()
    windows = windows or WindowConfig()
    if isinstance(init, (str, Path)):
        from margnet.nn import Estimator

        init = Estimator.load(init)
    if init is not None and not isinstance(init, HybridEstimator):
        raise DataError(f"--init {init.path}: a paper network, not the default estimator (add --arch / --inputs "
                        "/ --hidden to fine-tune a network)")
    sets = [ds, *extra] + ([sel] if validation is not None else [])
    tokens = [t for t in ds.tokens if all(t in d.tokens for d in sets)]
    spec = default_spec(tokens, cfg, init)
    tables = {s: sel.table(spec, s) for s in ("validation", "test")}
    train_sets = [ds, *extra]
    parts = [d.table(spec, "train") for d in train_sets]
    for d, t in [(sel, tables["validation"]), (sel, tables["test"]), *zip(train_sets, parts, strict=True)]:
        if t.n == 0:
            raise DataError(f"split {t.split!r} holds no samples", d.path)
    # scenario names: a dataset's own for the selecting one, prefixed with the file name for the others
    prefixes = [("" if i == 0 and validation is None else Path(d.path).name + ":") for i, d in enumerate(train_sets)]
    tables["train"] = stack_tables(parts, prefixes, source=sel.provenance()) if len(parts) > 1 or prefixes[0] \
        else parts[0]
    truth = {}
    for d, names, pre in [(sel, sel.split_names("validation") + sel.split_names("test"), "")] + [
            (d, t.scenarios, pre) for d, t, pre in zip(train_sets, parts, prefixes, strict=True)]:
        for n in names:
            sc = d.scenario(n)
            truth[pre + n] = {k: sc[k] for k in TRUTH_KEYS}
    val = tables["validation"]
    fit = fit_hybrid(tables["train"], val, position_score(truth, val.scenarios, val.seg, windows), cfg, seeds,
                     callback, init=init)
    if extra or validation is not None:
        mixed = [d.provenance().to_meta() for d in ([ds, *extra] if validation is not None else extra)]
        for run in fit.runs:
            run.model.meta["training"]["mix"] = mixed

    def rows(model: HybridEstimator, split: str) -> dict:
        t = tables[split]
        pred = model.predict(t.X[:, _columns(t.columns, model.columns)], t.seg)
        est = {n: pred[t.seg == i] for i, n in enumerate(t.scenarios)}
        got, _ = rows_for({n: truth[n] for n in t.scenarios}, {"model": est}, windows)
        return got["model"]

    best = fit.model
    scored = {s: rows(best, s) for s in SPLITS}
    r = {s: scored[s]["r"] for s in SPLITS}
    pos = {s: scored[s]["pos_err_m"] for s in SPLITS}
    best.meta["metrics"] = {"r": r, "pos_err_m": pos, "windows": to_dict(windows)}
    runs = []
    for run in fit.runs:
        own = scored if run is fit.best else {s: rows(run.model, s) for s in ("validation", "test")}
        runs.append(dict(run.summary(), spec=run.model.spec, parameters=run.model.n_params,
                         **{f"{k}_{s}": own[s][k] for s in ("validation", "test") for k in ("r", "pos_err_m")}))
    return DefaultResult(model=best, fit=fit, r=r, pos_err_m=pos, runs=runs, windows=windows, wall_s=fit.wall_s,
                         total_wall_s=time.perf_counter() - t0)
