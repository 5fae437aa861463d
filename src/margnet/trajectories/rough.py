"""Rough pose estimation of a real log (paper section 2.2, Fig. 5) -> bench trajectory.

Pipeline, all causal except the final trajectory smoothing:

1. **Attitude**: Betaflight's nonlinear complementary filter (Mahony, PI feedback on the
   gravity and heading errors; ``src/main/flight/imu.c`` ``imuMahonyAHRSupdate``) written
   for our ENU world: the accelerometer error is ``a x R^T e_up``, used only while
   ``|a|`` is within ``acc_gate`` g (Betaflight's "accelerometer healthy" 0.9-1.1 g) on
   an accelerometer low-passed at ``acc_lpf_hz`` (Betaflight's ``acc_lpf_hz`` = 10); the
   magnetometer corrects heading only (its world-frame horizontal part is turned to
   magnetic north = world +y, the vertical part ignored, as in Betaflight); the integral
   term freezes above ``spin_rate_limit_dps``. Defaults ``kp`` = 0.25 and ``ki`` = 0 are
   Betaflight's ``dcm_kp`` = 2500 and ``dcm_ki`` = 0 (/10000). Instead of Betaflight's
   10x gain for the first 20 s the filter starts from the attitude of the mean
   accelerometer / magnetometer reading over the first ``init_s`` seconds (TRIAD; yaw = 0
   without a magnetometer). Quaternion update: exact exponential of the corrected mean
   rate over the step (gyro averaged over its two ends).
   When that window is at rest (std of the gyro low-passed at ``rest_lpf_hz`` below
   ``rest_gyro_std_rads``: vibration is not motion) its mean gyro is
   subtracted as bias (``gyro_calib``), as Betaflight's gyro calibration at boot does
   before logging; for a Betaflight log the residual is ~0 and the step changes nothing.
2. **World acceleration** by gravity decomposition: ``a = R(q) f - g e_up`` with ``g``
   the norm of the mean ``f`` over the first ``init_s`` s (``gravity_mps2`` = 0, the default; a
   log starting at rest so calibrates the accelerometer scale along gravity) or a fixed value.
3. **X, Y**: ``a -> integrate -> HP -> v -> integrate -> HP -> p``: each integration is
   trapezoidal and is followed by a first-order high-pass at ``hp_hz`` = 0.03 Hz
   (bilinear Butterworth, causal ``lfilter``), i.e. the high-pass sits on velocity and on
   position, as in Fig. 5. A constant accelerometer bias ``b`` then leaves a bounded
   position offset ``b / (2 pi hp_hz)^2`` instead of the ``b t^2 / 2`` drift.
4. **Z**: with a barometer, ``z = LP(baro) + HP(z_acc)`` with complementary first-order
   filters at ``z_hz`` = 2 Hz (they sum to one exactly) and ``z_acc`` the X/Y-style
   high-passed double integral of the vertical acceleration; without a barometer (e.g.
   BROAD) ``z = z_acc``, the same high-pass approach as X and Y. The barometric altitude
   is taken relative to its mean over the first ``init_s`` seconds.
5. **Trajectory** (:func:`to_trajectory`): ``q_d = [x, y, z, roll, pitch, yaw]`` with
   continuous Euler angles (2 pi unwrapped, and through pitch = +-90 deg by switching to
   the equivalent ``(roll + pi, pi - pitch, yaw + pi)``), low-passed zero-phase at
   ``smooth_hz`` (the bench cannot follow sensor vibration), then a quintic interpolating
   spline (end slopes and curvatures from the data) evaluated at ``out_rate_hz`` (1 kHz,
   the simulator's rate) gives ``q_d`` and consistent ``qd_d``, ``qdd_d`` (derivatives of
   the same spline).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.interpolate import make_interp_spline
from scipy.signal import butter, lfilter, sosfilt, sosfilt_zi, sosfiltfilt

from margnet.core.config import to_dict
from margnet.core.errors import ConfigError, DataError
from margnet.core.frames import (
    GRAVITY_MPS2,
    matrix_to_quat,
    quat_conj,
    quat_from_euler,
    quat_mul,
    quat_rotate,
    quat_to_euler,
)
from margnet.core.records import MargRecord, Trajectory


@dataclass
class RoughConfig:
    """Knobs of the rough pose estimator (units in the names; defaults per the module docstring)."""

    kp: float = 0.25
    ki: float = 0.0
    spin_rate_limit_dps: float = 20.0
    acc_lpf_hz: float = 10.0
    acc_gate: tuple[float, float] = (0.9, 1.1)
    use_mag: bool = True
    use_baro: bool = True
    init_s: float = 0.5
    gyro_calib: bool = True
    rest_gyro_std_rads: float = 0.02
    rest_lpf_hz: float = 5.0
    gravity_mps2: float = 0.0
    hp_hz: float = 0.03
    z_hz: float = 2.0
    out_rate_hz: float = 1000.0
    smooth_hz: float = 20.0

    def __post_init__(self):
        for k in ("kp", "init_s", "hp_hz", "z_hz", "out_rate_hz"):
            if not getattr(self, k) > 0:
                raise ValueError(f"{k} must be positive")
        for k in ("ki", "acc_lpf_hz", "gravity_mps2", "smooth_hz", "spin_rate_limit_dps", "rest_gyro_std_rads",
                  "rest_lpf_hz"):
            if getattr(self, k) < 0:
                raise ValueError(f"{k} must be >= 0")
        if not 0 <= self.acc_gate[0] < self.acc_gate[1]:
            raise ValueError("acc_gate must be (low, high) in g with 0 <= low < high")


@dataclass
class RoughResult:
    """Rough pose of a log on a uniform grid at the log's rate (world ENU, body FLU)."""

    t_s: np.ndarray  # (N,) from 0
    quat_wxyz: np.ndarray  # (N, 4) body -> world
    euler_rad: np.ndarray  # (N, 3) continuous [roll, pitch, yaw]
    acc_world_mps2: np.ndarray  # (N, 3) gravity removed
    vel_mps: np.ndarray  # (N, 3)
    pos_m: np.ndarray  # (N, 3)
    rate_hz: float
    meta: dict = field(default_factory=dict)


