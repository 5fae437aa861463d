"""Real quadrotor flights with GNSS truth: the layout of ``../shared/data/quadrotor/horizontal``.

Source: D. Hurwitz, I. Klein, "Quadrotor Dead Reckoning with Multiple Inertial Sensors",
arXiv:2310.13452, 2023 (CC BY 4.0). A flight is a folder ``path_NN/`` holding

* ``IMU_1.csv``: ``time`` (s), ``Euler_X/Y/Z`` (the IMU's own roll/pitch/yaw, deg, ZYX, z up),
  ``Acc_X/Y/Z`` (specific force, m/s^2, sensor frame ~ FLU), ``Gyr_X/Y/Z`` (deg/s); ~120 Hz,
  no magnetometer;
* ``GT.csv``: 10 Hz DJI flight log: ``time`` (s), ``North``, ``East``, ``Down`` (m from the
  start point), ``height_above_takeoff(meters)``, ``roll/pitch/compass_heading`` (deg, DJI's
  NED / FRD convention), ``speed(m/s)``, ``distance(meters)``.

:func:`read_flight` converts to margnet's frames and units: gyro to rad/s, the truth position
to world ENU (``x = East, y = North, z = -Down``), the truth attitude to a body FLU -> world ENU
quaternion. The IMU and the truth clocks are *not* aligned (a constant offset per recording
session, up to ~0.7 s); :mod:`margnet.real.gnss` estimates it from the data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from margnet.core.errors import DataError
from margnet.core.frames import quat_canonical, quat_from_euler
from margnet.core.records import MargRecord
from margnet.io.generic import check_line_end, loadtxt
from margnet.io.limits import PlausibilityLimits

IMU_FILE = "IMU_1.csv"
GT_FILE = "GT.csv"
IMU_COLUMNS = ("time", "Euler_X", "Euler_Y", "Euler_Z", "Acc_X", "Acc_Y", "Acc_Z", "Gyr_X", "Gyr_Y", "Gyr_Z")
GT_COLUMNS = ("time", "North", "East", "Down", "roll(degrees)", "pitch(degrees)", "compass_heading(degrees)")
_LIMITS = PlausibilityLimits()
#: per-sample plausible ranges in the files' units: column -> (largest |value|, unit, what it stands for)
IMU_RANGES = {**{f"Acc_{a}": (_LIMITS.acc_mps2, "m/s^2", "2 x a 16 g sensor's full scale") for a in "XYZ"},
              **{f"Gyr_{a}": (math.degrees(_LIMITS.gyr_rads), "deg/s", "1.5 x a 4000 deg/s gyro's full scale")
                 for a in "XYZ"}}
GT_RANGES = {**{c: (1e5, "m", "100 km from the start point") for c in ("North", "East", "Down")},
             **{c: (360.0, "deg", "a full turn") for c in ("roll(degrees)", "pitch(degrees)",
                                                            "compass_heading(degrees)")}}


@dataclass
class GnssTruth:
    """Truth of a flight as logged (10 Hz), in margnet's frames.

    Attributes
    ----------
    t_s : ndarray, shape (M,)
        Truth clock (s).
    pos_m : ndarray, shape (M, 3)
        World ENU position from the start point (m); quantised to 0.1 m vertically.
    quat_wxyz : ndarray, shape (M, 4)
        Body FLU -> world ENU attitude from DJI's roll, pitch, compass heading.
    euler_frd_deg : ndarray, shape (M, 3)
        DJI roll, pitch, heading as logged (deg, NED / FRD), for the clock alignment.
    source : str
    """

    t_s: np.ndarray
    pos_m: np.ndarray
    quat_wxyz: np.ndarray
    euler_frd_deg: np.ndarray
    source: str = ""
    meta: dict = field(default_factory=dict)


def repair_time(cols: dict[str, np.ndarray], max_fill: int = 3,
                max_drop: int = 3) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Drop rows whose time does not advance, fill short gaps; counts of each repair.

    Real logs carry such glitches (``path_13`` of the shared flights has a repeated time stamp on a
    garbled row right after a lost sample). Rows whose ``time`` is not after the last kept row are
    dropped, up to ``max_drop`` in a row (more is a clock reset or rows out of order: an error); a
    gap of up to ``max_fill`` missing samples (at the median step) is filled by linear
    interpolation of every column; a longer gap is an error.
    """
    t = cols["time"]
    keep = np.ones(t.size, dtype=bool)
    last, run = t[0], 0
    for i in range(1, t.size):  # sequential: one bad row must not drop the rows after it
        if t[i] <= last:
            keep[i] = False
            run += 1
            if run > max_drop:
                k = i - run + 1
                raise DataError(f"time goes back at sample {k} ({t[k - 1]:.6g} -> {t[k]:.6g} s) and stays behind "
                                f"for more than {max_drop} samples (a clock reset or rows out of order)")
        else:
            last, run = t[i], 0
    cols = {k: v[keep] for k, v in cols.items()}
    t = cols["time"]
    step = float(np.median(np.diff(t)))
    n_miss = np.rint(np.diff(t) / step).astype(int) - 1
    if (n_miss > max_fill).any():
        k = int(np.argmax(n_miss > max_fill))
        raise DataError(f"a gap of {n_miss[k]} samples after time {t[k]:.6g} s (more than {max_fill} to fill)")
    filled = int(n_miss[n_miss > 0].sum())
    if filled:
        t_new = np.concatenate([t[:1]] + [t[i] + step * np.arange(1, m + 2) if m > 0 else t[i + 1:i + 2]
                                          for i, m in enumerate(n_miss)])
        t_new[np.concatenate([[0], np.cumsum(n_miss + 1)])] = t  # the kept rows keep their exact times
        cols = {k: (t_new if k == "time" else np.interp(t_new, t, v)) for k, v in cols.items()}
    return cols, {"dropped_rows": int((~keep).sum()), "filled_samples": filled}


