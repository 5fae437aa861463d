"""``margnet dataset from-logs``: real flights with ground truth -> a margnet dataset file.

Per flight (:mod:`margnet.real.flights`): the channels at the NN rate over the whole record (so
the filters have converged where the truth begins), the truth acceleration as the ``target``,
``pos_m``, ``vel_mps``, ``quat_wxyz`` / ``ANGq`` / ``ANGe``; then the flight is cropped to where
its truth is valid (:attr:`margnet.real.gnss.FlightTruth.valid`: inside the truth's span less the
smoothing spline's end margins, outside gaps), a run shorter than ``min_segment_s`` dropped, so
no sample without a trustworthy truth is ever a target. One valid run is one scenario named
after the flight (several: ``<flight>#<k>``).

Splits are leave-flights-out: every scenario of a flight is in the same split, named
(``test_flights``, ``validation_flights``) or drawn, seeded, by
:func:`margnet.dataset.assign_splits` over whole flights with ``dataset.split``'s fractions.

The file is ``margnet-dataset/1`` (``Dataset.open``, ``margnet train``, ``margnet evaluate`` read
it unchanged), with root attributes as a simulated dataset (``decimation`` 0 for a polyphase rate
change) and the provenance: ``flightset_config``, ``flight_splits`` (also as ``trial_splits``, what
``validate ... --unseen`` reads), ``flights`` (JSON per flight: source files and their SHA-256,
clock offset and its correlation, IMU / truth repairs, smoothing, rate preparation, crop), and
``source_db_sha256`` over the source files. Same inputs + seed give the same bytes.

A BROAD folder as the only source is built by :func:`margnet.real.broadset.build_broad_dataset`
(the same file ``margnet validate broad-dataset`` writes).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import ConfigError, DataError
from margnet.core.provenance import code_version
from margnet.dataset import FORMAT, SPLITS, assign_splits
from margnet.dataset.splits import write_splits
from margnet.features import channels as ch
from margnet.features.imuf import group_delay_s
from margnet.io.h5 import h5_create, put, put_json_attr
from margnet.real.broadset import BroadDatasetConfig, build_broad_dataset, segments
from margnet.real.flights import (
    FlightsConfig,
    discover,
    files_provenance,
    flight_channels,
    hash_files,
    read_source,
    select,
    source_files,
    truth_provenance,
)
from margnet.real.optical import OpticalConfig

_EXTRA_UNITS = {"t_s": "s", "target": "m/s2", "pos_m": "m", "vel_mps": "m/s", "quat_wxyz": "1"}


@dataclass
class FlightsetConfig(FlightsConfig):
    """A dataset from real flights (TOML: top level or a ``[flights]`` table).

    Inherits ``dataset`` (NN-rate channels, default all six filters, split fractions), ``gnss``
    (truth from positions) and ``flights`` (subset). ``test_flights`` / ``validation_flights``
    name the held-out flights (empty: a seeded split of whole flights); ``optical``: the BROAD
    truth settings (a BROAD source).
    """

    test_flights: list[str] = field(default_factory=list)
    validation_flights: list[str] = field(default_factory=list)
    min_segment_s: float = 2.0
    optical: OpticalConfig = field(default_factory=OpticalConfig)

    def __post_init__(self):
        if not (np.isfinite(self.min_segment_s) and self.min_segment_s >= 0):
            raise ValueError("min_segment_s must be >= 0")
        both = set(self.test_flights) & set(self.validation_flights)
        if both:
            raise ValueError(f"flight {sorted(both)[0]!r} is in both test_flights and validation_flights")


def _splits(names: list[str], lengths: list[int], flights, cfg: FlightsetConfig, seed: int) -> dict[str, list[str]]:
    if cfg.test_flights or cfg.validation_flights:
        test = [f.name for f in select(flights, cfg.test_flights, "test_flights")] if cfg.test_flights else []
        val = [f.name for f in select(flights, cfg.validation_flights, "validation_flights")] \
            if cfg.validation_flights else []
        out = {"train": [n for n in names if n not in test and n not in val], "validation": val, "test": test}
        for s in SPLITS:
            if not out[s]:
                raise ConfigError(f"the {s} split holds no flight (name test_flights and validation_flights, "
                                  f"leaving flights to train on)")
        return out
    if len(names) < 3:
        raise ConfigError(f"need at least 3 flights for train / validation / test splits, got {len(names)} "
                          f"(or name test_flights and validation_flights)")
    return assign_splits(names, lengths, cfg.dataset.split, seed)


def build_flight_dataset(sources, out_path, cfg: FlightsetConfig | None = None, seed: int = 0, mapping=None,
                         on_flight: Callable[[int, int, str], None] | None = None) -> dict[str, Any]:
    """Write a ``margnet-dataset/1`` file from real flights with truth; returns a summary.

    Parameters
    ----------
    sources : paths: folders of flights (quadrotor layout), logs with truth or folders of them,
        or one BROAD folder
    out_path : dataset file (written atomically)
    cfg : FlightsetConfig
    seed : seed of the flight split
    mapping : mapping file (TOML/JSON) of the logs' columns and their ``[truth]`` table, optional
    on_flight : ``f(i, n, name)`` after each flight (progress)

    Returns
    -------
    dict
        ``out``, ``sources``, ``rate_hz``, ``flights`` (per split), ``samples``, ``fractions``,
        ``per_flight`` (provenance), ``wall_s``.
    """
    cfg = cfg or FlightsetConfig()
    t0 = time.perf_counter()
    found = discover(sources, mapping)
    broad = [f for f in found if f.kind == "broad"]
    if broad:
        if len(found) > 1:
            raise ConfigError(f"{broad[0].path}: a BROAD folder is built on its own (one source), not mixed "
                              f"with other flights")
        bcfg = BroadDatasetConfig(dataset=cfg.dataset, optical=cfg.optical, trials=cfg.flights,
                                  test_trials=cfg.test_flights, validation_trials=cfg.validation_flights,
                                  min_segment_s=cfg.min_segment_s)
        s = build_broad_dataset(broad[0].path, out_path, bcfg, seed, on_trial=on_flight)
        return {**s, "sources": [str(broad[0].path)], "flights": s["trials"], "kind": "broad"}
    flights = select(found, cfg.flights)
    names, lengths, seg_names, per, files = [], [], {}, {}, []
    rates, descs = [], []
    with h5_create(out_path) as fh:
        root = fh.create_group("scenarios")
        for i, src in enumerate(flights):
            marg, ft = read_source(src, cfg, mapping)
            arrs, info = flight_channels(marg, ft, cfg.dataset, path=src.path, where=f"flight {src.name!r}")
            rate = info["rate_hz"]
            runs = segments(arrs["valid"], int(np.ceil(cfg.min_segment_s * rate)))
            if not runs:
                raise DataError(f"no valid truth segment of {cfg.min_segment_s:g} s or more", src.path)
            fprov = files_provenance(source_files(src))
            files += fprov
            seg_names[src.name] = []
            for k, (a, b) in enumerate(runs):
                sname = src.name if len(runs) == 1 else f"{src.name}#{k}"
                g = root.create_group(sname)
                g.attrs["kind"] = src.kind
                g.attrs["flight"] = src.name
                g.attrs["n"] = int(b - a)
                g.attrs["offset_s"] = float(ft.offset_s)
                for key in sorted(arrs):
                    if key == "valid":
                        continue
                    put(g, key, arrs[key][a:b], unit=ch.UNITS.get(key, _EXTRA_UNITS.get(key)))
                seg_names[src.name].append(sname)
            kept = sum(b - a for a, b in runs)
            names.append(src.name)
            lengths.append(kept)
            rates.append(rate)
            descs.append(info["resample"])
            t = arrs["t_s"]
            per[src.name] = {**truth_provenance(src, ft), "files": fprov, "prepare": info["prepare"],
                             "resample": info["resample"], "samples_total": int(t.shape[0]), "samples": int(kept),
                             "segments": [[float(t[a]), float(t[b - 1])] for a, b in runs],
                             "has_mag": marg.mag_uT is not None, "has_baro": marg.baro_m is not None}
            if on_flight is not None:
                on_flight(i + 1, len(flights), src.name)
        if len(set(rates)) > 1:
            raise DataError(f"flights give different NN rates ({sorted(set(rates))})")
        splits = _splits(names, lengths, flights, cfg, seed)
        for s in SPLITS:
            for n in splits[s]:
                per[n]["split"] = s
        integer = all(d["method"].startswith("decimate") for d in descs)
        fh.attrs["format"] = FORMAT
        put_json_attr(fh, "config", to_dict(cfg.dataset))
        put_json_attr(fh, "flightset_config", to_dict(cfg))
        fh.attrs["seed"] = int(seed)
        fh.attrs["code_version"] = code_version()
        fh.attrs["source_db"] = ";".join(str(Path(p)) for p in sources)
        fh.attrs["source_db_sha256"] = hash_files(files)
        fh.attrs["rate_hz"] = float(rates[0])
        fh.attrs["decimation"] = int(descs[0]["factor"]) if integer and len({d["factor"] for d in descs}) == 1 else 0
        fh.attrs["raw_rate_hz"] = float(np.median([d["raw_rate_hz"] for d in descs]))
        fh.attrs["group_delay_s"] = (group_delay_s(int(descs[0]["factor"]), descs[0]["raw_rate_hz"],
                                                   cfg.dataset.antialias, cfg.dataset.butter_order,
                                                   cfg.dataset.butter_cutoff) if fh.attrs["decimation"] else 0.0)
        put_json_attr(fh, "resample", descs[0])
        stored = {t for t in ch.TOKENS if all(t in root[n] for n in root)}
        put_json_attr(fh, "columns", ch.columns_attr(stored))
        put_json_attr(fh, "flight_splits", splits)
        put_json_attr(fh, "trial_splits", splits)
        put_json_attr(fh, "flights", per)
        samples = {s: int(sum(per[n]["samples"] for n in splits[s])) for s in SPLITS}
        write_splits(fh, {s: [x for n in splits[s] for x in seg_names[n]] for s in SPLITS}, samples)
    total = sum(samples.values())
    return {"out": str(out_path), "sources": [str(p) for p in sources], "kind": "flights", "rate_hz": rates[0],
            "flights": splits, "samples": samples, "fractions": {s: samples[s] / total for s in SPLITS},
            "per_flight": per, "wall_s": time.perf_counter() - t0}
