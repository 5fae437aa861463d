"""Truth acceleration, velocity and position of a real flight from 10-Hz GNSS positions.

Pipeline (for :mod:`margnet.io.quadrotor` flights; any ``GnssTruth`` works):

1. **Clock offset.** The IMU and the truth are logged on different clocks (a constant offset per
   recording session, measured -0.7 to +0.4 s on the shared flights). :func:`clock_offset` finds
   the lag that maximises the correlation of the IMU's own roll / pitch with the truth's roll /
   pitch (FRD pitch is minus FLU pitch) over +-``max_lag_s``, at the IMU's sample spacing;
   the peak correlation is reported (0.998-0.9997 on the shared flights).
2. **Smoothing.** Raw second differences of 10-Hz GNSS positions are noise (several m/s^2), so
   each ENU axis of the position goes through a cubic smoothing spline
   (:func:`scipy.interpolate.make_smoothing_spline`) whose penalty puts its -6 dB point at
   ``cutoff_hz`` (``lam = (1 / (2 pi fc))^4 / h`` for samples ``h`` apart). Position, velocity
   and acceleration are the spline and its derivatives at the (shifted) IMU instants.
3. **Error.** With ``cutoff_hz = 0.5`` the horizontal truth acceleration agrees with the IMU's own
   world-frame acceleration, low-passed alike, to r 0.965-0.998 (docs/real.md gives the table and
   the command); vertically the flights barely move and the logged height is quantised to 0.1 m,
   so the vertical truth acceleration carries no information (r ~ 0) and Z is scored on position.
   Estimates are compared with the truth in the same band (:func:`band_limit`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.signal import butter, sosfiltfilt

from margnet.core.errors import ConfigError, DataError
from margnet.core.frames import quat_to_euler


@dataclass
class GnssConfig:
    """Settings of the GNSS truth.

    Attributes
    ----------
    cutoff_hz : float
        -6 dB frequency of the position smoothing spline (Hz).
    max_lag_s : float
        Largest IMU <-> truth clock offset searched (s).
    margin_s : float
        Truth within this of either end of the GNSS span is not used, s: the spline's natural end
        conditions (zero second derivative) bend the acceleration there, by ~3 % 1 s from the end
        at 0.5 Hz, < 1 % after 2 s.
    offset_s : float or None
        A known offset (truth time = IMU time + offset); None estimates it.
    """

    cutoff_hz: float = 0.5
    max_lag_s: float = 1.5
    margin_s: float = 2.0
    offset_s: float | None = None

    def __post_init__(self):
        for k in ("cutoff_hz", "max_lag_s"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"gnss {k} must be a positive number, got {v!r}")
        if not (np.isfinite(self.margin_s) and self.margin_s >= 0):
            raise ConfigError(f"gnss margin_s must be >= 0, got {self.margin_s!r}")
        if self.offset_s is not None and not np.isfinite(self.offset_s):
            raise ConfigError(f"gnss offset_s must be finite, got {self.offset_s!r}")


@dataclass
class FlightTruth:
    """Truth of a flight at the IMU instants (world ENU, SI).

    Attributes
    ----------
    pos_m, vel_mps, acc_mps2 : ndarray, shape (N, 3)
    quat_wxyz : ndarray, shape (N, 4)
        Body FLU -> world ENU (the truth's attitude, interpolated).
    valid : ndarray of bool, shape (N,)
        Inside the GNSS span less ``margin_s`` at both ends.
    offset_s : float
        Truth time = IMU time + ``offset_s``.
    offset_r : float
        Peak attitude correlation of the clock alignment (NaN when the offset was given).
    cutoff_hz : float or None
        Band of the truth acceleration (Hz); None when the log gave its own acceleration.
    meta : dict
        How it was made: clock offset source, smoothing, truth samples, gaps (provenance).
    """

    pos_m: np.ndarray
    vel_mps: np.ndarray
    acc_mps2: np.ndarray
    quat_wxyz: np.ndarray
    valid: np.ndarray
    offset_s: float
    offset_r: float
    cutoff_hz: float | None
    meta: dict = field(default_factory=dict)


def clock_offset(t_imu, imu_roll_pitch_deg, t_truth, truth_roll_pitch_frd_deg,
                 max_lag_s: float = 1.5) -> tuple[float, float]:
    """Lag (s) with truth time = IMU time + lag, maximising the roll / pitch correlation.

    Parameters
    ----------
    t_imu : (N,) s; imu_roll_pitch_deg : (N, 2) roll, pitch of the IMU (FLU, deg)
    t_truth : (M,) s; truth_roll_pitch_frd_deg : (M, 2) roll, pitch of the truth (FRD, deg)
    max_lag_s : float

    Returns
    -------
    lag_s, r : float
        The lag (refined to a fraction of the IMU step by a parabola through the peak) and the
        correlation there.
    """
    t = np.asarray(t_imu, dtype=np.float64)
    a = np.asarray(imu_roll_pitch_deg, dtype=np.float64)
    tt = np.asarray(t_truth, dtype=np.float64)
    b = np.asarray(truth_roll_pitch_frd_deg, dtype=np.float64) * np.array([1.0, -1.0])  # FRD -> FLU pitch
    step = float(np.median(np.diff(t)))
    lags = np.arange(-max_lag_s, max_lag_s + step / 2, step)
    r = np.full(lags.shape, -np.inf)
    for i, lag in enumerate(lags):
        ok = (t + lag >= tt[0]) & (t + lag <= tt[-1])
        if ok.sum() < max(10, t.size // 2):
            continue
        ref = np.concatenate([np.interp(t[ok] + lag, tt, b[:, 0]), np.interp(t[ok] + lag, tt, b[:, 1])])
        x = np.concatenate([a[ok, 0], a[ok, 1]])
        if ref.std() == 0 or x.std() == 0:
            continue
        r[i] = np.corrcoef(x, ref)[0, 1]
    if not np.isfinite(r).any():
        raise DataError("clock offset: the IMU and truth attitudes do not overlap within the lag range")
    k = int(np.argmax(r))
    lag = float(lags[k])
    if 0 < k < lags.size - 1 and np.isfinite(r[k - 1]) and np.isfinite(r[k + 1]):
        den = r[k - 1] - 2 * r[k] + r[k + 1]
        if den < 0:
            lag += float(0.5 * (r[k - 1] - r[k + 1]) / den * step)
    return lag, float(r[k])


def interp_quats(t_src, q_src, t_out) -> np.ndarray:
    """Sign-continuous linear interpolation of quaternions, renormalised (10-Hz attitude is smooth)."""
    q = np.asarray(q_src, dtype=np.float64).copy()
    flip = np.concatenate([[1.0], np.where(np.sum(q[1:] * q[:-1], axis=1) < 0, -1.0, 1.0)])
    q *= np.cumprod(flip)[:, None]
    out = np.stack([np.interp(t_out, t_src, q[:, j]) for j in range(4)], axis=1)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out * np.where(out[:, :1] < 0, -1.0, 1.0)


def flight_truth(marg, truth, cfg: GnssConfig | None = None) -> FlightTruth:
    """The truth of a flight at its IMU instants (see the module docstring).

    Parameters
    ----------
    marg : MargRecord
        The flight's IMU record (``t_s`` on the IMU clock).
    truth : margnet.io.quadrotor.GnssTruth
        Positions (ENU), attitude and the DJI angles on the truth clock; ``truth.meta["imu_euler_deg"]``
        (the IMU's own roll / pitch / yaw) is used for the clock alignment.
    cfg : GnssConfig
    """
    cfg = cfg or GnssConfig()
    t = np.asarray(marg.t_s, dtype=np.float64)
    tt = np.asarray(truth.t_s, dtype=np.float64)
    if tt.size < 8:
        raise DataError(f"{tt.size} truth samples: too few for a smoothing spline", truth.source)
    if cfg.offset_s is None:
        imu_eul = truth.meta.get("imu_euler_deg")
        if imu_eul is None:
            raise DataError("no IMU attitude to align the clocks with; give gnss offset_s", truth.source)
        offset, r = clock_offset(t, np.asarray(imu_eul)[:, :2], tt, truth.euler_frd_deg[:, :2], cfg.max_lag_s)
    else:
        offset, r = float(cfg.offset_s), float("nan")
    pos, vel, acc = spline_truth(t + offset, tt, truth.pos_m, cfg.cutoff_hz)
    valid = (t + offset >= tt[0] + cfg.margin_s) & (t + offset <= tt[-1] - cfg.margin_s)
    quat = interp_quats(tt, truth.quat_wxyz, np.clip(t + offset, tt[0], tt[-1]))
    meta = {"offset_from": "given" if cfg.offset_s is not None else "roll/pitch correlation",
            "smoothing": smoothing_info(cfg, float(np.median(np.diff(tt)))), "truth_samples": int(tt.size)}
    return FlightTruth(pos_m=pos, vel_mps=vel, acc_mps2=acc, quat_wxyz=quat, valid=valid, offset_s=offset,
                       offset_r=r, cutoff_hz=cfg.cutoff_hz, meta=meta)


def smoothing_info(cfg: GnssConfig, step_s: float) -> dict:
    """Provenance of the smoothing-spline truth (method, -6 dB cutoff, penalty, end margin)."""
    return {"method": "cubic smoothing spline per ENU axis (scipy make_smoothing_spline)",
            "cutoff_hz": cfg.cutoff_hz, "lam": spline_lambda(cfg.cutoff_hz, step_s), "margin_s": cfg.margin_s,
            "acc": "second derivative", "vel": "first derivative"}


def spline_lambda(cutoff_hz: float, step_s: float) -> float:
    """Penalty of :func:`scipy.interpolate.make_smoothing_spline` with its -6 dB point at ``cutoff_hz``."""
    return (1.0 / (2.0 * np.pi * cutoff_hz)) ** 4 / step_s


def spline_truth(t_query, t_truth, pos_m, cutoff_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity, acceleration (N, 3) at ``t_query`` (clipped to the truth span) of a cubic
    smoothing spline per axis through ``pos_m`` (M, 3) at ``t_truth`` (-6 dB at ``cutoff_hz``)."""
    tt = np.asarray(t_truth, dtype=np.float64)
    p = np.asarray(pos_m, dtype=np.float64)
    lam = spline_lambda(cutoff_hz, float(np.median(np.diff(tt))))
    tq = np.clip(np.asarray(t_query, dtype=np.float64), tt[0], tt[-1])
    pos, vel, acc = (np.empty((tq.size, 3)) for _ in range(3))
    for j in range(3):
        sp = make_smoothing_spline(tt, p[:, j], lam=lam)
        pos[:, j], vel[:, j], acc[:, j] = sp(tq), sp.derivative(1)(tq), sp.derivative(2)(tq)
    return pos, vel, acc


def band_limit(acc, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """Zero-phase low-pass (Butterworth, order 2, applied forward and back) of ``acc`` (N, k) to the truth band."""
    a = np.asarray(acc, dtype=np.float64)
    if not 0 < cutoff_hz < rate_hz / 2:
        raise ConfigError(f"band limit {cutoff_hz} Hz is outside (0, {rate_hz / 2:g}) Hz")
    sos = butter(2, cutoff_hz / (rate_hz / 2), output="sos")
    return sosfiltfilt(sos, a, axis=0)


def log_flight_truth(marg, lt, cfg: GnssConfig | None = None, imu_quat_wxyz=None) -> FlightTruth:
    """The truth of a generic log (:class:`margnet.io.truth.LogTruth`) at its IMU instants.

    * Clock offset (truth time = IMU time + offset): ``cfg.offset_s``, else the mapping's
      ``offset_s``, else :func:`clock_offset` of the IMU attitude ``imu_quat_wxyz`` (e.g. a 6-axis
      filter's; roll / pitch only, on at most ~100 Hz of it) against the truth's; a truth in the IMU's
      rows whose correlation stays below 0.9 (too little attitude motion to tell) keeps offset 0.
    * With ``gt_acc``: position, velocity and acceleration are the logged ones, linearly
      interpolated (velocity from the position's central differences where ``gt_v`` is missing);
      ``cutoff_hz`` None (full band). Without: the smoothing spline of :func:`spline_truth`
      (``cfg.cutoff_hz``; the logged velocity is then not used, to keep the three consistent).
    * ``valid``: inside the truth's span (less ``cfg.margin_s`` for the spline), and not within a
      gap of the truth (steps over 5 median steps and 0.5 s; extended by the margin).
    """
    cfg = cfg or GnssConfig()
    t = np.asarray(marg.t_s, dtype=np.float64)
    tt = np.asarray(lt.t_s, dtype=np.float64)
    if tt.size < 8:
        raise DataError(f"{tt.size} truth samples: too few", lt.source or None)
    if cfg.offset_s is not None or lt.offset_s is not None:
        offset = float(cfg.offset_s if cfg.offset_s is not None else lt.offset_s)
        r, how = float("nan"), "given" if cfg.offset_s is not None else "mapping offset_s"
    else:
        if imu_quat_wxyz is None:
            raise DataError("no IMU attitude to align the clocks with; give offset_s", lt.source or None)
        stride = max(1, int(marg.rate_hz // 100))
        imu_rp = np.degrees(quat_to_euler(np.asarray(imu_quat_wxyz))[::stride, :2])
        tr_rp = np.degrees(quat_to_euler(lt.quat_wxyz)[:, :2]) * np.array([1.0, -1.0])  # FLU -> FRD pitch
        offset, r = clock_offset(t[::stride], imu_rp, tt, tr_rp, cfg.max_lag_s)
        how = "roll/pitch correlation"
        if lt.same_clock and not r >= 0.9:
            offset, how = 0.0, f"same clock (correlation {r:.3f} too low to estimate)"
    tq = t + offset
    tc = np.clip(tq, tt[0], tt[-1])
    if lt.acc_mps2 is not None:
        def lin(a):
            return np.column_stack([np.interp(tc, tt, a[:, j]) for j in range(a.shape[1])])

        vel_src = lt.vel_mps if lt.vel_mps is not None else np.gradient(lt.pos_m, tt, axis=0)
        pos, vel, acc = lin(lt.pos_m), lin(vel_src), lin(lt.acc_mps2)
        margin, cutoff = 0.0, None
        smoothing = {"method": "logged gt_p / gt_v / gt_acc, linear interpolation",
                     "vel": "gt_v" if lt.vel_mps is not None else "central differences of gt_p"}
    else:
        pos, vel, acc = spline_truth(tq, tt, lt.pos_m, cfg.cutoff_hz)
        margin, cutoff = cfg.margin_s, cfg.cutoff_hz
        smoothing = smoothing_info(cfg, float(np.median(np.diff(tt))))
    valid = (tq >= tt[0] + margin) & (tq <= tt[-1] - margin)
    dt = np.diff(tt)
    gaps = np.flatnonzero(dt > max(5.0 * float(np.median(dt)), 0.5))
    for i in gaps:
        valid &= ~((tq > tt[i] - margin) & (tq < tt[i + 1] + margin))
    quat = interp_quats(tt, lt.quat_wxyz, tc)
    meta = {"offset_from": how, "smoothing": smoothing, "truth_samples": int(tt.size),
            "truth_dropped_rows": int(lt.dropped_rows), "truth_gaps": int(gaps.size), "truth_names": dict(lt.names),
            "same_clock": bool(lt.same_clock)}
    return FlightTruth(pos_m=pos, vel_mps=vel, acc_mps2=acc, quat_wxyz=quat, valid=valid, offset_s=float(offset),
                       offset_r=float(r), cutoff_hz=cutoff, meta=meta)
