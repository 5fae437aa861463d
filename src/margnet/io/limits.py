"""Per-sample physical plausibility limits of MARG logs, checked by every reader, and spike masking.

The unit checks of :func:`margnet.io.generic.check_marg` look at medians and percentiles, so a
few impossible samples (a corrupt frame, a bit flip: ``1e30`` m/s^2) pass them. Here every
sample of every channel is held against a sensor full-scale range with a margin
(:class:`PlausibilityLimits`): ``|acc|`` per axis <= 2 x 16 g, ``|gyro|`` <= 1.5 x 4000 deg/s,
``|mag|`` <= 5000 uT, barometric altitude in -1000..12000 m. Out-of-range samples are an error
(one line naming the file, the column as the file names it, the first offending sample, its
value and the limit) unless spike masking is asked for (``spikes = "mask"``, ``--mask-spikes``):
then *isolated* out-of-range samples (runs of at most ``max_spike_run`` samples, at most
``max_spike_fraction`` of the log) are replaced by linear interpolation in time between their
in-range neighbours, and counted in ``MargRecord.meta["plausibility"]``; more or longer runs
are still an error. NaN / inf are not spikes: they stay errors (the readers' finite checks).

The limits are settable from a log mapping file (a ``[limits]`` table of
:class:`~margnet.io.generic.LogMapping`, also read for Betaflight and BROAD logs) and from
Python (``read_log(..., limits=PlausibilityLimits(acc_mps2=600.0), spikes="mask")``); ``inf``
disables a channel's check.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from margnet.core.errors import ConfigError, DataError
from margnet.core.records import MargRecord
from margnet.io.chunked import any_abs_above, any_outside

#: standard gravity (m/s^2), the unit in which accelerometer full scales are specified
STANDARD_G_MPS2 = 9.80665

_CHANNELS = ("acc", "gyr", "mag", "baro")
_ATTR = {"acc": "acc_mps2", "gyr": "gyr_rads", "mag": "mag_uT", "baro": "baro_m"}
_UNIT = {"acc": "m/s^2", "gyr": "rad/s", "mag": "uT", "baro": "m"}
#: what the default of each limit stands for, shown in the messages while the default is in use
_WHY = {"acc_mps2": "2 x a 16 g sensor's full scale", "gyr_rads": "1.5 x a 4000 deg/s gyro's full scale",
        "mag_uT": "100 x the Earth field", "baro": "a barometer's plausible altitudes"}


@dataclass
class PlausibilityLimits:
    """Per-sample limits (SI units in the names) and what to do with samples beyond them.

    Attributes
    ----------
    acc_mps2 : float
        Largest plausible ``|acc|`` per axis (m/s^2); default 2 x 16 g (313.8 m/s^2).
    gyr_rads : float
        Largest plausible ``|gyro|`` per axis (rad/s); default 1.5 x 4000 deg/s (104.7 rad/s).
    mag_uT : float
        Largest plausible ``|mag|`` per axis (uT); default 5000 uT.
    baro_min_m, baro_max_m : float
        Plausible barometric altitude (m, as the reader converts it).
    spikes : {"error", "mask"}
        ``"error"``: any sample beyond a limit is a DataError. ``"mask"``: isolated ones are
        replaced by linear interpolation and counted (``MargRecord.meta["plausibility"]``).
    max_spike_run : int
        Longest run of consecutive out-of-range samples that ``"mask"`` replaces.
    max_spike_fraction : float
        Largest fraction of a channel's samples that ``"mask"`` replaces (more is not spikes
        but a broken channel or a wrong unit).
    """

    acc_mps2: float = 2.0 * 16.0 * STANDARD_G_MPS2
    gyr_rads: float = 1.5 * math.radians(4000.0)
    mag_uT: float = 5000.0
    baro_min_m: float = -1000.0
    baro_max_m: float = 12000.0
    spikes: Literal["error", "mask"] = "error"
    max_spike_run: int = 5
    max_spike_fraction: float = 0.01

    def __post_init__(self):
        for k in ("acc_mps2", "gyr_rads", "mag_uT"):
            v = getattr(self, k)
            if not v > 0:  # NaN fails too; inf disables the check
                raise ValueError(f"{k} must be positive (inf disables the check), got {v!r}")
        if not self.baro_min_m < self.baro_max_m:
            raise ValueError(f"baro_min_m ({self.baro_min_m!r}) must be below baro_max_m ({self.baro_max_m!r})")
        if self.spikes not in ("error", "mask"):
            raise ValueError(f"spikes must be 'error' or 'mask', got {self.spikes!r}")
        if isinstance(self.max_spike_run, bool) or not isinstance(self.max_spike_run, int) or self.max_spike_run < 1:
            raise ValueError(f"max_spike_run must be a positive integer, got {self.max_spike_run!r}")
        if not 0.0 < self.max_spike_fraction <= 1.0:
            raise ValueError(f"max_spike_fraction must be in (0, 1], got {self.max_spike_fraction!r}")


def resolve_limits(limits: PlausibilityLimits | None = None, spikes: str | None = None) -> PlausibilityLimits:
    """``limits`` (default :class:`PlausibilityLimits`) with ``spikes`` ("error" / "mask") applied when given."""
    lim = limits if limits is not None else PlausibilityLimits()
    if not isinstance(lim, PlausibilityLimits):
        raise ConfigError(f"limits must be a PlausibilityLimits, got {type(lim).__name__}")
    if spikes is None or spikes == lim.spikes:
        return lim
    if spikes not in ("error", "mask"):
        raise ConfigError(f"spikes must be 'error' or 'mask', got {spikes!r}")
    return dataclasses.replace(lim, spikes=spikes)


def out_of_range(rec: MargRecord, limits: PlausibilityLimits) -> dict[str, np.ndarray]:
    """Boolean masks of the samples beyond ``limits``: ``(N, 3)`` per vector channel, ``(N,)`` for baro.

    Only channels with at least one such sample are in the result (finite values assumed:
    the readers reject NaN / inf first).
    """
    out = {}
    for ch in _CHANNELS:
        a = getattr(rec, _ATTR[ch])
        if a is None:
            continue
        a = np.asarray(a, dtype=float)
        # scanned block by block; the full-size mask only for a channel with an out-of-range sample
        if ch == "baro":
            if any_outside(a, limits.baro_min_m, limits.baro_max_m):
                out[ch] = (a < limits.baro_min_m) | (a > limits.baro_max_m)
        elif any_abs_above(a, getattr(limits, _ATTR[ch])):
            out[ch] = np.abs(a) > getattr(limits, _ATTR[ch])
    return out


def interpolate_masked(t_s: np.ndarray, a: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """Copy of ``a`` with the ``bad`` entries replaced, per column, by linear interpolation in time.

    Ends are held at the nearest good sample; a column with no good sample is left as it is.
    """
    t = np.asarray(t_s, dtype=float)
    out = np.array(a, dtype=float, copy=True)
    cols = out[:, None] if out.ndim == 1 else out
    masks = bad[:, None] if bad.ndim == 1 else bad
    for j in range(cols.shape[1]):
        b = masks[:, j]
        if b.any() and not b.all():
            cols[b, j] = np.interp(t[b], t[~b], cols[~b, j])
    return out


def without_spikes(rec: MargRecord, bad: dict[str, np.ndarray]) -> MargRecord:
    """A copy of ``rec`` with the masked samples interpolated (what the unit checks look at)."""
    if not bad:
        return rec
    changes = {_ATTR[ch]: interpolate_masked(rec.t_s, getattr(rec, _ATTR[ch]), m) for ch, m in bad.items()}
    return dataclasses.replace(rec, meta=dict(rec.meta), **changes)


def _column(ch: str, comp: int, names: dict[str, str], axes: dict[str, np.ndarray]) -> tuple[str, float]:
    """The file's name of FLU component ``comp`` of ``ch`` and the sign from the file value to it."""
    name = names.get(ch, ch)
    if ch == "baro":
        return name, 1.0
    C = axes.get(ch)
    j, sign = comp, 1.0
    if C is not None:
        j = int(np.argmax(np.abs(C[comp])))
        sign = float(np.sign(C[comp, j])) or 1.0
    parts = [s.strip() for s in name.split(",")]
    return (parts[j] if len(parts) == 3 else f"{name}[:, {j}]"), sign


