"""Training runs as records: one seed (:func:`train`), the best of several (:func:`train_repeats`).

:func:`~margnet.nn.training.fit` trains one network and returns the trainer's own record
(``TrainResult``: weights, epochs, history); the functions here add what a user (and
``margnet train``) wants from a run -- Pearson r on every split, parameters, FLOPs -- as
dataclasses::

    run = train(train_table, val_table, arch="cfnn1", hidden=8, epochs=50, test=test_table)
    run.r["test"]["A"], run.model.save("m.safetensors")
    best = train_repeats(train_table, val_table, repeats=5)   # seeds 0..4, keeps the best validation r(A)
    best.mean["test"]["A"], best.sd["test"]["A"], best.model

Data are :class:`~margnet.core.records.ChannelTable` (``Dataset.table(spec, split)``: the
model then records its spec, columns and dataset provenance) or ``(X, Y, seg)`` / ``(X, Y)``
tuples of numpy arrays.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from margnet.core.errors import ConfigError
from margnet.nn.estimator import Estimator
from margnet.nn.training import TrainConfig, evaluate, fit

if TYPE_CHECKING:
    from margnet.nn._torchnet import TrainResult

AXES = ("X", "Y", "Z", "A")
RScores = dict[str, dict[str, float]]  # split -> {X, Y, Z, A} Pearson r


@dataclass
class Evaluation:
    """Pearson r of a model per split (``r[split]`` = ``{"X", "Y", "Z", "A"}``); ``ev["test"]`` is ``ev.r["test"]``."""

    r: RScores

    def __getitem__(self, split: str) -> dict[str, float]:
        return self.r[split]

    @property
    def splits(self) -> list[str]:
        return list(self.r)


@dataclass
class TrainingRun:
    """One trained network (one seed) and its scores.

    Attributes
    ----------
    model : the best-validation :class:`~margnet.nn.estimator.Estimator` (its ``meta["metrics"]``
        holds ``r``)
    r : Pearson r per split evaluated (``train``, ``validation``, ``test`` when given)
    epochs, stopped : epochs run and why training stopped
    wall_s : wall time of the training loop, s
    seed : the run's seed
    parameters, flops_per_sample : network size (FLOPs in the paper's convention)
    details : the trainer's own record (``best_epoch``, per-epoch ``history``), None if not kept
    """

    model: Estimator
    r: RScores
    epochs: int
    stopped: str
    wall_s: float
    seed: int
    parameters: int
    flops_per_sample: int
    details: TrainResult | None = None

    def summary(self) -> dict[str, Any]:
        """JSON-ready ``{"r", "parameters", "flops_per_sample", "wall_s", "epochs", "stopped", "seed"}``."""
        return {"r": self.r, "parameters": self.parameters, "flops_per_sample": self.flops_per_sample,
                "wall_s": self.wall_s, "epochs": self.epochs, "stopped": self.stopped, "seed": self.seed}


@dataclass
class RepeatedRuns:
    """Seeds ``seed .. seed + k - 1`` of one configuration; ``best`` has the highest validation r(A).

    ``mean`` / ``sd`` (ddof 1; NaN for a single run) summarise ``r`` over the runs.
    """

    runs: list[TrainingRun]
    best: TrainingRun

    @property
    def model(self) -> Estimator:
        return self.best.model

    @property
    def seeds(self) -> list[int]:
        return [run.seed for run in self.runs]

    def _over_runs(self, f) -> RScores:
        return {sp: {ax: float(f([run.r[sp][ax] for run in self.runs])) for ax in AXES} for sp in self.runs[0].r}

    @property
    def mean(self) -> RScores:
        return self._over_runs(np.mean)

    @property
    def sd(self) -> RScores:
        return self._over_runs(lambda v: np.std(v, ddof=1) if len(v) > 1 else float("nan"))

    def summary(self) -> dict[str, Any]:
        """What ``margnet train --json`` writes: the run's summary (one run), or the mean ``r`` plus
        ``r_sd``, ``seeds`` and every run (several; parameters, epochs, stopped of the best run,
        ``wall_s`` the mean)."""
        b = self.best
        if len(self.runs) == 1:
            s = b.summary()
            del s["seed"]
            return s
        return {"r": self.mean, "parameters": b.parameters, "flops_per_sample": b.flops_per_sample,
                "wall_s": float(np.mean([run.wall_s for run in self.runs])), "epochs": b.epochs,
                "stopped": b.stopped, "r_sd": self.sd, "seeds": self.seeds,
                "runs": [run.summary() for run in self.runs]}


def configure(cfg: TrainConfig | None = None, **changes) -> TrainConfig:
    """``cfg`` (default :class:`TrainConfig`) with ``changes``.

    Top-level keys (``arch``, ``hidden``, ``trainer``, ``init``, ``scaling``, ``remove_constant``,
    ``lm``, ``fast``) are applied first; ``device`` goes to both trainers; any other key (e.g.
    ``epochs``, ``max_time_s``, ``lr``) to the config of the trainer in use. ConfigError on an
    unknown key or a bad value.
    """
    cfg = cfg or TrainConfig()
    top_keys = {f.name for f in dataclasses.fields(TrainConfig)}
    top = {k: v for k, v in changes.items() if k in top_keys}
    rest = {k: v for k, v in changes.items() if k not in top_keys}
    device = rest.pop("device", None)
    try:
        cfg = dataclasses.replace(cfg, **top)
        if device is not None:
            cfg = dataclasses.replace(cfg, lm=dataclasses.replace(cfg.lm, device=device),
                                      fast=dataclasses.replace(cfg.fast, device=device))
        if rest:
            sub = getattr(cfg, cfg.trainer)
            valid = {f.name for f in dataclasses.fields(sub)}
            bad = sorted(set(rest) - valid)
            if bad:
                raise ConfigError(f"unknown training setting {bad[0]!r} (valid: {', '.join(sorted(top_keys))}, "
                                  f"device, and the {cfg.trainer} trainer's {', '.join(sorted(valid))})")
            cfg = dataclasses.replace(cfg, **{cfg.trainer: dataclasses.replace(sub, **rest)})
    except (TypeError, ValueError) as e:
        raise ConfigError(str(e)) from None
    return cfg


def score(est: Estimator, splits: dict, dtype=np.float64) -> Evaluation:
    """Pearson r (X, Y, Z, A) of ``est`` on each ``name -> ChannelTable or (X, Y, seg)``."""
    return Evaluation(evaluate(est, splits, dtype=dtype))


def _splits(train, validation, test) -> dict:
    out = {"train": train}
    if validation is not None:
        out["validation"] = validation
    if test is not None:
        out["test"] = test
    return out


def train(train, validation=None, cfg: TrainConfig | None = None, *, test=None, seed: int = 0,
          spec: str | None = None, columns: list[str] | None = None, dataset: dict | None = None,
          callback: Callable[[dict], None] | None = None, init: Estimator | None = None, **changes) -> TrainingRun:
    """Train one network on ``train`` (early stopping on ``validation``) and score it on every split given.

    Parameters
    ----------
    train, validation, test : ChannelTable, ``(X, Y, seg)`` or ``(X, Y)`` (inputs (N, d), targets
        (N, 3) m/s^2); ``test`` is only scored, never seen by training
    cfg : :class:`TrainConfig`; ``**changes`` adjust it (:func:`configure`: ``arch="cfnn1"``,
        ``hidden=8``, ``epochs=50``, ...)
    seed : seed of the weights and batch order
    spec, columns, dataset, callback : as :func:`~margnet.nn.training.fit` (default: from the tables)
    init : a trained network to continue from (fine-tuning, :func:`~margnet.nn.training.fit`)

    Returns
    -------
    TrainingRun
    """
    return _run(train, validation, test, configure(cfg, **changes), seed, spec, columns, dataset, callback, init)


def _run(train, validation, test, cfg: TrainConfig, seed: int, spec, columns, dataset, callback,
         init: Estimator | None = None) -> TrainingRun:
    est, res = fit(train, validation, cfg, seed=seed, spec=spec, columns=columns, callback=callback, dataset=dataset,
                   init=init)
    r = evaluate(est, _splits(train, validation, test))
    est.meta["metrics"] = {"r": r}
    return TrainingRun(model=est, r=r, epochs=int(res.epochs), stopped=res.stopped, wall_s=res.wall_s, seed=int(seed),
                       parameters=est.n_params, flops_per_sample=est.flops, details=res)


def train_repeats(train, validation=None, cfg: TrainConfig | None = None, *, test=None, seed: int = 0,
                  repeats: int = 1, spec: str | None = None, columns: list[str] | None = None,
                  dataset: dict | None = None,
                  make_callback: Callable[[int], Callable[[dict], None] | None] | None = None,
                  on_run: Callable[[TrainingRun], None] | None = None, init: Estimator | None = None,
                  **changes) -> RepeatedRuns:
    """:func:`train` with seeds ``seed .. seed + repeats - 1``; keeps the run with the best validation r(A).

    ``make_callback(seed)`` is called before each run and returns that run's per-epoch callback
    (progress bars); ``on_run(run)`` after each. Ties keep the earlier seed; without a
    validation split the training r(A) decides. ``init``: every run continues from this network.
    """
    if repeats < 1:
        raise ConfigError(f"repeats must be >= 1, got {repeats}")
    cfg = configure(cfg, **changes)
    pick = "validation" if validation is not None else "train"
    runs: list[TrainingRun] = []
    best: TrainingRun | None = None
    for k in range(repeats):
        s = seed + k
        run = _run(train, validation, test, cfg, s, spec, columns, dataset,
                   make_callback(s) if make_callback is not None else None, init)
        runs.append(run)
        if on_run is not None:
            on_run(run)
        if best is None or run.r[pick]["A"] > best.r[pick]["A"]:
            best = run
    return RepeatedRuns(runs=runs, best=best)
