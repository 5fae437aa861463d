"""One entry point for real logs: pick the reader by extension and content.

=========================  =====================================================
``.bbl`` / ``.bfl`` (or     Betaflight binary blackbox, via orangebox (every log of
content ``H Product:...``)  the file)
``.csv`` with               blackbox_decode CSV (+ ``.headers.csv`` beside it)
``loopIteration, time``
``.mat``, or HDF5 with      BROAD trial (:mod:`margnet.io.broad`)
``imu_acc``
other ``.csv`` / HDF5       generic reader with the mapping (or its defaults)
=========================  =====================================================

A mapping file (TOML/JSON) holds the :class:`~margnet.io.generic.LogMapping` keys at top
level and, optionally, a ``[betaflight]`` table of
:class:`~margnet.io.betaflight.BetaflightConfig` keys and a ``[limits]`` table of
:class:`~margnet.io.limits.PlausibilityLimits` (per-sample limits and spike mode, used for
every kind of log), and a ``[truth]`` table of :class:`~margnet.io.truth.TruthMapping` keys (where a
log keeps its ground truth, :mod:`margnet.io.truth`; read by :func:`load_truth_mapping`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from margnet.core.config import from_dict, read_config_file
from margnet.core.errors import ConfigError, DataError
from margnet.core.records import MargRecord
from margnet.io.betaflight import LOG_START, BetaflightConfig, is_blackbox_csv, read_betaflight_bbl, read_betaflight_csv
from margnet.io.broad import read_broad
from margnet.io.generic import LogMapping, axes_matrix, read_generic, unit_factor
from margnet.io.h5 import h5_open
from margnet.io.limits import PlausibilityLimits, resolve_limits
from margnet.io.truth import TruthMapping

_H5 = (".h5", ".hdf5", ".hdf")


def load_mapping(path) -> tuple[LogMapping, BetaflightConfig]:
    """Read a mapping file: generic keys at top level, Betaflight options under ``[betaflight]``.

    The axes specs and the units are checked here, so a bad one names the mapping file (not the log).
    """
    p = Path(path)
    data = read_config_file(p, "mapping file")
    bf = data.pop("betaflight", {})
    data.pop("truth", None)  # ground truth of the log: load_truth_mapping
    try:
        lm, bc = from_dict(LogMapping, data, "mapping"), from_dict(BetaflightConfig, bf, "mapping.betaflight")
        specs = [("axes", lm.axes), ("betaflight.axes", bc.axes)]
        specs += [(f"{ch}.axes", getattr(lm, ch).axes) for ch in ("acc", "gyr", "mag") if getattr(lm, ch).axes]
        for where, axes in specs:
            axes_matrix(axes, where)
        for chan in ("time", "acc", "gyr", "mag", "baro"):
            unit = getattr(lm, chan).unit
            if unit:
                unit_factor(chan, unit, f"{chan}.unit")
    except (ConfigError, DataError) as e:
        raise ConfigError(str(e), p) from None
    return lm, bc


def load_truth_mapping(path) -> TruthMapping:
    """The ``[truth]`` table of a mapping file (:class:`margnet.io.truth.TruthMapping`; defaults without one)."""
    p = Path(path)
    data = read_config_file(p, "mapping file").get("truth", {})
    try:
        return from_dict(TruthMapping, data, "mapping.truth")
    except ConfigError as e:
        raise ConfigError(str(e), p) from None


def log_kind(path) -> str:
    """``"betaflight-bbl"``, ``"betaflight-csv"``, ``"broad"``, ``"generic-csv"`` or ``"generic-hdf5"``."""
    p = Path(path)
    if not p.is_file():
        raise DataError("log file not found", p)
    suf = p.suffix.lower()
    try:
        with open(p, "rb") as fh:
            head = fh.read(4096)
    except OSError as e:
        raise DataError(f"cannot read log ({e.strerror})", p) from None
    if suf in (".bbl", ".bfl") or head.startswith(LOG_START):
        return "betaflight-bbl"
    if suf == ".mat":
        return "broad"
    if suf in _H5 or head.startswith(b"\x89HDF"):
        with h5_open(p, "log file") as f:
            return "broad" if "imu_acc" in f or "imu_acc" in f.attrs else "generic-hdf5"
    first = head.split(b"\n", 1)[0].decode("utf-8", "replace").lstrip("\ufeff")
    return "betaflight-csv" if is_blackbox_csv(first) else "generic-csv"


def read_logs(path, mapping=None, required: tuple[str, ...] = ("acc", "gyr"), on_progress=None, *,
              limits: PlausibilityLimits | None = None, spikes: str | None = None) -> list[MargRecord]:
    """Every log in a file as SI / body-FLU records (several for a multi-log ``.bbl``).

    Parameters
    ----------
    mapping : path-like, LogMapping, BetaflightConfig or (LogMapping, BetaflightConfig), optional
        Column/unit mapping for generic logs, scale overrides for Betaflight logs.
    required : tuple of str
        Channels a caller needs (e.g. ``("acc", "gyr", "mag")``); a missing one raises DataError.
    on_progress : callable, optional
        ``f(fraction)`` while a binary blackbox log decodes (the slow case).
    limits : PlausibilityLimits, optional
        Per-sample plausibility limits for every log kind (default: the mapping's ``[limits]``).
    spikes : {"error", "mask"}, optional
        Overrides ``limits.spikes``: ``"mask"`` replaces isolated out-of-range samples by
        linear interpolation and counts them in ``record.meta["plausibility"]``.
    """
    lm, bf = _resolve(mapping)
    lim = resolve_limits(limits if limits is not None else lm.limits, spikes)
    p = Path(path)
    kind = log_kind(p)
    if kind == "betaflight-bbl":
        recs = read_betaflight_bbl(p, bf, on_progress=on_progress, limits=lim)
    elif kind == "betaflight-csv":
        recs = [read_betaflight_csv(p, bf, limits=lim)]
    elif kind == "broad":
        recs = [read_broad(p, limits=lim).marg]
    else:
        if kind == "generic-hdf5" and lm.format == "auto":
            lm = dataclasses.replace(lm, format="hdf5")
        return [read_generic(p, lm, required, limits=lim)]
    for r in recs:
        for ch, attr in (("mag", "mag_uT"), ("baro", "baro_m")):
            if ch in required and getattr(r, attr) is None:
                what = "magnetometer" if ch == "mag" else "barometer"
                raise DataError(f"missing channel {ch!r}: the log has no {what}", r.source or p)
    return recs


def read_log(path, mapping=None, index: int = 1, required: tuple[str, ...] = ("acc", "gyr"), *,
             limits: PlausibilityLimits | None = None, spikes: str | None = None) -> MargRecord:
    """One log of a file (``index`` is 1-based among the usable logs); see :func:`read_logs`."""
    recs = read_logs(path, mapping, required, limits=limits, spikes=spikes)
    if not 1 <= index <= len(recs):
        raise DataError(f"log index {index} out of range (the file holds {len(recs)} usable logs)", path)
    return recs[index - 1]


def _resolve(mapping) -> tuple[LogMapping, BetaflightConfig]:
    if mapping is None:
        return LogMapping(), BetaflightConfig()
    if isinstance(mapping, LogMapping):
        return mapping, BetaflightConfig()
    if isinstance(mapping, BetaflightConfig):
        return LogMapping(), mapping
    if isinstance(mapping, tuple):
        return mapping
    if isinstance(mapping, PlausibilityLimits):
        return dataclasses.replace(LogMapping(), limits=mapping), BetaflightConfig()
    return load_mapping(mapping)
