"""The dataset file (``format = "margnet-dataset/1"``): reader, summary, file hash.

Layout as docs/ARCHITECTURE.md and docs/dataset.md; written by
:func:`margnet.dataset.build.build_dataset` (and :mod:`margnet.real.broadset`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from margnet.core.errors import ConfigError, DataError
from margnet.core.records import ChannelTable, DatasetSource
from margnet.dataset.splits import SPLITS
from margnet.features import channels as ch
from margnet.io.h5 import get_json_attr, h5_open
from margnet.io.limits import PlausibilityLimits

FORMAT = "margnet-dataset/1"
_LIM = PlausibilityLimits()
#: per-sample plausible magnitude of stored arrays (the log readers' limits): name -> (limit, unit)
PLAUSIBLE: dict[str, tuple[float, str]] = {"Acc": (_LIM.acc_mps2, "m/s2"), "Gyr": (_LIM.gyr_rads, "rad/s"),
                                           "Mag": (_LIM.mag_uT, "uT"), "target": (_LIM.acc_mps2, "m/s2")}


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class Dataset:
    """Read-only view of a dataset file; holds only its path and metadata (picklable).

    Use :meth:`open`; :meth:`arrays` gives network inputs, targets and scenario ids.
    """

    def __init__(self, path: str | Path, attrs: dict[str, Any], names: list[str], kinds: dict[str, str],
                 lengths: dict[str, int], splits: dict[str, list[str]], tokens: list[str]):
        self.path = Path(path)
        self.attrs = attrs
        self.names = names
        self.kinds = kinds
        self.lengths = lengths
        self.splits = splits
        self.tokens = tokens

    @classmethod
    def open(cls, path: str | Path) -> Dataset:
        """Open and validate ``path``; raises DataError naming the file on any inconsistency."""
        p = Path(path)
        with h5_open(p, "dataset file") as f:
            fmt = f.attrs.get("format")
            if fmt != FORMAT:
                raise DataError(f"not a margnet dataset (format {fmt!r}, expected {FORMAT!r})", p)
            for grp in ("scenarios", "splits"):
                if grp not in f:
                    raise DataError(f"missing group '/{grp}'", p)
            try:
                attrs = {k: (get_json_attr(f, k) if k in ("config", "columns") else _plain(v))
                         for k, v in f.attrs.items()}
            except json.JSONDecodeError as e:
                raise DataError(f"attribute 'config' or 'columns' is not valid JSON ({e.msg})", p) from None
            rate = attrs.get("rate_hz")
            if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (np.isfinite(rate) and rate > 0):
                raise DataError(f"attribute 'rate_hz' is missing or not a positive rate ({rate!r})", p)
            names = list(f["scenarios"])
            kinds, lengths, tok_sets = {}, {}, []
            for name in names:
                g = f["scenarios"][name]
                kinds[name] = str(g.attrs.get("kind", ""))
                if "t_s" not in g or "target" not in g:
                    raise DataError(f"scenario {name!r} lacks t_s or target", p)
                lengths[name] = int(g["t_s"].shape[0])
                tok_sets.append({t for t in ch.TOKENS if t in g})
            splits = {}
            seen: dict[str, str] = {}
            for s in SPLITS:
                if s not in f["splits"]:
                    raise DataError(f"missing split '/splits/{s}'", p)
                lst = [x.decode() if isinstance(x, bytes) else str(x) for x in f["splits"][s][()]]
                for x in lst:
                    if x not in lengths:
                        raise DataError(f"split {s!r} names unknown scenario {x!r}", p)
                    if x in seen:
                        raise DataError(f"scenario {x!r} is in both {seen[x]!r} and {s!r} splits", p)
                    seen[x] = s
                splits[s] = lst
        common = set.intersection(*tok_sets) if tok_sets else set()
        tokens = [t for t in ch.TOKENS if t in common]
        return cls(p, attrs, names, kinds, lengths, splits, tokens)

    # metadata -------------------------------------------------------------------------
    @property
    def rate_hz(self) -> float:
        """NN sampling rate (Hz)."""
        return float(self.attrs["rate_hz"])

    @property
    def decimation(self) -> int:
        """Integer decimation of the source database (0 for a polyphase-resampled dataset, e.g. BROAD)."""
        return int(self.attrs.get("decimation", 0))

    @property
    def config(self) -> dict[str, Any]:
        return dict(self.attrs.get("config") or {})

    @property
    def seed(self) -> int:
        return int(self.attrs.get("seed", 0))

    def split_names(self, split: str | Sequence[str]) -> list[str]:
        """Scenario names of a split (``train``, ``validation``, ``test``, ``all``) or a list of names."""
        if isinstance(split, str):
            if split == "all":
                return [x for s in SPLITS for x in self.splits[s]]
            if split not in self.splits:
                raise ConfigError(f"unknown split {split!r} (valid: {', '.join(SPLITS)}, all)")
            return list(self.splits[split])
        names = list(split)
        for x in names:
            if x not in self.lengths:
                raise DataError(f"no scenario {x!r} in the dataset", self.path)
        return names

    def n_samples(self, split: str | Sequence[str] = "all") -> int:
        """Number of NN-rate samples in a split."""
        return int(sum(self.lengths[x] for x in self.split_names(split)))

    # data -----------------------------------------------------------------------------
    def scenario(self, name: str) -> dict[str, np.ndarray]:
        """Every stored array of one scenario (tokens, ``t_s``, ``target``, ``pos_m``, ...)."""
        if name not in self.lengths:
            raise DataError(f"no scenario {name!r} in the dataset", self.path)
        with h5_open(self.path, "dataset file") as f:
            g = f["scenarios"][name]
            return {k: g[k][()] for k in g}

    def arrays(self, spec: str, split: str | Sequence[str] = "train") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Network inputs, targets and scenario ids of a split.

        Returns
        -------
        X : (N, dim(spec)) columns of ``channels.columns(spec)``.
        Y : (N, 3) true external acceleration, world ENU (m/s^2).
        seg : (N,) int, position of the sample's scenario in ``split_names(split)``;
            samples are in time order inside a scenario, scenarios in split order.
        """
        sel = ch.selection(spec)
        missing = [t for t, _ in sel if t not in self.tokens]
        if missing:
            raise DataError(f"dataset lacks channel {missing[0]!r} (has {' '.join(self.tokens)})", self.path)
        names = self.split_names(split)
        n = sum(self.lengths[x] for x in names)
        d = sum(len(k) for _, k in sel)
        X = np.empty((n, d))
        Y = np.empty((n, 3))
        seg = np.empty(n, dtype=np.int64)
        with h5_open(self.path, "dataset file") as f:
            row = 0
            for i, name in enumerate(names):
                g = f["scenarios"][name]
                m = self.lengths[name]
                col = 0
                for tok, keep in sel:
                    X[row:row + m, col:col + len(keep)] = self._block(g, tok, name, m)[:, keep]
                    col += len(keep)
                Y[row:row + m] = self._block(g, "target", name, m, cols=3)
                seg[row:row + m] = i
                row += m
        return X, Y, seg

    def _block(self, g, key: str, name: str, m: int, cols: int | None = None) -> np.ndarray:
        """``g[key]`` of scenario ``name`` checked: ``m`` rows (``cols`` columns), finite, plausible (PLAUSIBLE)."""
        a = g[key][()]
        if a.ndim != 2 or a.shape[0] != m or (cols is not None and a.shape[1] != cols):
            want = f"({m}, {cols})" if cols is not None else f"({m}, ...) like t_s"
            raise DataError(f"scenario {name!r}: {key} has shape {a.shape}, expected {want}", self.path)
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.argwhere(bad)[0][0])
            raise DataError(f"scenario {name!r}: {key} holds {int(bad.sum())} non-finite values (first at sample {i})",
                            self.path)
        if key in PLAUSIBLE:
            lim, unit = PLAUSIBLE[key]
            over = np.abs(a) > lim
            if over.any():
                i, j = (int(x) for x in np.argwhere(over)[0])
                k = int(over.any(axis=1).sum())
                raise DataError(f"scenario {name!r}: {key}[{i}, {j}] = {a[i, j]:.4g} {unit} is outside the plausible "
                                f"range ±{lim:.4g} {unit} (the log readers' limit); {k} such "
                                f"sample{'s' if k != 1 else ''}: a damaged dataset", self.path)
        return a

    def table(self, spec: str, split: str | Sequence[str] = "train") -> ChannelTable:
        """:meth:`arrays` as a :class:`~margnet.core.records.ChannelTable` (columns, units, rate, provenance)."""
        from margnet.dataset.table import channel_table  # lazy: table imports file_sha256 from here (cycle)

        return channel_table(self, spec, split)

    def provenance(self) -> DatasetSource:
        """:class:`~margnet.core.records.DatasetSource` of this file (path, sha256, rate, config, samples)."""
        from margnet.dataset.table import dataset_source  # lazy: table imports file_sha256 from here (cycle)

        return dataset_source(self)

    def __repr__(self) -> str:
        sizes = ", ".join(f"{s}={self.n_samples(s)}" for s in SPLITS)
        return f"Dataset({str(self.path)!r}, {self.rate_hz:g} Hz, {len(self.names)} scenarios, {sizes})"


def _plain(v):
    """An HDF5 attribute value as a plain Python value (bytes -> str, numpy scalar -> item)."""
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def describe(ds: Dataset) -> dict[str, Any]:
    """Summary of a dataset (``margnet dataset info``); provenance a file lacks is None."""
    total = ds.n_samples("all")
    return {
        "path": str(ds.path), "rate_hz": ds.rate_hz, "decimation": ds.attrs.get("decimation"),
        "source_db": ds.attrs.get("source_db"), "source_db_sha256": ds.attrs.get("source_db_sha256"),
        "seed": ds.attrs.get("seed"), "code_version": ds.attrs.get("code_version"),
        "group_delay_s": ds.attrs.get("group_delay_s"), "channels": ds.tokens,
        "scenarios": {s: len(ds.splits[s]) for s in SPLITS},
        "samples": {s: ds.n_samples(s) for s in SPLITS},
        "fractions": {s: (ds.n_samples(s) / total if total else 0.0) for s in SPLITS},
        "config": json.loads(json.dumps(ds.config)),
    }
