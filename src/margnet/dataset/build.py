"""Database (1 kHz) -> dataset file: the channels of every scenario at the NN rate, and splits.

Per scenario :func:`margnet.features.compute.process_scenario` (decimation, filters, IMUf,
target); then :func:`margnet.dataset.splits.assign_splits` over whole scenarios. The file is
written atomically without timestamps: the same database, config and seed give the same bytes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from margnet.core.config import to_dict
from margnet.core.errors import ConfigError, DataError
from margnet.core.provenance import code_version
from margnet.dataset.file import FORMAT, file_sha256
from margnet.dataset.splits import SPLITS, SplitConfig, assign_splits, write_splits
from margnet.features import channels as ch
from margnet.features.compute import ChannelConfig, process_scenario
from margnet.features.imuf import group_delay_s
from margnet.io.database import open_database
from margnet.io.h5 import h5_create, put, put_json_attr

#: Units of the stored arrays that are not channel tokens.
_EXTRA_UNITS = {"t_s": "s", "target": "m/s2", "pos_m": "m", "vel_mps": "m/s", "quat_wxyz": "1"}


@dataclass
class DatasetConfig(ChannelConfig):
    """How a dataset is built from a database: the channel settings plus the splits.

    The inherited fields (:class:`margnet.features.compute.ChannelConfig`: ``rate_hz``,
    ``decimation``, ``antialias``, ``butter_order``, ``butter_cutoff``, ``imuf_window``,
    ``filters``, ``filter_config``) come first, so the stored config keeps its key order.

    Attributes
    ----------
    split : SplitConfig
        Fractions of samples per split (``[split]``).
    scenarios : list of str
        Subset of the database's scenarios; empty = all.
    """

    split: SplitConfig = field(default_factory=SplitConfig)
    scenarios: list[str] = field(default_factory=list)  # subset of the database; empty = all


def build_dataset(db_path: str | Path, out_path: str | Path, cfg: DatasetConfig | None = None, seed: int = 0,
                  on_scenario: Callable[[int, int, str], None] | None = None) -> dict[str, Any]:
    """Build the dataset file ``out_path`` from the database ``db_path``; returns a summary.

    Parameters
    ----------
    db_path : str or Path
        Database written by :func:`margnet.io.database.write_database` (1 kHz).
    out_path : str or Path
        Dataset file (written atomically; same inputs + seed give the same bytes).
    cfg : DatasetConfig, optional
        Build settings; default 100 Hz, block mean, EKF / GRD / VQF, 70 / 15 / 15 %.
    seed : int
        Seed of the scenario order for the splits.
    on_scenario : callable, optional
        Called as ``on_scenario(i, n, name)`` after each scenario (progress bars).

    Returns
    -------
    dict
        ``out``, ``source_db``, ``rate_hz`` (Hz), ``decimation``, ``scenarios`` and ``samples``
        (per split), ``fractions`` (per split) and ``wall_s`` (s).

    Raises
    ------
    ConfigError
        A rate the database's rate does not divide, or ``cfg.scenarios`` naming a missing scenario.
    DataError
        An empty database or a bad scenario (see :func:`margnet.features.compute.process_scenario`).
    """
    cfg = cfg or DatasetConfig()
    t0 = time.perf_counter()
    db_path = Path(db_path)
    with open_database(db_path) as db:
        raw_rate = float(db.attrs.get("rate_hz", 1000.0))
        factor = cfg.factor(raw_rate)
        names = list(db.names)
        if cfg.scenarios:
            missing = [s for s in cfg.scenarios if s not in names]
            if missing:
                raise ConfigError(f"config.scenarios: {missing[0]!r} is not in the database {db_path}")
            names = [s for s in names if s in set(cfg.scenarios)]
        if not names:
            raise DataError("database holds no scenarios", db_path)
        sha = file_sha256(db_path)
        rate = raw_rate / factor
        with h5_create(out_path) as f:
            f.attrs["format"] = FORMAT
            put_json_attr(f, "config", to_dict(cfg))  # every setting, filter defaults included
            f.attrs["seed"] = int(seed)
            f.attrs["code_version"] = code_version()
            f.attrs["source_db"] = str(db_path)
            f.attrs["source_db_sha256"] = sha
            f.attrs["rate_hz"] = rate
            f.attrs["decimation"] = int(factor)
            f.attrs["raw_rate_hz"] = raw_rate
            f.attrs["group_delay_s"] = group_delay_s(factor, raw_rate, cfg.antialias, cfg.butter_order,
                                                     cfg.butter_cutoff)
            put_json_attr(f, "columns", ch.columns_attr(f + x for f in cfg.filters for x in "eqa"))
            root = f.create_group("scenarios")
            lengths = []
            for i, name in enumerate(names):
                scn = db.load(name)
                arrs = process_scenario(scn, factor, cfg, raw_rate, db_path)
                g = root.create_group(name)
                g.attrs["kind"] = str(scn.kind)
                g.attrs["n"] = int(arrs["t_s"].shape[0])
                for k in sorted(arrs):
                    put(g, k, arrs[k], unit=ch.UNITS.get(k, _EXTRA_UNITS.get(k)))
                lengths.append(arrs["t_s"].shape[0])
                if on_scenario is not None:
                    on_scenario(i + 1, len(names), name)
            splits = assign_splits(names, lengths, cfg.split, seed)
            n_of = dict(zip(names, lengths, strict=True))
            samples = {s: int(sum(n_of[x] for x in splits[s])) for s in SPLITS}
            total = sum(samples.values())
            write_splits(f, splits, samples)
    return {
        "out": str(out_path), "source_db": str(db_path), "rate_hz": rate, "decimation": int(factor),
        "scenarios": {s: len(splits[s]) for s in SPLITS}, "samples": samples,
        "fractions": {s: samples[s] / total for s in SPLITS}, "wall_s": time.perf_counter() - t0,
    }