# --- attitude ---------------------------------------------------------------------------
@njit(cache=True)
def _mahony_kernel(dt, gyr, acc_f, acc_ok, mag, use_mag, q0, kp, ki, spin_limit):  # pragma: no cover - numba
    n = gyr.shape[0]
    out = np.empty((n, 4))
    w, x, y, z = q0[0], q0[1], q0[2], q0[3]
    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = w, x, y, z
    ix = iy = iz = 0.0
    for i in range(1, n):
        # mean rate over the step (Betaflight integrates the gyro average since the last update)
        gx = 0.5 * (gyr[i - 1, 0] + gyr[i, 0])
        gy = 0.5 * (gyr[i - 1, 1] + gyr[i, 1])
        gz = 0.5 * (gyr[i - 1, 2] + gyr[i, 2])
        # third row of R (body -> world): the world up axis seen in the body frame
        r20 = 2.0 * (x * z - w * y)
        r21 = 2.0 * (y * z + w * x)
        r22 = 1.0 - 2.0 * (x * x + y * y)
        ex = ey = ez = 0.0
        if use_mag:
            mx, my, mz = mag[i, 0], mag[i, 1], mag[i, 2]
            mn = np.sqrt(mx * mx + my * my + mz * mz)
            if mn > 0.0:
                mx /= mn
                my /= mn
                mz /= mn
                hx = (1.0 - 2.0 * (y * y + z * z)) * mx + 2.0 * (x * y - w * z) * my + 2.0 * (x * z + w * y) * mz
                hy = 2.0 * (x * y + w * z) * mx + (1.0 - 2.0 * (x * x + z * z)) * my + 2.0 * (y * z - w * x) * mz
                bx = np.sqrt(hx * hx + hy * hy)
                # (h x north)_z * |h_h| with north = +y in ENU (Betaflight: -(hy * bx) with north = +x, NWU)
                ez_ef = hx * bx
                ex += r20 * ez_ef
                ey += r21 * ez_ef
                ez += r22 * ez_ef
        if acc_ok[i]:
            ax, ay, az = acc_f[i, 0], acc_f[i, 1], acc_f[i, 2]
            an = np.sqrt(ax * ax + ay * ay + az * az)
            ax /= an
            ay /= an
            az /= an
            ex += ay * r22 - az * r21
            ey += az * r20 - ax * r22
            ez += ax * r21 - ay * r20
        h = dt[i]
        if ki > 0.0:
            if np.sqrt(gx * gx + gy * gy + gz * gz) < spin_limit:
                ix += ki * ex * h
                iy += ki * ey * h
                iz += ki * ez * h
        gx += kp * ex + ix
        gy += kp * ey + iy
        gz += kp * ez + iz
        # q <- q (x) exp(omega dt / 2), exact for a constant rate over the step
        ang = np.sqrt(gx * gx + gy * gy + gz * gz) * h
        if ang > 1e-12:
            s = np.sin(0.5 * ang) / (ang / h)
            dw, dx, dy, dz = np.cos(0.5 * ang), gx * s, gy * s, gz * s
        else:
            dw, dx, dy, dz = 1.0, 0.5 * gx * h, 0.5 * gy * h, 0.5 * gz * h
        w, x, y, z = (w * dw - x * dx - y * dy - z * dz, w * dx + x * dw + y * dz - z * dy,
                      w * dy - x * dz + y * dw + z * dx, w * dz + x * dy - y * dx + z * dw)
        nq = np.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / nq, x / nq, y / nq, z / nq
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = w, x, y, z
    return out


