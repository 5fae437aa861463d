"""Generic MARG logs (CSV or HDF5) with a column/unit mapping, and the input checks shared by all log readers.

Without a mapping file an HDF5 file with datasets ``ts`` (s), ``acc`` (m/s^2, (N,3)),
``gyr`` (rad/s, (N,3)) and optionally ``mag`` (uT, (N,3)) and ``baro`` (m, (N,)) loads
as is (contract of ``margnet estimate``); a dataset's ``unit`` attribute, when present,
overrides those defaults. A CSV without mapping needs the columns ``ts``, ``acc_x``,
``acc_y``, ``acc_z``, ``gyr_x``, ``gyr_y``, ``gyr_z`` and optionally ``mag_x..z``, ``baro``.

A mapping file (TOML or JSON, strict keys, see :class:`LogMapping`) names the columns
(CSV) or datasets (HDF5) of each channel, their unit, an optional raw-count ``scale`` and
the body axes, e.g. for an FRD sensor logging g and deg/s in milliseconds::

    axes = ["x", "-y", "-z"]          # FLU x, y, z from the sensor's x, -y, -z
    [time]
    columns = ["timestamp"]
    unit = "ms"
    [acc]
    columns = ["ax", "ay", "az"]
    unit = "g"
    [gyr]
    columns = ["gx", "gy", "gz"]
    unit = "deg/s"
    [mag]
    ignore = true                     # an IMU-only log

:func:`check_marg` is the validation every reader applies: finite, strictly increasing
time without gaps, no NaN, unit plausibility (``|acc|`` near 9.81 m/s^2, gyro
magnitudes inside a MEMS gyro's range and consistent with the magnetometer's rotation,
``|mag|`` near the Earth field) and per-sample limits (:mod:`margnet.io.limits`: sensor
full-scale ranges; ``[limits]`` table of the mapping). Each failure is one-line
:class:`~margnet.core.errors.DataError` naming the file and the column.
"""

from __future__ import annotations

import csv
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from margnet.core.errors import DataError
from margnet.core.frames import GRAVITY_MPS2
from margnet.core.records import MargRecord
from margnet.io import chunked as ck
from margnet.io.h5 import h5_open, read_float64
from margnet.io.limits import PlausibilityLimits, enforce_limits, out_of_range, resolve_limits, without_spikes

# --- units ------------------------------------------------------------------------------
# factor to SI (s, m/s^2, rad/s, uT, m); keys are matched case-insensitively per channel,
# so "mg" is milli-g for acc and milligauss for mag.
TIME_UNITS = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
ACC_UNITS = {"m/s^2": 1.0, "m/s2": 1.0, "m/s/s": 1.0, "m/s²": 1.0, "mps2": 1.0,
             "g": GRAVITY_MPS2, "mg": GRAVITY_MPS2 * 1e-3}
GYR_UNITS = {"rad/s": 1.0, "mrad/s": 1e-3, "deg/s": np.pi / 180.0, "dps": np.pi / 180.0,
             "°/s": np.pi / 180.0, "mdeg/s": np.pi / 180e3}
MAG_UNITS = {"ut": 1.0, "µt": 1.0, "nt": 1e-3, "mt": 1e3, "t": 1e6, "g": 100.0, "gauss": 100.0, "mg": 0.1}
BARO_UNITS = {"m": 1.0, "dm": 0.1, "cm": 1e-2, "mm": 1e-3, "ft": 0.3048}
#: pressure units (to Pa) accepted for ``baro``; converted to altitude relative to the first sample
PRESSURE_UNITS = {"pa": 1.0, "hpa": 100.0, "mbar": 100.0, "kpa": 1000.0}
_TABLES = {"time": TIME_UNITS, "acc": ACC_UNITS, "gyr": GYR_UNITS, "mag": MAG_UNITS, "baro": BARO_UNITS}
DEFAULT_UNITS = {"time": "s", "acc": "m/s^2", "gyr": "rad/s", "mag": "uT", "baro": "m"}

