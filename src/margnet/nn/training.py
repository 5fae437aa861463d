"""Arrays in, trained :class:`~margnet.nn.estimator.Estimator` out: scaling, delays, init, trainer.

Data division is by scenario, as the dataset provides it (train / validation / test),
not MATLAB's random ``dividerand``: the validation split drives early stopping, the
test split is never seen here.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import DataError, check_finite
from margnet.core.records import ChannelTable
from margnet.core.stats import pearson_r, r_xyza
from margnet.nn.configs import FastConfig, LMConfig
from margnet.nn.estimator import Estimator
from margnet.nn.init import initialize
from margnet.nn.models import Network, architecture, delay_embed
from margnet.nn.scaling import MinMax

if TYPE_CHECKING:
    from margnet.nn._torchnet import TrainResult


@dataclass
class TrainConfig:
    """Everything that defines a training run except the data and the seed.

    ``arch``/``hidden``: network (hidden = neurons per hidden layer); ``trainer``: ``lm``
    (MATLAB trainlm) or ``fast`` (Adam); ``init``: ``nguyen-widrow`` (MATLAB initnw) or
    ``glorot``; ``scaling``/``remove_constant``: MATLAB's mapminmax / removeconstantrows.
    """

    arch: Literal["cfnn1", "cfnn2", "ftdnn"] = "cfnn2"
    hidden: int = 34
    trainer: Literal["fast", "lm"] = "fast"
    init: Literal["nguyen-widrow", "glorot"] = "nguyen-widrow"
    scaling: bool = True
    remove_constant: bool = True
    lm: LMConfig = field(default_factory=LMConfig)
    fast: FastConfig = field(default_factory=FastConfig)

    def __post_init__(self):
        architecture(self.arch, self.hidden)  # validates both


Split = tuple[np.ndarray, np.ndarray, np.ndarray | None]


def _check_split(data, name: str) -> Split:
    try:
        X, Y, *rest = data
        seg = rest[0] if len(rest) == 1 else None
        if len(rest) > 1:
            raise ValueError
    except (TypeError, ValueError):
        raise DataError(f"{name}: expected (X, Y, seg), (X, Y) or a ChannelTable") from None
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0] or X.shape[0] < 2:
        raise DataError(f"{name}: need X (N, d) and Y (N, k) with N >= 2, got {X.shape} and {Y.shape}")
    if seg is not None:
        seg = np.asarray(seg)
        if seg.shape != (X.shape[0],):
            raise DataError(f"{name}: seg has shape {seg.shape}, expected ({X.shape[0]},)")
    check_finite(f"{name} inputs", X)
    check_finite(f"{name} targets", Y)
    return X, Y, seg


def _provenance(train, val, spec, columns, dataset):
    """spec, columns and the ``dataset`` entry from ChannelTables, unless given explicitly."""
    tables = [t for t in (train, val) if isinstance(t, ChannelTable)]
    if not tables:
        return spec, columns, dataset
    first = tables[0]
    for t in tables[1:]:
        if t.columns != first.columns:
            raise DataError(f"validation table has columns {t.columns} ({t.spec}), "
                            f"the training table {first.columns} ({first.spec})")
    if spec is None:
        spec = first.spec
    if columns is None:
        columns = list(first.columns)
    if dataset is None and first.source is not None:
        dataset = first.source.to_meta()
    return spec, columns, dataset


def fit(train, val=None, cfg: TrainConfig | None = None, seed: int = 0, spec: str | None = None,
        columns: list[str] | None = None, callback: Callable[[dict], None] | None = None,
        dataset: dict | None = None, probe: dict[str, Split] | None = None) -> tuple[Estimator, TrainResult]:
    """Train one network.

    Parameters
    ----------
    train, val : :class:`~margnet.core.records.ChannelTable` or ``(X, Y, seg)`` / ``(X, Y)``:
        raw inputs (N, d), targets (N, 3, m/s^2), scenario ids (or None); ``val`` drives
        early stopping and may be None
    cfg : the run's :class:`TrainConfig`
    seed : the only source of randomness (initial weights, mini-batch order)
    spec, columns : channel spec and column names stored with the model (default: the
        tables' own)
    callback : called with ``{"epoch", "perf", "vperf", "val_r", "time_s", ...}`` per epoch
    dataset : JSON-ready description of the data source, stored with the model (default: the
        training table's ``source``: dataset path, sha256, source_db_sha256, samples, rate_hz,
        config -- what ``estimate`` / ``validate`` need to recompute the channels)
    probe : extra ``name -> (X, Y, seg)`` splits whose r(A) the callback record carries as
        ``"r_<name>"`` (learning curves, benchmarks); they never influence training

    Returns
    -------
    (Estimator, TrainResult) : the best-validation model and the trainer's own record
        (:class:`margnet.nn._torchnet.TrainResult`: epochs, stopped, best_epoch, wall_s, history);
        :func:`margnet.nn.train` wraps both, with scores, in a :class:`~margnet.nn.runs.TrainingRun`
    """
    import torch  # lazy: keeps `import margnet.nn` torch-free

    cfg = cfg or TrainConfig()
    spec, columns, dataset = _provenance(train, val, spec, columns, dataset)
    X, Y, seg = _check_split(train, "training split")
    if val is not None:
        Xv, Yv, segv = _check_split(val, "validation split")
        if Xv.shape[1] != X.shape[1] or Yv.shape[1] != Y.shape[1]:
            raise DataError(f"validation split has {Xv.shape[1]} inputs / {Yv.shape[1]} targets, "
                            f"training split {X.shape[1]} / {Y.shape[1]}")
    if columns is not None and len(columns) != X.shape[1]:
        raise DataError(f"{len(columns)} column names for {X.shape[1]} input columns")
    const = np.flatnonzero(Y.max(axis=0) == Y.min(axis=0))
    if const.size:
        raise DataError(f"training targets: column {int(const[0])} is constant, nothing to learn")
    arch = architecture(cfg.arch, cfg.hidden)
    s_in = MinMax.fit(X, cfg.scaling, cfg.remove_constant, "training inputs")
    s_out = MinMax.fit(Y, cfg.scaling, False, "training targets")
    U = delay_embed(s_in.apply(X), seg, arch.delays)
    T = s_out.apply(Y)
    tr = (U, T)
    va = None
    if val is not None:
        Uv = delay_embed(s_in.apply(Xv), segv, arch.delays)
        va = (Uv, s_out.apply(Yv))
    net = Network(arch, U.shape[1], Y.shape[1])
    initialize(net, np.stack([U.min(axis=0), U.max(axis=0)], axis=1), seed, cfg.init)
    torch.manual_seed(int(seed))
    watch = net.copy()
    watched = {} if va is None else {"val_r": (va[0], Yv)}
    for name, split in (probe or {}).items():
        Xp, Yp, segp = _check_split(split, f"probe split {name!r}")
        watched[f"r_{name}"] = (delay_embed(s_in.apply(Xp), segp, arch.delays), Yp)

    def on_epoch(rec: dict, x) -> None:
        if callback is None:
            return
        out = dict(rec)
        if watched:
            watch.set_flat(x.detach().double().cpu().numpy())
        for key, (Uw, Yw) in watched.items():
            pred = s_out.reverse(watch.forward(Uw))
            try:
                out[key] = pearson_r(Yw.ravel(order="F"), pred.ravel(order="F"), key)
            except DataError:  # constant prediction early on: r undefined
                out[key] = float("nan")
        callback(out)

    sub_k = cfg.lm.subsample if cfg.trainer == "lm" else (cfg.fast.subsample if cfg.fast.method == "lm" else 1)
    t0 = time.perf_counter()
    if cfg.trainer == "lm":
        from margnet.nn.lm import train_lm  # lazy: pulls torch

        result = train_lm(net, s_out.gain, tr, va, cfg.lm, callback=on_epoch)
    else:
        from margnet.nn.fast import train_fast  # lazy: pulls torch

        result = train_fast(net, s_out.gain, tr, va, cfg.fast, seed=seed, callback=on_epoch)
    net.set_flat(result.flat)
    training = {
        "trainer": cfg.trainer, "config": to_dict(cfg), "seed": int(seed), "epochs": int(result.epochs),
        "best_epoch": int(result.best_epoch), "stopped": result.stopped,
        "samples": {"train": int(X.shape[0]), "validation": int(Xv.shape[0]) if val is not None else 0,
                    "train_used": int(U.shape[0] if sub_k == 1 else -(-U.shape[0] // sub_k))},
    }
    meta = {"training": training}
    if dataset is not None:
        meta["dataset"] = dataset
    est = Estimator(net, s_in, s_out, spec, columns, meta)
    result.wall_s = time.perf_counter() - t0
    return est, result


def evaluate(est: Estimator, splits: dict[str, Split], dtype=np.float64) -> dict[str, dict[str, float]]:
    """Pearson r (X, Y, Z, A) of ``est`` on each ``name -> (X, Y, seg)`` or ChannelTable (a plain dict;
    :func:`margnet.nn.score` gives the same as an :class:`~margnet.nn.runs.Evaluation`)."""
    out = {}
    for name, data in splits.items():
        X, Y, *rest = data
        seg = rest[0] if rest else None
        out[name] = r_xyza(Y, est.predict(X, seg, dtype=dtype), f"{name} split")
    return out