def initial_attitude(acc_mps2, mag_uT=None) -> np.ndarray:
    """Body-to-world quaternion from a specific-force (and field) reading at rest (TRIAD).

    Up is along ``acc``; with ``mag`` the horizontal field points to world +y (magnetic
    north); without it yaw = 0.
    """
    a = np.asarray(acc_mps2, dtype=float)
    up = a / np.linalg.norm(a)
    if mag_uT is not None and np.linalg.norm(np.cross(mag_uT, up)) > 1e-9 * np.linalg.norm(mag_uT):
        east = np.cross(mag_uT, up)
        east /= np.linalg.norm(east)
        north = np.cross(up, east)
        return matrix_to_quat(np.vstack([east, north, up]))
    roll = np.arctan2(up[1], up[2])
    pitch = np.arctan2(-up[0], np.hypot(up[1], up[2]))
    return quat_from_euler([roll, pitch, 0.0])


def mahony_attitude(marg: MargRecord, cfg: RoughConfig | None = None, q0=None) -> np.ndarray:
    """Betaflight-style Mahony attitude (body -> world ENU quaternions, (N,4)) of a MARG record."""
    cfg = cfg or RoughConfig()
    t = np.asarray(marg.t_s, dtype=float)
    fs = 1.0 / float(np.median(np.diff(t)))
    acc = np.ascontiguousarray(marg.acc_mps2, dtype=float)
    acc_f = acc
    if 0 < cfg.acc_lpf_hz < 0.45 * fs:
        sos = butter(2, cfg.acc_lpf_hz, fs=fs, output="sos")
        # start the filter in steady state on the first sample so it does not ring up from zero
        zi = sosfilt_zi(sos)[:, :, None] * acc[0][None, None, :]
        acc_f, _ = sosfilt(sos, acc, axis=0, zi=zi)
    acc_f = np.ascontiguousarray(acc_f)
    g_norm = np.linalg.norm(acc_f, axis=1) / GRAVITY_MPS2
    acc_ok = (g_norm > cfg.acc_gate[0]) & (g_norm < cfg.acc_gate[1])
    use_mag = bool(cfg.use_mag and marg.mag_uT is not None)
    mag = np.ascontiguousarray(marg.mag_uT if use_mag else np.zeros((t.size, 3)), dtype=float)
    if q0 is None:
        n0 = _init_count(t, cfg.init_s)
        q0 = initial_attitude(acc[:n0].mean(0), mag[:n0].mean(0) if use_mag else None)
    dt = np.concatenate([[0.0], np.diff(t)])
    return _mahony_kernel(dt, np.ascontiguousarray(marg.gyr_rads, dtype=float), acc_f, acc_ok, mag, use_mag,
                          np.asarray(q0, dtype=float), float(cfg.kp), float(cfg.ki),
                          float(np.deg2rad(cfg.spin_rate_limit_dps)))


def _init_count(t: np.ndarray, init_s: float) -> int:
    return int(max(1, np.searchsorted(t, t[0] + init_s)))