def _rows(n: int) -> str:
    return f"{n} such row{'s' if n != 1 else ''}"


def _repaired(path: Path, need: tuple[str, ...], max_fill: int, ranges: dict[str, tuple[float, str, str]]):
    cols = _read_csv(path, need)
    for c, (lim, unit, why) in ranges.items():
        bad = np.abs(cols[c]) > lim
        if bad.any():
            i = int(np.argmax(bad))
            raise DataError(f"{c} = {cols[c][i]:.4g} {unit} in line {i + 2} (time {cols['time'][i]:.6g} s) is outside "
                            f"the plausible range ±{lim:.4g} {unit} ({why}); {_rows(int(bad.sum()))} in all", path)
    try:
        return repair_time(cols, max_fill)
    except DataError as e:
        raise DataError(str(e), path) from None


def _read_csv(path: Path, need: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Columns of a CSV with a header row (names stripped), as float64 arrays; DataError on anything off."""
    if not path.is_file():
        raise DataError("file not found", path)
    check_line_end(path)
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            header = [h.strip() for h in fh.readline().split(",")]
            data = loadtxt(fh, delimiter=",", ndmin=2, usecols=range(len(header)))
    except ValueError as e:
        raise DataError(f"not a numeric CSV table ({e})", path) from None
    missing = [c for c in need if c not in header]
    if missing:
        raise DataError(f"missing column {missing[0]!r} (columns: {', '.join(header)})", path)
    if data.shape[0] < 2:
        raise DataError(f"{data.shape[0]} data rows, need at least 2", path)
    cols = {c: data[:, header.index(c)] for c in need}
    for c, v in cols.items():
        bad = ~np.isfinite(v)
        if bad.any():
            raise DataError(f"column {c!r} holds a non-finite value at row {int(np.argmax(bad)) + 2}", path)
    return cols


def frd_ned_to_quat(roll_deg, pitch_deg, heading_deg) -> np.ndarray:
    """Body FLU -> world ENU quaternion from roll, pitch, heading of a FRD body in NED (deg).

    ``R_enu_flu = T R_ned_frd T'`` with ``T`` swapping N/E and negating D, ``T' = diag(1, -1, -1)``;
    for ZYX angles this is roll ``phi``, pitch ``-theta`` and yaw ``pi/2 - psi`` in ENU / FLU.
    """
    rpy = np.stack([np.radians(roll_deg), -np.radians(pitch_deg), np.pi / 2 - np.radians(heading_deg)], axis=1)
    return quat_canonical(quat_from_euler(rpy))


def is_flight_dir(path) -> bool:
    """True for a folder in the layout of ``quadrotor/horizontal/path_NN`` (``IMU_1.csv`` + ``GT.csv``)."""
    p = Path(path)
    return p.is_dir() and (p / IMU_FILE).is_file() and (p / GT_FILE).is_file()


def list_flights(root) -> list[Path]:
    """Flight folders under ``root`` (``root`` itself when it is one), sorted by name."""
    root = Path(root)
    if is_flight_dir(root):
        return [root]
    if not root.is_dir():
        raise DataError("not a folder of flights", root)
    out = sorted(p for p in root.iterdir() if is_flight_dir(p))
    if not out:
        raise DataError(f"no flight folders ({IMU_FILE} + {GT_FILE}) inside", root)
    return out


def read_flight(path) -> tuple[MargRecord, GnssTruth]:
    """One flight: IMU readings (SI, body FLU, no magnetometer) and its GNSS truth (ENU).

    Parameters
    ----------
    path : str or Path
        A ``path_NN`` folder.

    Returns
    -------
    marg : MargRecord
        ``acc_mps2`` (m/s^2), ``gyr_rads`` (rad/s), ``mag_uT`` None; the IMU clock; ``rate_hz`` the
        median rate.
    truth : GnssTruth
        The truth on its own clock (see :mod:`margnet.real.gnss` for the alignment).

    Raises
    ------
    DataError
        One line naming the file: a missing column, a non-numeric or non-finite value, a file cut
        short inside a row, time that goes back for more than a few rows or leaves a gap, a value
        outside :data:`IMU_RANGES` / :data:`GT_RANGES` (sensor full scales, 100 km, a full turn;
        column, line and time given), a median ``|acc|`` far from 1 g.
    """
    p = Path(path)
    if not is_flight_dir(p):
        raise DataError(f"not a flight folder (needs {IMU_FILE} and {GT_FILE})", p)
    imu, repairs = _repaired(p / IMU_FILE, IMU_COLUMNS, max_fill=3, ranges=IMU_RANGES)
    gt, gt_repairs = _repaired(p / GT_FILE, GT_COLUMNS, max_fill=0, ranges=GT_RANGES)
    t = imu["time"]
    acc = np.stack([imu["Acc_X"], imu["Acc_Y"], imu["Acc_Z"]], axis=1)
    gyr = np.radians(np.stack([imu["Gyr_X"], imu["Gyr_Y"], imu["Gyr_Z"]], axis=1))
    g_med = float(np.median(np.linalg.norm(acc, axis=1)))
    if not 5.0 < g_med < 15.0:
        raise DataError(f"median |acc| is {g_med:.3g}, not ~9.8 m/s^2 (wrong units or column)", p / IMU_FILE)
    rate = 1.0 / float(np.median(np.diff(t)))
    marg = MargRecord(t_s=t - t[0], acc_mps2=acc, gyr_rads=gyr, mag_uT=None, rate_hz=rate, source=str(p / IMU_FILE))
    pos = np.stack([gt["East"], gt["North"], -gt["Down"]], axis=1)
    eul = np.stack([gt["roll(degrees)"], gt["pitch(degrees)"], gt["compass_heading(degrees)"]], axis=1)
    truth = GnssTruth(t_s=gt["time"] - imu["time"][0], pos_m=pos, quat_wxyz=frd_ned_to_quat(*eul.T),
                      euler_frd_deg=eul, source=str(p / GT_FILE),
                      meta={"imu_euler_deg": np.stack([imu["Euler_X"], imu["Euler_Y"], imu["Euler_Z"]], axis=1),
                            "imu_repairs": repairs, "truth_repairs": gt_repairs})
    return marg, truth