#: full range of common MEMS gyros (2000 deg/s) with a 15 % margin, rad/s
GYRO_MAX_RADS = 1.15 * np.deg2rad(2000.0)
#: plausible median |acc| (m/s^2): quadcopters hover near 1 g, handheld / bench logs sit at 1 g
ACC_MEDIAN_RANGE = (4.0, 20.0)
#: plausible median |mag| (uT): the Earth field is 25-65 uT; indoor logs and calibration offsets widen it
MAG_MEDIAN_RANGE = (8.0, 200.0)


def unit_factor(channel: str, unit: str, where: str = "", path=None) -> float:
    """Factor converting ``unit`` to SI for ``channel`` (time/acc/gyr/mag/baro); DataError if unknown."""
    table = _TABLES[channel]
    u = unit.strip()
    for k, v in table.items():
        if k.lower() == u.lower():
            return float(v)
    if channel == "baro" and u.lower() in PRESSURE_UNITS:
        return float("nan")  # marker: a pressure, converted by _pressure_to_altitude
    raise DataError(f"{where or channel}: unknown {channel} unit {unit!r} (known: {', '.join(table)}"
                    + (", Pa, hPa, mbar" if channel == "baro" else "") + ")", path)


def pressure_to_altitude(p_pa: np.ndarray) -> np.ndarray:
    """Altitude (m) relative to the first sample from static pressure (Pa), ISA troposphere formula."""
    return 44330.77 * (1.0 - (p_pa / p_pa[0]) ** 0.190263)


def axes_matrix(axes: list[str] | tuple[str, ...], where: str = "axes", path=None) -> np.ndarray:
    """Matrix ``C`` with ``v_FLU = C @ v_sensor`` from a spec like ``["x", "-y", "-z"]`` (FRD -> FLU).

    Entry ``i`` names the signed sensor axis that becomes FLU axis ``i``. Only signed
    permutations with determinant +1 are accepted: a mirror would flip the handedness.
    """
    if len(axes) != 3:
        raise DataError(f"{where}: expected 3 entries like [\"x\", \"-y\", \"-z\"], got {list(axes)}", path)
    C = np.zeros((3, 3))
    for i, a in enumerate(axes):
        s = a.strip().lower()
        sign = -1.0 if s.startswith("-") else 1.0
        s = s.lstrip("+-")
        if s not in ("x", "y", "z"):
            raise DataError(f"{where}: entry {a!r} is not one of x, y, z, -x, -y, -z", path)
        C[i, "xyz".index(s)] = sign
    if not np.allclose(np.abs(C).sum(axis=0), 1.0) or round(np.linalg.det(C)) != 1:
        raise DataError(f"{where}: {list(axes)} is not a right-handed axis permutation", path)
    return C


# --- mapping ----------------------------------------------------------------------------
@dataclass
class ChannelSpec:
    """Where one channel lives in a log and in which unit.

    ``columns``: CSV column names, or HDF5 1-D dataset paths (3 for a vector, 1 for a scalar).
    ``dataset``: HDF5 only, one ``(N, 3)`` (or ``(N,)``) dataset instead of ``columns``.
    ``unit``: unit of the stored values after ``scale`` ("" = the channel default or the
    dataset's ``unit`` attribute). ``scale``: multiplies the stored values first (raw counts
    -> ``unit``). ``axes``: per-channel body-axes override (e.g. a magnetometer mounted with
    other axes than the IMU). ``ignore``: drop the channel (``mag``/``baro`` only).
    """

    columns: list[str] = field(default_factory=list)
    dataset: str = ""
    unit: str = ""
    scale: float = 1.0
    axes: list[str] = field(default_factory=list)
    ignore: bool = False