# --- integration ------------------------------------------------------------------------
def hp_integrate(x, fs: float, fc: float) -> np.ndarray:
    """Trapezoidal integral of ``x`` followed by a causal first-order high-pass at ``fc`` Hz.

    ``T/2 (1 + z^-1) / (1 - z^-1)`` times the bilinear high-pass ``c (1 - z^-1) / (1 + a1 z^-1)``
    cancels the integrator pole, leaving the stable leaky integrator
    ``c T/2 (1 + z^-1) / (1 + a1 z^-1)`` (no growing intermediate signal). Zero initial state.
    """
    b_hp, a_hp = butter(1, fc, btype="highpass", fs=fs)
    c = b_hp[0]
    return lfilter([c / (2.0 * fs), c / (2.0 * fs)], a_hp, np.asarray(x, dtype=float), axis=0)


def complementary(low_src, high_src, fs: float, fc: float) -> np.ndarray:
    """``LP(low_src) + HP(high_src)``: first-order bilinear pair at ``fc`` Hz that sums to one exactly."""
    b_lp, a_lp = butter(1, fc, btype="lowpass", fs=fs)
    b_hp, a_hp = butter(1, fc, btype="highpass", fs=fs)
    return lfilter(b_lp, a_lp, np.asarray(low_src, dtype=float)) + lfilter(b_hp, a_hp, np.asarray(high_src,
                                                                                                  dtype=float))


def highpass2(x, fs: float, fc: float) -> np.ndarray:
    """The transfer the X/Y chain applies to true position: two causal first-order high-passes at ``fc``.

    ``HP(int HP(int a)) = HP(HP(p))`` for ``a = p''``: use it to compare a rough position with
    the truth filtered the same way.
    """
    b, a = butter(1, fc, btype="highpass", fs=fs)
    return lfilter(b, a, lfilter(b, a, np.asarray(x, dtype=float), axis=0), axis=0)


# --- euler ------------------------------------------------------------------------------
@njit(cache=True)
def _continuous_euler_kernel(e):  # pragma: no cover - numba
    n = e.shape[0]
    out = np.empty_like(e)
    two_pi = 2.0 * np.pi
    out[0] = e[0]
    for i in range(1, n):
        best = 1e300
        br = bp = by = 0.0
        for alt in range(2):
            if alt == 0:
                r, p, y = e[i, 0], e[i, 1], e[i, 2]
            else:
                # the same rotation: Rz(y + pi) Ry(pi - p) Rx(r + pi) = Rz(y) Ry(p) Rx(r)
                r, p, y = e[i, 0] + np.pi, np.pi - e[i, 1], e[i, 2] + np.pi
            r += two_pi * np.round((out[i - 1, 0] - r) / two_pi)
            p += two_pi * np.round((out[i - 1, 1] - p) / two_pi)
            y += two_pi * np.round((out[i - 1, 2] - y) / two_pi)
            d = (r - out[i - 1, 0]) ** 2 + (p - out[i - 1, 1]) ** 2 + (y - out[i - 1, 2]) ** 2
            if d < best:
                best, br, bp, by = d, r, p, y
        if abs(np.cos(bp)) < 1e-7:
            # gimbal lock: only yaw - roll (pitch +pi/2) or yaw + roll (-pi/2) is defined; keep roll
            sgn = 1.0 if np.sin(bp) > 0 else -1.0
            by += sgn * (out[i - 1, 0] - br)
            br = out[i - 1, 0]
        out[i, 0], out[i, 1], out[i, 2] = br, bp, by
    return out


def continuous_euler(quat_wxyz) -> np.ndarray:
    """ZYX Euler angles ``[roll, pitch, yaw]`` (rad) of a quaternion sequence, continuous in time.

    Each sample picks, among the two Euler triples of the rotation and their 2 pi shifts,
    the one nearest the previous sample, so flips and loops give smooth angles (pitch may
    leave [-pi/2, pi/2]); ``frames.quat_from_euler`` of the result gives back the rotations.
    """
    e = np.ascontiguousarray(quat_to_euler(quat_wxyz), dtype=float)
    return _continuous_euler_kernel(e)


