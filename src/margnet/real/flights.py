"""Real flights with ground truth: where they are, and their channels and truth at the NN rate.

A *source* (``margnet dataset from-logs SOURCE...``, ``margnet validate flights DIR``) is

* a folder of flights in the layout of ``../shared/data/quadrotor/horizontal`` (``path_*/IMU_1.csv``
  + ``GT.csv``), or one such flight folder: :func:`margnet.io.quadrotor.read_flight`, truth by
  :func:`margnet.real.gnss.flight_truth` (clock offset from the attitude correlation, smoothing spline);
* a log with truth (the generic HDF5 / CSV contract plus ``gt_p``, ``gt_q`` [, ``gt_v``,
  ``gt_acc``, ``gt_ts``], :mod:`margnet.io.truth`; other layouts through the mapping file's tables),
  or a folder of them: :func:`margnet.real.gnss.log_flight_truth`;
* a BROAD folder (optical truth; :mod:`margnet.real.broadset` builds its datasets).

:func:`flight_channels` turns one flight into NN-rate arrays the way a dataset holds them: the
record on a uniform grid (a median rate with no small-fraction ratio to the NN rate, such as the
quadrotor IMU's 120.0048 Hz, is interpolated to the nearest whole Hz first, the truth with it),
then :func:`margnet.features.compute.record_channels` (rate change, filters at the NN rate, IMUf,
truth), with the 6-axis filters' heading set to the truth's at the first sample where the truth
is valid (the initial state), and ``valid``: the truth is valid at the NN-rate instant.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from margnet.core.errors import ConfigError, DataError
from margnet.core.records import MargRecord
from margnet.dataset import DatasetConfig, file_sha256
from margnet.features.compute import ALL_FILTERS, record_channels, resampler
from margnet.filters import run_filter
from margnet.io.generic import LogMapping
from margnet.io.logs import load_mapping, load_truth_mapping, log_kind, read_log
from margnet.io.quadrotor import GT_FILE, IMU_FILE, is_flight_dir, list_flights, read_flight
from margnet.io.truth import TruthMapping, has_truth, read_log_truth
from margnet.real.gnss import FlightTruth, GnssConfig, flight_truth, interp_quats, log_flight_truth
from margnet.trajectories.rough import uniform

_LOG_SUFFIXES = (".h5", ".hdf5", ".hdf", ".csv", ".txt")


def _default_dataset() -> DatasetConfig:
    return DatasetConfig(filters=list(ALL_FILTERS))


@dataclass
class FlightsConfig:
    """How flights with truth become NN-rate data.

    Attributes
    ----------
    dataset : DatasetConfig
        NN rate, anti-alias, IMUf window, filters (default: all six; the 9-axis ones only where a
        flight has a magnetometer) and, for ``dataset from-logs``, the split fractions.
    gnss : GnssConfig
        Truth from positions: smoothing spline cutoff, end margin, clock-offset search (or a fixed offset).
    flights : list of str
        Subset of the flights by name (``path_03``) or number (``3``, ``03``); empty = all.
    """

    dataset: DatasetConfig = field(default_factory=_default_dataset)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    flights: list[str] = field(default_factory=list)


@dataclass
class FlightSource:
    """One flight (``kind`` ``"quadrotor"`` or ``"log"``) or one BROAD folder (``"broad"``)."""

    name: str
    kind: str
    path: Path


def _log_files(d: Path, tm: TruthMapping, delimiter: str) -> list[Path]:
    return sorted(f for f in d.iterdir() if f.is_file() and f.suffix.lower() in _LOG_SUFFIXES
                  and not f.name.startswith(".") and has_truth(f, tm, delimiter))


def _is_broad_dir(d: Path) -> bool:
    files = [f for f in d.iterdir() if f.is_file() and f.suffix.lower() in (".mat", ".hdf5", ".h5")
             and not f.name.startswith(("reference_", "results_", "."))]
    return bool(files) and all(log_kind(f) == "broad" for f in files)


def discover(sources, mapping=None) -> list[FlightSource]:
    """The flights of ``sources`` (paths), in order; names unique (a repeated one gets its parent folder's name).

    Raises
    ------
    DataError
        A path that is none of the layouts (the message says what was looked for).
    """
    tm = load_truth_mapping(mapping) if mapping else TruthMapping()
    delim = load_mapping(mapping)[0].delimiter if mapping else ","
    out: list[FlightSource] = []
    for src in sources:
        p = Path(src)
        if not p.exists():
            raise DataError("source not found", p)
        if p.is_file():
            if log_kind(p) == "broad":
                raise DataError("a single BROAD trial: give its folder as the source", p)
            if not has_truth(p, tm, delim):
                raise DataError("log has no truth (datasets gt_p + gt_q, columns gt_p_x.. gt_q_w.., or a "
                                "[truth] table in the mapping file)", p)
            out.append(FlightSource(p.stem, "log", p))
        elif is_flight_dir(p) or any(is_flight_dir(c) for c in p.iterdir()):
            out += [FlightSource(f.name, "quadrotor", f) for f in list_flights(p)]
        elif _is_broad_dir(p):
            out.append(FlightSource(p.name, "broad", p))
        else:
            logs = _log_files(p, tm, delim)
            if not logs:
                raise DataError(f"no flights inside: neither flight folders ({IMU_FILE} + {GT_FILE}), BROAD "
                                f"trials, nor logs with truth (gt_p, gt_q)", p)
            out += [FlightSource(f.stem, "log", f) for f in logs]
    seen: dict[str, int] = {}
    for s in out:
        seen[s.name] = seen.get(s.name, 0) + 1
    for s in out:
        if seen[s.name] > 1:
            s.name = f"{s.path.parent.name}_{s.name}"
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise DataError(f"two flights are both named {dup!r}; give their folders separately")
    return out


def select(flights: list[FlightSource], wanted: list[str], where: str = "flights") -> list[FlightSource]:
    """The flights named in ``wanted`` (exact name, or the number it ends in: ``3`` for ``path_03``), in order."""
    if not wanted:
        return list(flights)
    keep = []
    for w in wanted:
        hit = [f for f in flights if f.name == w or _number(f.name) == _number(w) is not None]
        if not hit:
            raise ConfigError(f"{where}: no flight {w!r} (have {', '.join(f.name for f in flights)})")
        keep += [f for f in hit if f not in keep]
    return [f for f in flights if f in keep]


def _number(name: str) -> int | None:
    m = re.search(r"(\d+)$", name)
    return int(m.group(1)) if m else None


def source_files(src: FlightSource) -> list[Path]:
    """The files a flight was read from (hashed into the dataset's provenance)."""
    if src.kind == "quadrotor":
        return [src.path / IMU_FILE, src.path / GT_FILE]
    return [src.path]


def files_provenance(files: list[Path]) -> list[dict[str, str]]:
    return [{"path": str(f), "sha256": file_sha256(f)} for f in files]


def hash_files(entries: list[dict[str, str]]) -> str:
    """SHA-256 over ``name \\0 sha256`` of every source file (the dataset's ``source_db_sha256``)."""
    h = hashlib.sha256()
    for e in entries:
        h.update(Path(e["path"]).name.encode() + b"\0" + e["sha256"].encode())
    return h.hexdigest()


def read_source(src: FlightSource, cfg: FlightsConfig | None = None, mapping=None,
                required: tuple[str, ...] = ("acc", "gyr")) -> tuple[MargRecord, FlightTruth]:
    """The IMU record and the truth at its instants of one flight (``quadrotor`` or ``log``)."""
    cfg = cfg or FlightsConfig()
    if src.kind == "quadrotor":
        marg, gt = read_flight(src.path)
        ft = flight_truth(marg, gt, cfg.gnss)
        ft.meta.update(imu_repairs=gt.meta.get("imu_repairs"), truth_repairs=gt.meta.get("truth_repairs"))
        return marg, ft
    if src.kind != "log":
        raise ConfigError(f"{src.path}: a BROAD folder is not a flight (margnet validate broad, "
                          f"margnet dataset from-logs with the folder alone)")
    maps = load_mapping(mapping) if mapping else None
    tm = load_truth_mapping(mapping) if mapping else TruthMapping()
    raw = read_log(src.path, maps, required=required)
    # a truth in the IMU's rows sits at the times as read; the record then goes on a uniform grid
    lt = read_log_truth(src.path, raw.t_s, tm, delimiter=(maps[0] if maps else LogMapping()).delimiter)
    marg = uniform(raw)
    q6 = run_filter("VQF6", marg).quat_wxyz if lt.offset_s is None and cfg.gnss.offset_s is None else None
    ft = log_flight_truth(marg, lt, cfg.gnss, q6)
    ft.meta["plausibility"] = raw.meta.get("plausibility", {})
    return marg, ft


def prepare(marg: MargRecord, ft: FlightTruth, dcfg: DatasetConfig) -> tuple[MargRecord, FlightTruth, dict]:
    """Record and truth on a uniform grid whose rate the NN rate divides or is a small fraction of."""
    info: dict[str, Any] = {"input_rate_hz": float(marg.rate_hz)}
    m = uniform(marg)
    info["uniform_resampled"] = m is not marg
    try:
        resampler(m.rate_hz, dcfg)
    except ConfigError:
        if dcfg.rate_hz is None:
            raise
        new = float(round(m.rate_hz))
        tu = m.t_s[0] + np.arange(int(np.floor((m.t_s[-1] - m.t_s[0]) * new)) + 1) / new
        m = MargRecord(t_s=tu, acc_mps2=_lin(tu, m.t_s, m.acc_mps2), gyr_rads=_lin(tu, m.t_s, m.gyr_rads),
                       mag_uT=_lin(tu, m.t_s, m.mag_uT), rate_hz=new,
                       baro_m=None if m.baro_m is None else np.interp(tu, m.t_s, m.baro_m), source=m.source,
                       meta=marg.meta)
        info["interpolated_to_hz"] = new
    if m is not marg:
        t0 = np.asarray(marg.t_s, dtype=np.float64)
        ft = FlightTruth(pos_m=_lin(m.t_s, t0, ft.pos_m), vel_mps=_lin(m.t_s, t0, ft.vel_mps),
                         acc_mps2=_lin(m.t_s, t0, ft.acc_mps2), quat_wxyz=interp_quats(t0, ft.quat_wxyz, m.t_s),
                         valid=np.interp(m.t_s, t0, ft.valid.astype(np.float64)) > 0.999, offset_s=ft.offset_s,
                         offset_r=ft.offset_r, cutoff_hz=ft.cutoff_hz, meta=ft.meta)
    info["rate_hz"] = float(m.rate_hz)
    return m, ft, info


def _lin(tu, t, a):
    if a is None:
        return None
    a = np.asarray(a, dtype=np.float64)
    return np.column_stack([np.interp(tu, t, a[:, j]) for j in range(a.shape[1])])


def flight_channels(marg: MargRecord, ft: FlightTruth, dcfg: DatasetConfig, tokens=None, path=None,
                    where: str = "flight") -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """NN-rate channels (``tokens``; None = all the record allows), truth and ``valid`` of one flight.

    Returns
    -------
    arrays : dict
        ``t_s``, the channel tokens, ``target`` / ``pos_m`` / ``vel_mps`` (ENU), ``quat_wxyz`` /
        ``ANGq`` / ``ANGe``, ``valid`` (bool: the truth is valid at the instant).
    info : dict
        ``prepare`` (rates, interpolation), ``resample`` (the rate change), ``heading_index``.
    """
    m, ft2, info = prepare(marg, ft, dcfg)
    rs = resampler(m.rate_hz, dcfg)
    t_out = rs.times(m.t_s)
    valid = np.interp(t_out, m.t_s, ft2.valid.astype(np.float64)) > 0.999
    if not valid.any():
        raise DataError(f"{where}: the truth is valid nowhere (span, end margins, gaps)", path)
    k0 = int(np.argmax(valid))
    arrs = record_channels(m, dcfg, truth=ft2, tokens=tokens, path=path, where=where, heading_index=k0)
    arrs["valid"] = valid
    rate = float(rs.rate_hz)
    if dcfg.rate_hz is not None and abs(rate / dcfg.rate_hz - 1.0) < 1e-9:
        rate = float(dcfg.rate_hz)  # 200.0000000004 Hz / 2: the NN rate asked for, not its float noise
    return arrs, {"prepare": info, "resample": rs.describe(), "heading_index": k0, "rate_hz": rate}


def truth_provenance(src: FlightSource, ft: FlightTruth) -> dict[str, Any]:
    """JSON-ready record of how a flight's truth was made (clock offset, repairs, smoothing)."""
    meta = {k: v for k, v in ft.meta.items() if v is not None}
    return {"kind": src.kind, "path": str(src.path), "offset_s": float(ft.offset_s),
            "offset_r": None if not np.isfinite(ft.offset_r) else float(ft.offset_r),
            "cutoff_hz": ft.cutoff_hz, **meta}