@dataclass
class LogMapping:
    """Column/unit mapping of a generic log (TOML/JSON via :func:`margnet.core.config.load_config`).

    Empty channel specs fall back to the default names of the module docstring; ``mag`` and
    ``baro`` are optional unless their spec names columns. ``rate_hz`` (Hz) synthesises the
    time axis when the log has no time column. ``axes`` maps the sensor axes to body FLU.
    ``limits`` (``[limits]`` table) are the per-sample plausibility limits and the spike mode
    of :mod:`margnet.io.limits`, used for every log kind read with this mapping.
    """

    format: Literal["auto", "csv", "hdf5"] = "auto"
    delimiter: str = ","
    time: ChannelSpec = field(default_factory=ChannelSpec)
    rate_hz: float = 0.0
    acc: ChannelSpec = field(default_factory=ChannelSpec)
    gyr: ChannelSpec = field(default_factory=ChannelSpec)
    mag: ChannelSpec = field(default_factory=ChannelSpec)
    baro: ChannelSpec = field(default_factory=ChannelSpec)
    axes: list[str] = field(default_factory=lambda: ["x", "y", "z"])
    check_units: bool = True
    #: a time step longer than this many median steps is a gap (DataError)
    max_gap_factor: float = 20.0
    limits: PlausibilityLimits = field(default_factory=PlausibilityLimits)


_CSV_DEFAULTS = {"time": [["ts"], ["t_s"], ["time"], ["t"]],
                 "acc": [["acc_x", "acc_y", "acc_z"]], "gyr": [["gyr_x", "gyr_y", "gyr_z"]],
                 "mag": [["mag_x", "mag_y", "mag_z"]], "baro": [["baro"], ["baro_m"]]}
_H5_DEFAULTS = {"time": ["ts", "t_s"], "acc": ["acc"], "gyr": ["gyr"], "mag": ["mag"], "baro": ["baro"]}
_VECTOR = {"time": False, "acc": True, "gyr": True, "mag": True, "baro": False}
_OPTIONAL = ("mag", "baro")


# --- validation -------------------------------------------------------------------------
def check_marg(rec: MargRecord, path=None, names: dict[str, str] | None = None, *, check_units: bool = True,
               max_gap_factor: float = 20.0, min_samples: int = 10, mag_magnitude: bool = True,
               limits: PlausibilityLimits | None = None, axes: dict[str, np.ndarray] | None = None) -> MargRecord:
    """Validate a MARG record in SI units; raise a one-line DataError naming ``path`` and the column.

    Returns ``rec`` itself: with ``limits.spikes = "mask"`` its isolated out-of-range samples
    are replaced in place; ``rec.meta["plausibility"]`` records the mode and the counts.

    Parameters
    ----------
    rec : MargRecord
        Record already converted to SI and body FLU.
    names : dict
        Column names per channel (``time``, ``acc``, ``gyr``, ``mag``, ``baro``) used in
        messages; a vector channel may give ``"gx,gy,gz"`` to name the component.
    check_units : bool
        Also run the unit plausibility checks (acc, gyro, mag, baro).
    max_gap_factor : float
        A time step above ``max_gap_factor`` x the median step is a gap.
    mag_magnitude : bool
        Check the median ``|mag|`` against the Earth field (off when the count scale is unknown).
    limits : PlausibilityLimits
        Per-sample limits and spike mode (:mod:`margnet.io.limits`); default the defaults.
        The unit checks run first, on the data with the out-of-range samples interpolated, so
        a lone spike gets the range message and a whole column in a wrong unit the unit one.
    axes : dict
        Per channel the matrix ``C`` of ``v_FLU = C @ v_file`` (messages name the file's column).
    """
    names = names or {}
    nm = {k: names.get(k, k) for k in ("time", "acc", "gyr", "mag", "baro")}
    t = np.asarray(rec.t_s, dtype=float)
    if t.ndim != 1 or t.size < min_samples:
        raise DataError(f"{nm['time']}: only {t.size} samples (need at least {min_samples})", path)
    check_columns_finite(nm["time"], t, path)
    # block by block (margnet.io.chunked): no full-size step / mask arrays beside the record
    i, n_bad = ck.first_not_increasing(t)
    if n_bad:
        raise DataError(f"{nm['time']}: time is not strictly increasing at sample {i + 1} "
                        f"({t[i]:.6g} -> {t[i + 1]:.6g} s, {n_bad} such steps)", path)
    med = ck.median_step(t)
    i, n_gaps = ck.first_above(t, max_gap_factor * med)
    if n_gaps:
        dti = t[i + 1] - t[i]
        raise DataError(f"{nm['time']}: gap of {dti:.4g} s at t = {t[i] - t[0]:.4g} s "
                        f"({dti / med:.0f}x the median step {med:.3g} s; {n_gaps} gaps)", path)
    rate = 1.0 / med
    if check_units and not (5.0 <= rate <= 50000.0):
        hint = _time_hint(rate)
        raise DataError(f"{nm['time']}: implausible sampling rate {rate:.4g} Hz{hint}", path)
    for key, arr in (("acc", rec.acc_mps2), ("gyr", rec.gyr_rads), ("mag", rec.mag_uT), ("baro", rec.baro_m)):
        if arr is None:
            continue
        a = np.asarray(arr, dtype=float)
        want = (t.size, 3) if key != "baro" else (t.size,)
        if a.shape != want:
            raise DataError(f"{nm[key]}: shape {a.shape}, expected {want}", path)
        check_columns_finite(nm[key], a, path)
    lim = limits if limits is not None else PlausibilityLimits()
    bad = out_of_range(rec, lim)
    if check_units:
        # on the data without the out-of-range samples: one 1e30 must not read as a unit error
        _check_units(without_spikes(rec, bad), path, nm, mag_magnitude)
    rec.meta["plausibility"] = enforce_limits(rec, bad, lim, path, nm, axes)
    return rec


