"""Arrays in, trained :class:`~margnet.nn.estimator.Estimator` out: scaling, delays, init, trainer.

Data division is by scenario, as the dataset provides it (train / validation / test),
not MATLAB's random ``dividerand``: the validation split drives early stopping, the
test split is never seen here.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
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


def stack_tables(tables, prefixes=None, source=None) -> ChannelTable:
    """One training table of several datasets' tables (a mix of simulated and real flights).

    Columns, spec and rate must agree; scenario ids follow on and names get ``prefixes`` (default:
    none for the first table, the dataset file's name for the others, ``ds0.h5:003_loop``, so they
    stay unique); the provenance is ``source`` (default the first table's: the dataset whose
    validation split selects the model).
    """
    tables = list(tables)
    if not tables or not all(isinstance(t, ChannelTable) for t in tables):
        raise DataError("stack_tables needs one or more ChannelTables")
    first = tables[0]
    if prefixes is None:
        prefixes = [""] + [(Path(t.source.path).name + ":" if t.source is not None and t.source.path
                            else f"table{i}:") for i, t in enumerate(tables[1:], start=1)]
    if len(prefixes) != len(tables):
        raise DataError(f"{len(prefixes)} prefixes for {len(tables)} tables")
    for t in tables[1:]:
        where = t.source.path if t.source is not None else "a table"
        if t.columns != first.columns:
            raise DataError(f"{where}: columns {t.columns} differ from the first dataset's {first.columns}")
        if (t.rate_hz is None) != (first.rate_hz is None) or (
                t.rate_hz is not None and abs(t.rate_hz - first.rate_hz) > 1e-9 * first.rate_hz):
            raise DataError(f"{where}: rate {t.rate_hz} Hz differs from the first dataset's {first.rate_hz} Hz")
    segs, names, off = [], [], 0
    for t, pre in zip(tables, prefixes, strict=True):
        segs.append(np.asarray(t.seg) + off)
        off += len(t.scenarios) if t.scenarios else (int(np.max(t.seg)) + 1 if t.n else 0)
        names += [pre + n for n in t.scenarios]
    return ChannelTable(X=np.vstack([t.X for t in tables]), Y=np.vstack([t.Y for t in tables]),
                        seg=np.concatenate(segs), columns=list(first.columns), units=list(first.units),
                        spec=first.spec, rate_hz=first.rate_hz, split=first.split, scenarios=names,
                        source=first.source if source is None else source)


def fit(train, val=None, cfg: TrainConfig | None = None, seed: int = 0, spec: str | None = None,
        columns: list[str] | None = None, callback: Callable[[dict], None] | None = None,
        dataset: dict | None = None, probe: dict[str, Split] | None = None,
        init: Estimator | None = None) -> tuple[Estimator, TrainResult]:
    """Train one network (from initial weights, or fine-tune a trained one with ``init``).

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
    init : a trained network (``margnet train --init MODEL``): training continues from its weights
        with its input / output scaling, architecture and hidden size (``cfg.arch`` / ``cfg.hidden``
        are replaced by its own, ``cfg.init`` is unused); the data must have its columns

    Returns
    -------
    (Estimator, TrainResult) : the best-validation model and the trainer's own record
        (:class:`margnet.nn._torchnet.TrainResult`: epochs, stopped, best_epoch, wall_s, history);
        :func:`margnet.nn.train` wraps both, with scores, in a :class:`~margnet.nn.runs.TrainingRun`
    """
    import torch  # lazy: keeps `import margnet.nn` torch-free

    cfg = cfg or TrainConfig()
    spec, columns, dataset = _provenance(train, val, spec, columns, dataset)
    if init is not None:
        if getattr(init, "kind", "network") != "network":
            raise DataError("fit(init=...) continues a paper network; the default estimator's is fit_hybrid(init=...)")
        if init.columns is not None and columns is not None and list(columns) != list(init.columns):
            raise DataError(f"--init: the model reads columns {init.columns} ({init.spec}), the data gives "
                            f"{list(columns)}")
        cfg = replace(cfg, arch=init.arch.name, hidden=int(init.arch.hidden[0]))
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
    arch = architecture(cfg.arch, cfg.hidden) if init is None else init.arch
    if init is None:
        s_in = MinMax.fit(X, cfg.scaling, cfg.remove_constant, "training inputs")
        s_out = MinMax.fit(Y, cfg.scaling, False, "training targets")
    else:
        if X.shape[1] != init.n_in or Y.shape[1] != init.net.n_out:
            raise DataError(f"--init: the model has {init.n_in} inputs / {init.net.n_out} outputs, the data "
                            f"{X.shape[1]} / {Y.shape[1]}")
        s_in, s_out = init.in_scale, init.out_scale
    U = delay_embed(s_in.apply(X), seg, arch.delays)
    T = s_out.apply(Y)
    tr = (U, T)
    va = None
    if val is not None:
        Uv = delay_embed(s_in.apply(Xv), segv, arch.delays)
        va = (Uv, s_out.apply(Yv))
    if init is None:
        net = Network(arch, U.shape[1], Y.shape[1])
        initialize(net, np.stack([U.min(axis=0), U.max(axis=0)], axis=1), seed, cfg.init)
    else:
        net = init.net.copy()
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
    if init is not None:
        training["init"] = {"model": None if init.path is None else str(init.path), "spec": init.spec,
                            "dataset": (init.meta.get("dataset") or {}).get("path"),
                            "trainer": (init.meta.get("training") or {}).get("trainer")}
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