# --- estimator --------------------------------------------------------------------------
def uniform(marg: MargRecord, rtol: float = 1e-3) -> MargRecord:
    """The record on a uniform grid at its median rate (linear interpolation) unless already uniform."""
    t = np.asarray(marg.t_s, dtype=float)
    dt = np.diff(t)
    med = float(np.median(dt))
    if np.max(np.abs(dt - med)) <= rtol * med:
        return marg
    tu = t[0] + np.arange(int(np.floor((t[-1] - t[0]) / med)) + 1) * med

    def interp(a):
        if a is None:
            return None
        a = np.asarray(a, dtype=float)
        return np.interp(tu, t, a) if a.ndim == 1 else np.column_stack([np.interp(tu, t, c) for c in a.T])

    return MargRecord(t_s=tu, acc_mps2=interp(marg.acc_mps2), gyr_rads=interp(marg.gyr_rads),
                      mag_uT=interp(marg.mag_uT), rate_hz=1.0 / med, baro_m=interp(marg.baro_m),
                      source=marg.source)


def rough_estimate(marg: MargRecord, cfg: RoughConfig | None = None) -> RoughResult:
    """Rough attitude, velocity and position of a MARG log (section 2.2, Fig. 5).

    Parameters
    ----------
    marg : MargRecord
        Validated SI / FLU log (any rate; resampled to a uniform grid if it jitters).
    cfg : RoughConfig, optional

    Returns
    -------
    RoughResult
        On the uniform grid, time from 0; ``meta`` records the z mode and gravity used.
    """
    cfg = cfg or RoughConfig()
    if marg.n < 10:
        raise DataError(f"log holds only {marg.n} samples", marg.source or None)
    m = uniform(marg)
    t = np.asarray(m.t_s, dtype=float)
    fs = 1.0 / float(np.median(np.diff(t)))
    if cfg.hp_hz >= 0.5 * fs or cfg.z_hz >= 0.5 * fs:
        raise ConfigError(f"hp_hz / z_hz must be below the Nyquist rate {fs / 2:.4g} Hz")
    n0 = _init_count(t, cfg.init_s)
    bias = None
    if cfg.gyro_calib and n0 >= 10:
        g0 = np.asarray(m.gyr_rads[:n0], dtype=float)
        g_test = g0
        if 0 < cfg.rest_lpf_hz < 0.25 * fs and n0 > 30:
            # rest = no body motion: motor vibration (tens to hundreds of Hz, zero mean) is not motion,
            # so the test looks at the low-passed rate; the bias is still the raw mean
            g_test = sosfiltfilt(butter(2, cfg.rest_lpf_hz, fs=fs, output="sos"), g0, axis=0)
        if float(np.max(np.std(g_test, axis=0))) < cfg.rest_gyro_std_rads:
            bias = g0.mean(axis=0)
            m = MargRecord(t_s=m.t_s, acc_mps2=m.acc_mps2, gyr_rads=m.gyr_rads - bias, mag_uT=m.mag_uT,
                           rate_hz=m.rate_hz, baro_m=m.baro_m, source=m.source)
    q = mahony_attitude(m, cfg)
    # |mean f|, not mean |f|: zero-mean vibration at rest (a drone's motors) would bias the mean of the
    # norms upwards by ~A^2 / 4g (0.2 m/s^2 for 3 m/s^2), which the high-passes turn into a 1 m/s drift
    g = cfg.gravity_mps2 if cfg.gravity_mps2 > 0 else float(np.linalg.norm(np.mean(m.acc_mps2[:n0], axis=0)))
    a = quat_rotate(q, m.acc_mps2)
    a[:, 2] -= g
    v = hp_integrate(a, fs, cfg.hp_hz)
    p = hp_integrate(v, fs, cfg.hp_hz)
    use_baro = bool(cfg.use_baro and m.baro_m is not None)
    if use_baro:
        # reference altitude: mean over the initial window, not one (noisy) sample
        baro = np.asarray(m.baro_m, dtype=float) - float(np.mean(m.baro_m[:n0]))
        p[:, 2] = complementary(baro, p[:, 2], fs, cfg.z_hz)
        # d/dt of the same complementary estimate (LTI filters commute with d/dt)
        v[:, 2] = complementary(np.gradient(baro, t), v[:, 2], fs, cfg.z_hz)
    meta = {"z_mode": "baro-complementary" if use_baro else "highpass", "gravity_mps2": g,
            "gyro_bias_rads": None if bias is None else [float(b) for b in bias],
            "input_rate_hz": float(marg.rate_hz), "rate_hz": fs, "t0_s": float(t[0]),
            "has_mag": m.mag_uT is not None, "used_mag": bool(cfg.use_mag and m.mag_uT is not None),
            "has_baro": m.baro_m is not None, "source": m.source}
    return RoughResult(t_s=t - t[0], quat_wxyz=q, euler_rad=continuous_euler(q), acc_world_mps2=a, vel_mps=v,
                       pos_m=p, rate_hz=fs, meta=meta)