def check_columns_finite(name: str, a: np.ndarray, path) -> None:
    """DataError naming the column (``name`` = ``"a,b,c"`` for a vector) of the first NaN/inf in ``a``."""
    if ck.all_finite(a):
        return
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.argwhere(bad)[0]
        comp = name.split(",")
        col = comp[int(idx[1])].strip() if a.ndim == 2 and len(comp) == a.shape[1] else name
        raise DataError(f"{col}: {int(bad.sum())} NaN/inf values (first at sample {int(idx[0])})", path)


def _time_hint(rate: float) -> str:
    for unit, f in (("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9), ("s", 1.0)):
        # the rate the same numbers would give if they were in `unit` instead of seconds
        r = rate / f
        if 5.0 <= r <= 50000.0:
            return f"; the time values look like {unit}, not s"
    return ""


def _check_units(rec: MargRecord, path, nm: dict[str, str], mag_magnitude: bool = True) -> None:
    # the norms block by block into one (N,) array; overwrite_input: the median / quantile of that array
    # (same algorithm, no second copy)
    acc_med = float(np.median(ck.row_norms(rec.acc_mps2), overwrite_input=True))
    if not ACC_MEDIAN_RANGE[0] <= acc_med <= ACC_MEDIAN_RANGE[1]:
        hint = ""
        if ACC_MEDIAN_RANGE[0] <= acc_med * GRAVITY_MPS2 <= ACC_MEDIAN_RANGE[1]:
            hint = "; the values look like g given as m/s^2"
        elif ACC_MEDIAN_RANGE[0] <= acc_med / GRAVITY_MPS2 <= ACC_MEDIAN_RANGE[1]:
            hint = "; the values look like m/s^2 given as g"
        elif ACC_MEDIAN_RANGE[0] <= acc_med / 1e3 <= ACC_MEDIAN_RANGE[1] or \
                ACC_MEDIAN_RANGE[0] <= acc_med * GRAVITY_MPS2 / 1e3 <= ACC_MEDIAN_RANGE[1]:
            hint = "; the values look like mg or raw counts"
        raise DataError(f"{nm['acc']}: median |acc| = {acc_med:.4g} m/s^2 after unit conversion, "
                        f"expected about {GRAVITY_MPS2}{hint}", path)
    w_hi = float(np.quantile(ck.row_norms(rec.gyr_rads), 0.999, overwrite_input=True))
    if w_hi > GYRO_MAX_RADS:
        hint = "; the values look like deg/s given as rad/s" if w_hi * np.pi / 180 <= GYRO_MAX_RADS else ""
        raise DataError(f"{nm['gyr']}: |gyro| reaches {w_hi:.4g} rad/s, beyond a 2000 deg/s gyro{hint}", path)
    if rec.mag_uT is not None:
        m_med = float(np.median(ck.row_norms(rec.mag_uT), overwrite_input=True))
        if mag_magnitude and not MAG_MEDIAN_RANGE[0] <= m_med <= MAG_MEDIAN_RANGE[1]:
            hint = ""
            for unit, f in (("gauss", 100.0), ("nT", 1e-3), ("mG", 0.1)):
                if MAG_MEDIAN_RANGE[0] <= m_med * f <= MAG_MEDIAN_RANGE[1]:
                    hint = f"; the values look like {unit} given as uT"
                    break
            raise DataError(f"{nm['mag']}: median |mag| = {m_med:.4g} uT after unit conversion, "
                            f"expected 25-65 uT (Earth field){hint}", path)
        ratio = gyro_mag_rotation_ratio(rec.t_s, rec.gyr_rads, rec.mag_uT)
        if ratio is not None and not (1 / 6 <= ratio <= 6):
            hint = "deg/s given as rad/s" if ratio > 6 else "rad/s given as deg/s"
            raise DataError(f"{nm['gyr']}: the gyro integrates to {ratio:.3g}x the rotation the magnetometer "
                            f"shows; looks like {hint}", path)
    if rec.baro_m is not None:
        span = float(np.ptp(rec.baro_m))
        if span > 2000.0:
            raise DataError(f"{nm['baro']}: barometric altitude spans {span:.4g} m; wrong unit "
                            f"(cm given as m?)", path)


def gyro_mag_rotation_ratio(t_s, gyr_rads, mag_uT, lp_hz: float = 2.0, min_rotation_rad: float = 1.0):
    """Ratio of the rotation the gyro reports to the rotation of the magnetic field direction.

    For a field fixed in the world the body-frame direction ``u = m / |m|`` moves as
    ``du/dt = -omega x u``, so ``sum |omega x u| dt`` (gyro) and ``sum |du|`` (magnetometer,
    low-passed at ``lp_hz`` to remove noise) agree up to disturbances; a deg/s <-> rad/s
    mix-up shows as a ratio near 57 or 1/57. Returns None when the field direction turns by
    less than ``min_rotation_rad`` in total (too little rotation to tell).
    """
    from scipy.signal import butter

    t = np.asarray(t_s, dtype=float)
    fs = 1.0 / ck.median_step(t)
    # Bounded memory, the numbers of the whole-array formulas (tests/test_io_chunked.py): the
    # filter runs per column and block by block (sosfiltfilt filters each column on its own, with
    # the state carried from block to block: ck.sosfiltfilt_1d), u = m / |m| is made in
    # place, and the per-step terms go block by block into one (N - 1,) array summed at once.
    sos = butter(2, lp_hz, fs=fs, output="sos") if fs > 4 * lp_hz else None

    def lowpassed(a, copy: bool):
        a = np.asarray(a, dtype=float)
        if sos is None or a.shape[0] <= 30:
            return np.array(a, copy=True) if copy else a
        out = np.empty(a.shape, dtype=float)
        for j in range(a.shape[1]):
            out[:, j] = ck.sosfiltfilt_1d(sos, a[:, j])
        return out

    u = lowpassed(mag_uT, copy=True)
    for s in ck.row_blocks(u.shape[0]):
        u[s] /= np.maximum(np.linalg.norm(u[s], axis=1, keepdims=True), 1e-12)
    step = np.empty(max(u.shape[0] - 1, 0), dtype=float)
    for s in ck.row_blocks(step.shape[0]):
        step[s] = np.linalg.norm(u[s.start + 1:s.stop + 1] - u[s], axis=1)
    s_mag = float(np.sum(step))
    if s_mag < min_rotation_rad:
        return None
    del step  # not held while the gyro is filtered
    w = lowpassed(gyr_rads, copy=False)
    step = np.empty(max(u.shape[0] - 1, 0), dtype=float)
    for s in ck.row_blocks(step.shape[0]):
        step[s] = np.linalg.norm(np.cross(w[s], u[s]), axis=1) * (t[s.start + 1:s.stop + 1] - t[s])
    s_gyr = float(np.sum(step))
    return s_gyr / s_mag


# --- reading ----------------------------------------------------------------------------
def read_generic(path, mapping: LogMapping | None = None, required: tuple[str, ...] = ("acc", "gyr"), *,
                 limits: PlausibilityLimits | None = None, spikes: str | None = None) -> MargRecord:
    """Read a generic CSV or HDF5 MARG log into a :class:`MargRecord` (SI, body FLU), validated.

    Parameters
    ----------
    path : path-like
        ``.csv`` / ``.txt`` or ``.h5`` / ``.hdf5`` file (or any name with ``mapping.format``).
    mapping : LogMapping, optional
        Column/unit mapping; None uses the defaults of the module docstring.
    required : tuple of str
        Channels that must be present (``"mag"`` for a model that uses the magnetometer);
        a missing one raises a DataError naming the column(s) looked for.
    limits : PlausibilityLimits, optional
        Per-sample limits (default ``mapping.limits``); ``spikes`` ("error" / "mask")
        overrides their spike mode (:mod:`margnet.io.limits`).
    """
    p = Path(path)
    m = mapping or LogMapping()
    lim = resolve_limits(limits if limits is not None else m.limits, spikes)
    if not p.is_file():
        raise DataError("log file not found", p)
    fmt = m.format
    if fmt == "auto":
        fmt = "hdf5" if p.suffix.lower() in (".h5", ".hdf5", ".hdf") else "csv"
    raw, names, units = (_load_hdf5 if fmt == "hdf5" else _load_csv)(p, m)
    for ch in required:
        if ch not in raw:
            raise DataError(f"missing channel {ch!r}: no column/dataset {names.get(ch, ch)!r}", p)
    if "time" in raw:
        f_t = unit_factor("time", units["time"], names["time"], p)
    elif m.rate_hz > 0:
        t = np.arange(raw["acc"].shape[0]) / m.rate_hz
    else:
        raise DataError(f"missing time column {names.get('time', 'ts')!r} (or set rate_hz in the mapping)", p)
    for ch, a in raw.items():
        # before the axes matrix mixes components (NaN * 0 is NaN) so the message names the column
        check_columns_finite(names[ch], a, p)
    # the conversions block by block, in place where the loader's array is private, C-contiguous
    # float64 (HDF5 reads): no full-size temporaries, and each raw array is dropped once converted
    if "time" in raw:
        a = raw.pop("time")
        t = ck.scaled(a, f_t, out=_own(a))
    C_all = axes_matrix(m.axes, "axes", p)
    si: dict[str, np.ndarray] = {}
    axes: dict[str, np.ndarray] = {}
    for ch in ("acc", "gyr", "mag", "baro"):
        if ch not in raw:
            continue
        spec: ChannelSpec = getattr(m, ch)
        f = unit_factor(ch, units[ch], names[ch], p)
        if ch == "baro":
            if np.isnan(f):
                v = pressure_to_altitude(raw[ch] * spec.scale * PRESSURE_UNITS[units[ch].lower()])
            else:
                v = ck.scaled(raw[ch], spec.scale, f, out=_own(raw[ch]))
        else:
            C = axes_matrix(spec.axes, f"{ch}.axes", p) if spec.axes else C_all
            v = ck.scaled_rotated(raw[ch], spec.scale, f, C, out=_own(raw[ch]))
            axes[ch] = C
        si[ch] = v
        del raw[ch]
    rate = 1.0 / ck.median_step(t) if t.size > 1 else 0.0
    rec = MargRecord(t_s=t, acc_mps2=si["acc"], gyr_rads=si["gyr"], mag_uT=si.get("mag"), rate_hz=rate,
                     baro_m=si.get("baro"), source=str(p))
    return check_marg(rec, p, names, check_units=m.check_units, max_gap_factor=m.max_gap_factor, limits=lim,
                      axes=axes)


def _own(a: np.ndarray) -> np.ndarray | None:
    """``a`` when a conversion may overwrite it (C-contiguous, writeable float64: a loader's fresh array), else None."""
    ok = a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable
    return a if ok else None


def loadtxt(*args, **kwargs) -> np.ndarray:
    """:func:`numpy.loadtxt` without its "input contained no data" warning (the callers report empty tables)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="loadtxt: input contained no data")
        return np.loadtxt(*args, **kwargs)


def check_line_end(path) -> None:
    """DataError when a text log's last line has no line end: the file was cut short inside a row.

    A truncated copy (interrupted transfer, full disk) ends in the middle of a row, where a value
    cut short (``-40.18`` of ``-40.1828598``) would otherwise be read as data. Loggers,
    blackbox_decode, numpy, pandas and spreadsheets end every row, the last one included.
    """
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            if fh.seek(0, 2) == 0:
                return
            fh.seek(-1, 2)
            last = fh.read(1)
    except OSError as e:
        raise DataError(f"cannot read CSV ({e.strerror})", p) from None
    if last not in (b"\n", b"\r"):
        raise DataError("the last line has no line end: the file looks cut short inside a row (truncated "
                        "copy?); remove the partial row, or end the file with a newline if it is complete", p)


def _chosen(spec: ChannelSpec, defaults: list) -> tuple[list, bool]:
    """Candidate name lists for a channel and whether they were given explicitly."""
    if spec.dataset:
        return [[spec.dataset]], True
    if spec.columns:
        return [list(spec.columns)], True
    return defaults, False


def _load_csv(p: Path, m: LogMapping):
    header, n_skip = None, 0
    try:
        with open(p, newline="", encoding="utf-8-sig") as fh:
            for line in fh:
                n_skip += 1
                if line.strip() and not line.lstrip().startswith("#"):
                    header = next(csv.reader([line], delimiter=m.delimiter, skipinitialspace=True))
                    break
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"cannot read CSV ({e})", p) from None
    if not header:
        raise DataError("empty CSV file (no header row)", p)
    cols = [h.strip() for h in header]
    index = {c: i for i, c in enumerate(cols)}
    want: dict[str, list[str]] = {}
    names: dict[str, str] = {}
    for ch in ("time", "acc", "gyr", "mag", "baro"):
        spec: ChannelSpec = getattr(m, ch)
        if spec.ignore:
            continue
        if spec.dataset:
            raise DataError(f"{ch}.dataset is for HDF5 logs; use {ch}.columns for CSV", p)
        cands, explicit = _chosen(spec, _CSV_DEFAULTS[ch])
        names[ch] = ",".join(cands[0])
        n_expect = 3 if _VECTOR[ch] else 1
        found = None
        for cand in cands:
            if len(cand) != n_expect:
                raise DataError(f"{ch}.columns: expected {n_expect} column name(s), got {cand}", p)
            if all(c in index for c in cand):
                found = cand
                break
        if found is None:
            missing = [c for c in cands[0] if c not in index]
            if explicit or (ch not in _OPTIONAL and ch != "time"):
                raise DataError(f"missing column {missing[0]!r} for {ch} (columns: {', '.join(cols[:12])}"
                                f"{', ...' if len(cols) > 12 else ''})", p)
            continue
        want[ch] = found
        names[ch] = ",".join(found)
    order = [c for ch in want for c in want[ch]]
    usecols = [index[c] for c in order]
    check_line_end(p)
    try:
        data = loadtxt(p, delimiter=m.delimiter, skiprows=n_skip, usecols=usecols, ndmin=2, dtype=float,
                       encoding="utf-8-sig")
    except ValueError as e:
        msg = str(e).splitlines()[0]
        mm = re.search(r"row (\d+), column (\d+)", msg)
        if mm:
            col = cols[int(mm.group(2)) - 1] if int(mm.group(2)) - 1 < len(cols) else mm.group(2)
            row = int(mm.group(1))  # numpy counts data rows from 0 after the skipped lines
            raise DataError(f"{col}: unreadable value in data row {row} (file line {row + n_skip + 1}): "
                            f"{msg}", p) from None
        raise DataError(f"unreadable CSV ({msg})", p) from None
    raw: dict[str, np.ndarray] = {}
    k = 0
    for ch, cs in want.items():
        block = data[:, k:k + len(cs)]
        raw[ch] = block if _VECTOR[ch] else block[:, 0]
        k += len(cs)
    units = {ch: (getattr(m, ch).unit or DEFAULT_UNITS[ch]) for ch in DEFAULT_UNITS}
    return raw, names, units


def _load_hdf5(p: Path, m: LogMapping):
    raw: dict[str, np.ndarray] = {}
    names: dict[str, str] = {}
    units: dict[str, str] = {}
    with h5_open(p, "log file") as f:
        for ch in ("time", "acc", "gyr", "mag", "baro"):
            spec: ChannelSpec = getattr(m, ch)
            if spec.ignore:
                continue
            if spec.dataset:
                cands, explicit = [[spec.dataset]], True
            elif spec.columns:
                cands, explicit = [list(spec.columns)], True
            else:
                cands, explicit = [[d] for d in _H5_DEFAULTS[ch]], False
            names[ch] = ",".join(cands[0])
            found = next((c for c in cands if all(d in f for d in c)), None)
            if found is None:
                if explicit or (ch not in _OPTIONAL and ch != "time"):
                    miss = next(d for d in cands[0] if d not in f)
                    raise DataError(f"missing dataset {miss!r} for {ch}", p)
                continue
            names[ch] = ",".join(found)
            try:
                a = read_float64(f, found)
                if a is None:  # not plain numbers in the shapes expected: the general path
                    arrs = [np.asarray(f[d][()], dtype=float) for d in found]
            except (TypeError, ValueError, OSError, AttributeError, KeyError) as e:
                raise DataError(f"{names[ch]}: unreadable dataset ({e})", p) from None
            if a is None and len(arrs) == 1:
                a = arrs[0]
            elif a is None:
                if any(x.ndim != 1 for x in arrs):
                    raise DataError(f"{names[ch]}: component datasets must be 1-D", p)
                a = np.column_stack(arrs)
            if _VECTOR[ch] and (a.ndim != 2 or a.shape[1] != 3):
                raise DataError(f"{names[ch]}: shape {a.shape}, expected (N, 3)", p)
            if not _VECTOR[ch]:
                if a.ndim == 2 and a.shape[1] == 1:
                    a = a[:, 0]
                if a.ndim != 1:
                    raise DataError(f"{names[ch]}: shape {a.shape}, expected (N,)", p)
            raw[ch] = a
            attr = f[found[0]].attrs.get("unit", "")
            attr = attr.decode() if isinstance(attr, bytes) else str(attr)
            units[ch] = spec.unit or attr or DEFAULT_UNITS[ch]
    lens = {ch: a.shape[0] for ch, a in raw.items()}
    if len(set(lens.values())) > 1:
        raise DataError("datasets differ in length: " + ", ".join(f"{names[c]}={n}" for c, n in lens.items()), p)
    for ch in DEFAULT_UNITS:
        units.setdefault(ch, getattr(m, ch).unit or DEFAULT_UNITS[ch])
    return raw, names, units

