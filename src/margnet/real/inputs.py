"""A trained model on real records: the channels it was trained on, computed the dataset's way.

A model file records its channel spec and (``meta["dataset"]``) where its data came from. The
dataset settings that shape the channels (NN rate, anti-alias filter, IMUf window, filter
gains) are found, in this order, in ``meta["dataset"]["config"]``, in the dataset file named by
``meta["dataset"]["path"]`` (its ``config`` attribute), or else the :class:`DatasetConfig`
defaults -- which is what ``margnet dataset build`` uses without a config; ``source`` in the
returned info says which one was used, and outputs record it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from margnet.core.config import from_dict
from margnet.core.errors import ConfigError, DataError, MargnetError, ModelFileError
from margnet.dataset import Dataset, DatasetConfig
from margnet.features import channels as ch
from margnet.features.compute import record_channels


def model_dataset_config(est) -> tuple[DatasetConfig, dict[str, Any]]:
    """``(DatasetConfig, info)`` of the data a model was trained on (see the module docstring)."""
    meta = est.meta.get("dataset") or {}
    where = est.path
    if isinstance(meta, dict) and isinstance(meta.get("config"), dict):
        try:
            return from_dict(DatasetConfig, meta["config"], "model dataset config"), {"source": "model file"}
        except ConfigError as e:
            raise ModelFileError(f"dataset config stored in the model is invalid ({e})", where) from None
    path = meta.get("path") if isinstance(meta, dict) else None
    if path:
        try:
            ds = Dataset.open(path)
            cfg = from_dict(DatasetConfig, ds.config, "dataset config")
            return cfg, {"source": f"dataset file {path}", "dataset": str(path), "rate_hz": ds.rate_hz}
        except MargnetError:
            pass  # moved or deleted: fall back to the defaults, and say so
    return DatasetConfig(), {"source": "DatasetConfig defaults (the model does not record its dataset settings)"}


def model_tokens(est) -> list[str]:
    """Channel tokens of a model's inputs; ModelFileError when the file has no usable spec."""
    if not est.spec:
        raise ModelFileError("model file records no channel spec", est.path)
    try:
        toks = ch.parse(est.spec)
        cols = ch.columns(est.spec)
    except ConfigError as e:
        raise ModelFileError(f"model channel spec is invalid ({e})", est.path) from None
    if est.columns is not None and list(est.columns) != cols:
        raise ModelFileError(f"model columns {est.columns} do not match its spec {est.spec!r}", est.path)
    if len(cols) != est.n_in:
        raise ModelFileError(f"model spec {est.spec!r} has {len(cols)} columns, the network {est.n_in} inputs",
                             est.path)
    return toks


def channel_matrix(arrays: dict[str, np.ndarray], spec: str, path=None) -> np.ndarray:
    """``(N, dim(spec))`` inputs from per-token arrays, in the spec's column order (as ``Dataset.arrays``)."""
    sel = ch.selection(spec)
    missing = [t for t, _ in sel if t not in arrays]
    if missing:
        raise DataError(f"channel {missing[0]!r} was not computed", path)
    return np.concatenate([np.asarray(arrays[t], dtype=np.float64)[:, keep] for t, keep in sel], axis=1)


def model_channels(est, marg, extra_tokens=(), truth=None, path=None, where: str = "log"):
    """Channels (dict) a model needs on a record, plus ``extra_tokens`` (e.g. baselines), and the config used."""
    cfg, info = model_dataset_config(est)
    toks = list(dict.fromkeys(model_tokens(est) + list(extra_tokens)))
    arrs = record_channels(marg, cfg, truth=truth, tokens=toks, path=path, where=where)
    return arrs, cfg, info


def predict_arrays(est, arrays: dict[str, np.ndarray], path=None) -> np.ndarray:
    """Model output (N, 3), m/s^2 world ENU, on one continuous record's channels."""
    X = channel_matrix(arrays, est.spec, path)
    return est.predict(X, np.zeros(X.shape[0], dtype=np.int64))
