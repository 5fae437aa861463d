"""Ground truth stored with a generic log: the HDF5 contract ``gt_p``, ``gt_v``, ``gt_q``, ``gt_acc``.

The generic log contract (:mod:`margnet.io.generic`: ``ts`` s, ``acc`` m/s^2, ``gyr`` rad/s,
optional ``mag`` uT, ``baro`` m) extended with truth datasets:

==========  =======  ==================================================================
dataset     shape    meaning
==========  =======  ==================================================================
``gt_p``    (M, 3)   position, m, world ENU (required)
``gt_q``    (M, 4)   attitude ``[w, x, y, z]``, body FLU -> world ENU (required: clock
                     alignment, the 6-axis channels' heading, ``ANGq``)
``gt_v``    (M, 3)   velocity, m/s, world ENU (optional)
``gt_acc``  (M, 3)   acceleration, m/s^2, world ENU, gravity excluded (optional; without
                     it the acceleration is the second derivative of a smoothing spline)
``gt_ts``   (M,)     truth clock, s (optional; without it the truth rows are the IMU's, M = N)
==========  =======  ==================================================================

A CSV log carries the same as columns ``gt_ts``, ``gt_p_x..z``, ``gt_q_w..z``, ``gt_v_x..z``,
``gt_acc_x..z``; rows whose truth cells are empty (NaN) hold no truth sample, so a 10-Hz truth can
share a 200-Hz IMU file. Other layouts: a ``[truth]`` table in the mapping file
(:class:`TruthMapping`): each of ``time``, ``pos``, ``quat``, ``vel``, ``acc`` takes ``dataset`` /
``columns``, ``unit``, ``scale`` as the IMU channels do, ``frame = "ned"`` for a world NED / body
FRD truth, ``quat_order = "xyzw"``, and ``offset_s`` for a known clock offset (truth time = IMU
time + offset). Rows with a non-finite value in any truth channel are dropped (no truth there).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from margnet.core.errors import DataError
from margnet.core.frames import matrix_to_quat, quat_canonical, quat_to_matrix
from margnet.io.generic import ACC_UNITS, TIME_UNITS, ChannelSpec
from margnet.io.h5 import h5_open

POS_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "ft": 0.3048, "km": 1e3}
VEL_UNITS = {"m/s": 1.0, "mps": 1.0, "cm/s": 1e-2, "mm/s": 1e-3, "km/h": 1 / 3.6, "ft/s": 0.3048}
_UNITS = {"time": TIME_UNITS, "pos": POS_UNITS, "vel": VEL_UNITS, "acc": ACC_UNITS, "quat": {"1": 1.0, "": 1.0}}
_DEFAULT_UNIT = {"time": "s", "pos": "m", "vel": "m/s", "acc": "m/s^2", "quat": "1"}
_H5 = {"time": "gt_ts", "pos": "gt_p", "vel": "gt_v", "quat": "gt_q", "acc": "gt_acc"}
_CSV = {"time": ["gt_ts"], "pos": ["gt_p_x", "gt_p_y", "gt_p_z"], "vel": ["gt_v_x", "gt_v_y", "gt_v_z"],
        "quat": ["gt_q_w", "gt_q_x", "gt_q_y", "gt_q_z"], "acc": ["gt_acc_x", "gt_acc_y", "gt_acc_z"]}
_WIDTH = {"time": 1, "pos": 3, "vel": 3, "quat": 4, "acc": 3}
_REQUIRED = ("pos", "quat")
#: ENU <- NED (x = East = NED y, y = North = NED x, z = Up = -Down); the same matrix takes FRD to FLU
_T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FRD = np.diag([1.0, -1.0, -1.0])


@dataclass
class TruthMapping:
    """Where a generic log keeps its truth (the ``[truth]`` table of a mapping file); see the module docstring."""

    time: ChannelSpec = field(default_factory=ChannelSpec)
    pos: ChannelSpec = field(default_factory=ChannelSpec)
    quat: ChannelSpec = field(default_factory=ChannelSpec)
    vel: ChannelSpec = field(default_factory=ChannelSpec)
    acc: ChannelSpec = field(default_factory=ChannelSpec)
    frame: Literal["enu", "ned"] = "enu"
    quat_order: Literal["wxyz", "xyzw"] = "wxyz"
    offset_s: float | None = None


@dataclass
class LogTruth:
    """A log's truth as stored, in margnet's frames and SI units.

    Attributes
    ----------
    t_s : (M,) s, on the truth clock (the IMU's when ``same_clock``)
    pos_m : (M, 3) world ENU; quat_wxyz : (M, 4) body FLU -> world ENU
    vel_mps, acc_mps2 : (M, 3) or None
    same_clock : the truth rows are the IMU's rows (no ``gt_ts``)
    offset_s : a known clock offset from the mapping (truth time = IMU time + offset), else None
    dropped_rows : truth rows dropped for a non-finite value
    names : channel -> the dataset / columns it was read from
    """

    t_s: np.ndarray
    pos_m: np.ndarray
    quat_wxyz: np.ndarray
    vel_mps: np.ndarray | None = None
    acc_mps2: np.ndarray | None = None
    same_clock: bool = True
    offset_s: float | None = None
    dropped_rows: int = 0
    names: dict = field(default_factory=dict)
    source: str = ""


def has_truth(path, mapping: TruthMapping | None = None, delimiter: str = ",") -> bool:
    """True when the log file holds a truth position (``gt_p`` or the mapping's ``pos``)."""
    p = Path(path)
    m = mapping or TruthMapping()
    try:
        if _is_h5(p):
            with h5_open(p, "log file") as f:
                names = [m.pos.dataset] if m.pos.dataset else (list(m.pos.columns) or [_H5["pos"]])
                return all(n in f for n in names)
        with open(p, newline="", encoding="utf-8-sig") as fh:
            header = next((ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")), "")
        cols = [c.strip() for c in next(csv.reader([header], delimiter=delimiter, skipinitialspace=True), [])]
        return all(c in cols for c in (m.pos.columns or _CSV["pos"]))
    except (OSError, UnicodeDecodeError, DataError):
        return False


def _is_h5(p: Path) -> bool:
    if p.suffix.lower() in (".h5", ".hdf5", ".hdf"):
        return True
    try:
        with open(p, "rb") as fh:
            return fh.read(8).startswith(b"\x89HDF")
    except OSError:
        return False


def _factor(ch: str, spec: ChannelSpec, attr_unit: str, p: Path) -> float:
    unit = (spec.unit or attr_unit or _DEFAULT_UNIT[ch]).strip()
    for k, v in _UNITS[ch].items():
        if k.lower() == unit.lower():
            return float(v) * float(spec.scale)
    raise DataError(f"truth {ch}: unknown unit {unit!r} (known: {', '.join(k for k in _UNITS[ch] if k)})", p)


def _read_h5(p: Path, m: TruthMapping) -> tuple[dict, dict, dict]:
    raw, names, units = {}, {}, {}
    with h5_open(p, "log file") as f:
        for ch in _H5:
            spec: ChannelSpec = getattr(m, ch)
            cands = [spec.dataset] if spec.dataset else (list(spec.columns) or [_H5[ch]])
            if not all(c in f for c in cands):
                if ch in _REQUIRED or spec.dataset or spec.columns:
                    miss = next(c for c in cands if c not in f)
                    what = {"pos": "position, m ENU", "quat": "attitude wxyz, body FLU -> world ENU"}.get(ch, ch)
                    raise DataError(f"missing truth dataset {miss!r} ({what})", p)
                continue
            try:
                arrs = [np.asarray(f[c][()], dtype=np.float64) for c in cands]
            except (TypeError, ValueError, OSError) as e:
                raise DataError(f"{cands[0]}: unreadable dataset ({e})", p) from None
            a = arrs[0] if len(arrs) == 1 else np.column_stack(arrs)
            attr = f[cands[0]].attrs.get("unit", "")
            units[ch] = attr.decode() if isinstance(attr, bytes) else str(attr)
            raw[ch], names[ch] = a, ",".join(cands)
    return raw, names, units


def _read_csv(p: Path, m: TruthMapping, delimiter: str) -> tuple[dict, dict, dict]:
    try:
        with open(p, newline="", encoding="utf-8-sig") as fh:
            n_skip, header = 0, None
            for line in fh:
                n_skip += 1
                if line.strip() and not line.lstrip().startswith("#"):
                    header = [c.strip() for c in next(csv.reader([line], delimiter=delimiter, skipinitialspace=True))]
                    break
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"cannot read CSV ({e})", p) from None
    if not header:
        raise DataError("empty CSV file (no header row)", p)
    want, names = {}, {}
    for ch in _CSV:
        spec: ChannelSpec = getattr(m, ch)
        cols = list(spec.columns) or _CSV[ch]
        if not all(c in header for c in cols):
            if ch in _REQUIRED or spec.columns:
                miss = next(c for c in cols if c not in header)
                raise DataError(f"missing truth column {miss!r} for {ch}", p)
            continue
        want[ch], names[ch] = cols, ",".join(cols)
    order = [c for cols in want.values() for c in cols]
    try:
        data = np.genfromtxt(p, delimiter=delimiter, skip_header=n_skip, usecols=[header.index(c) for c in order],
                             dtype=np.float64, ndmin=2, encoding="utf-8-sig", invalid_raise=True)
    except ValueError as e:
        raise DataError(f"unreadable truth columns ({str(e).splitlines()[0]})", p) from None
    raw, k = {}, 0
    for ch, cols in want.items():
        raw[ch] = data[:, k:k + len(cols)] if len(cols) > 1 else data[:, k]
        k += len(cols)
    return raw, names, {}


def read_log_truth(path, imu_t_s, mapping: TruthMapping | None = None, delimiter: str = ",") -> LogTruth:
    """The truth of a generic log (see the module docstring), in SI / world ENU / body FLU.

    Parameters
    ----------
    path : the log file (HDF5 or CSV)
    imu_t_s : (N,) s, the IMU time the reader gave (truth rows without ``gt_ts`` are at these instants)
    mapping : the ``[truth]`` table of the mapping file (default: the dataset names above)
    delimiter : CSV delimiter (the log mapping's)
    """
    p = Path(path)
    m = mapping or TruthMapping()
    raw, names, units = _read_h5(p, m) if _is_h5(p) else _read_csv(p, m, delimiter)
    t_imu = np.asarray(imu_t_s, dtype=np.float64)
    same = "time" not in raw
    t = t_imu if same else np.asarray(raw["time"], dtype=np.float64).reshape(-1) * _factor("time", m.time,
                                                                                            units.get("time", ""), p)
    si = {}
    for ch, a in raw.items():
        if ch == "time":
            continue
        a = np.asarray(a, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != _WIDTH[ch] or a.shape[0] != t.shape[0]:
            raise DataError(f"truth {names[ch]}: shape {a.shape}, expected ({t.shape[0]}, {_WIDTH[ch]})", p)
        si[ch] = a * _factor(ch, getattr(m, ch), units.get(ch, ""), p) if ch != "quat" else a
    ok = np.isfinite(t)
    for a in si.values():
        ok &= np.all(np.isfinite(a), axis=1)
    if ok.sum() < 8:
        raise DataError(f"truth: only {int(ok.sum())} rows with a finite position and attitude (need 8)", p)
    t = t[ok]
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise DataError(f"truth time is not strictly increasing at row {k + 1}", p)
    si = {k: v[ok] for k, v in si.items()}
    q = si["quat"] if m.quat_order == "wxyz" else si["quat"][:, [3, 0, 1, 2]]
    nq = np.linalg.norm(q, axis=1)
    if np.any(np.abs(nq - 1.0) > 0.05):
        raise DataError(f"truth {names['quat']}: quaternions are not unit length (|q| {nq.min():.3g} .. "
                        f"{nq.max():.3g}); check quat_order", p)
    q = q / nq[:, None]
    if m.frame == "ned":
        for ch in ("pos", "vel", "acc"):
            if ch in si:
                si[ch] = si[ch] @ _T.T
        q = matrix_to_quat(_T @ quat_to_matrix(q) @ _FRD)
    return LogTruth(t_s=t, pos_m=si["pos"], quat_wxyz=quat_canonical(q), vel_mps=si.get("vel"),
                    acc_mps2=si.get("acc"), same_clock=same, offset_s=m.offset_s, dropped_rows=int((~ok).sum()),
                    names=names, source=str(p))