def _limit_text(ch: str, limits: PlausibilityLimits) -> str:
    default = PlausibilityLimits()
    if ch == "baro":
        lo, hi = limits.baro_min_m, limits.baro_max_m
        why = _WHY["baro"] + "; " if (lo, hi) == (default.baro_min_m, default.baro_max_m) else ""
        return f"the plausible range {lo:g}..{hi:g} m ({why}set [limits] baro_min_m / baro_max_m to change)"
    key = _ATTR[ch]
    v = getattr(limits, key)
    why = _WHY[key] + "; " if v == getattr(default, key) else ""
    return f"the plausible range ±{v:.4g} {_UNIT[ch]} ({why}set [limits] {key} to change)"


def _where(rec: MargRecord, i: int) -> str:
    return f"sample {i} (t = {float(rec.t_s[i]):.6g} s)"


def enforce_limits(rec: MargRecord, bad: dict[str, np.ndarray], limits: PlausibilityLimits, path=None,
                   names: dict[str, str] | None = None, axes: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    """Raise on out-of-range samples (``spikes = "error"``) or replace isolated ones in ``rec`` (``"mask"``).

    Parameters
    ----------
    bad : masks from :func:`out_of_range`
    names : column names per channel as the file names them (``"ax,ay,az"`` in the file's
        order, or one dataset name); ``axes``: per channel the matrix ``C`` of
        ``v_FLU = C @ v_file``, so a message names the file's column, not the FLU axis

    Returns
    -------
    dict
        The record's ``plausibility`` entry: ``spikes`` (the mode), ``masked`` (samples
        replaced per channel), ``masked_total``, ``first_masked`` (up to 20 sample indices
        per channel) and ``limits``.
    """
    names = names or {}
    axes = axes or {}
    n = int(rec.t_s.shape[0])
    report: dict[str, Any] = {"spikes": limits.spikes, "masked": {}, "masked_total": 0, "first_masked": {},
                              "limits": dataclasses.asdict(limits)}
    for ch in _CHANNELS:
        if getattr(rec, _ATTR[ch]) is not None:
            report["masked"][ch] = 0
    if not bad:
        return report
    # the first offending sample over all channels (ties: acc, gyr, mag, baro)
    first = min(((int(np.flatnonzero(m.reshape(n, -1).any(axis=1))[0]), k, ch) for k, (ch, m) in
                 enumerate(sorted(bad.items(), key=lambda kv: _CHANNELS.index(kv[0])))))
    i0, _, ch0 = first
    m0 = bad[ch0].reshape(n, -1)
    comp = int(np.flatnonzero(m0[i0])[0])
    col, sign = _column(ch0, comp, names, axes)
    a0 = np.asarray(getattr(rec, _ATTR[ch0]), dtype=float).reshape(n, -1)
    value = sign * a0[i0, comp]
    if limits.spikes == "error":
        total = sum(int(m.reshape(n, -1).any(axis=1).sum()) for m in bad.values())
        raise DataError(f"{col} = {value:.4g} {_UNIT[ch0]} at {_where(rec, i0)} is outside "
                        f"{_limit_text(ch0, limits)}; {total} out-of-range sample{'s' if total != 1 else ''} "
                        f"in all (--mask-spikes / spikes='mask' replaces isolated ones)", path)
    for ch in _CHANNELS:
        if ch not in bad:
            continue
        m = bad[ch].reshape(n, -1)
        rows = m.any(axis=1)
        k = int(rows.sum())
        i = int(np.flatnonzero(rows)[0])
        col, _ = _column(ch, int(np.flatnonzero(m[i])[0]), names, axes)
        if k > limits.max_spike_fraction * n:
            raise DataError(f"{col}: {k} of {n} samples ({100.0 * k / n:.3g} %) are outside {_limit_text(ch, limits)}, "
                            f"first at {_where(rec, i)}: more than the {100.0 * limits.max_spike_fraction:g} % "
                            f"that spike masking replaces ([limits] max_spike_fraction); not spikes but a "
                            f"broken channel or a wrong unit", path)
        edges = np.diff(np.concatenate([[0], rows.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        long = np.flatnonzero(stops - starts > limits.max_spike_run)
        if long.size:
            s = int(starts[long[0]])
            raise DataError(f"{col}: {int(stops[long[0]] - s)} consecutive samples from {_where(rec, s)} are "
                            f"outside {_limit_text(ch, limits)}: longer than the {limits.max_spike_run} that "
                            f"spike masking replaces ([limits] max_spike_run)", path)
        setattr(rec, _ATTR[ch], interpolate_masked(rec.t_s, getattr(rec, _ATTR[ch]), bad[ch]))
        report["masked"][ch] = k
        report["masked_total"] += k
        report["first_masked"][ch] = [int(x) for x in np.flatnonzero(rows)[:20]]
    return report


def apply_limits(rec: MargRecord, limits: PlausibilityLimits | None = None, path=None,
                 names: dict[str, str] | None = None, axes: dict[str, np.ndarray] | None = None) -> MargRecord:
    """:func:`out_of_range` + :func:`enforce_limits` on ``rec`` (changed in place); records ``meta["plausibility"]``."""
    lim = limits if limits is not None else PlausibilityLimits()
    rec.meta["plausibility"] = enforce_limits(rec, out_of_range(rec, lim), lim, path, names, axes)
    return rec


def masked_summary(rec: MargRecord | dict) -> str:
    """``"10 out-of-range samples (acc 10)"``: what spike masking replaced ("" when nothing).

    ``rec``: a record, or its ``meta["plausibility"]`` dict.
    """
    p = (rec if isinstance(rec, dict) else rec.meta.get("plausibility")) or {}
    if not p.get("masked_total"):
        return ""
    per = ", ".join(f"{ch} {k}" for ch, k in p["masked"].items() if k)
    n = p["masked_total"]
    return f"{n} out-of-range sample{'s' if n != 1 else ''} ({per})"