def to_trajectory(res: RoughResult, cfg: RoughConfig | None = None, name: str = "rough",
                  kind: str = "rough") -> Trajectory:
    """Bench trajectory at ``cfg.out_rate_hz`` from a rough estimate (see module docstring, step 5)."""
    cfg = cfg or RoughConfig()
    q = np.column_stack([res.pos_m, res.euler_rad])
    fs = res.rate_hz
    if 0 < cfg.smooth_hz < 0.45 * fs and q.shape[0] > 30:
        q = sosfiltfilt(butter(2, cfg.smooth_hz, fs=fs, output="sos"), q, axis=0)
    t = res.t_s
    if t.size > 5:
        # end conditions from the data's own slopes: the default (not-a-knot-like) quintic
        # swings its second derivative over the last samples
        d1 = np.gradient(q, t, axis=0, edge_order=2)
        d2 = np.gradient(d1, t, axis=0, edge_order=2)
        spl = make_interp_spline(t, q, k=5, bc_type=([(1, d1[0]), (2, d2[0])], [(1, d1[-1]), (2, d2[-1])]))
    else:
        spl = make_interp_spline(t, q, k=1)
    n = int(np.floor(t[-1] * cfg.out_rate_hz + 1e-9)) + 1
    tt = np.arange(n) / cfg.out_rate_hz
    meta = dict(res.meta)
    meta.update({"rough_config": to_dict(cfg), "smooth_hz": cfg.smooth_hz})
    return Trajectory(name=name, kind=kind, rate_hz=float(cfg.out_rate_hz), t_s=tt, q_d=spl(tt),
                      qd_d=spl(tt, 1), qdd_d=spl(tt, 2), meta=meta)


def rough_trajectory(marg: MargRecord, cfg: RoughConfig | None = None, name: str = "rough"):
    """``(Trajectory, RoughResult)`` of a log: :func:`rough_estimate` then :func:`to_trajectory`."""
    cfg = cfg or RoughConfig()
    res = rough_estimate(marg, cfg)
    return to_trajectory(res, cfg, name), res



# --- comparison helpers (Fig. 7, validation on BROAD) -----------------------------------
def yaw_offset(quat_est, quat_ref) -> float:
    """Mean heading offset (rad) taking estimated world axes to the reference's, over finite samples.

    The rough estimate's world has +y at magnetic north (or the initial heading without a
    magnetometer); an optical reference has its own; positions are compared after
    rotating the estimate by this offset about z.
    """
    ok = np.all(np.isfinite(quat_ref), axis=1) & np.all(np.isfinite(quat_est), axis=1)
    d = quat_to_euler(quat_mul(quat_ref[ok], quat_conj(quat_est[ok])))[:, 2]
    return float(np.angle(np.mean(np.exp(1j * d))))


def compare_positions(pos_a, pos_b, mask=None) -> dict:
    """Pearson r per axis and over the three axes concatenated (A), RMS difference (m), sample count.

    ``mask`` (bool, (N,)) selects samples; rows with NaN in either input are dropped.
    """
    a = np.asarray(pos_a, dtype=float)
    b = np.asarray(pos_b, dtype=float)
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    a, b = a[ok], b[ok]
    out = {"r": {}, "rms_m": {}, "n": int(ok.sum())}
    for k, ax in enumerate("XYZ"):
        out["r"][ax] = float(np.corrcoef(a[:, k], b[:, k])[0, 1])
        out["rms_m"][ax] = float(np.sqrt(np.mean((a[:, k] - b[:, k]) ** 2)))
    out["r"]["A"] = float(np.corrcoef(a.ravel(), b.ravel())[0, 1])
    out["rms_m"]["A"] = float(np.sqrt(np.mean((a - b) ** 2)))
    return out
