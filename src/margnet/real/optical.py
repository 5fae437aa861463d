"""True acceleration from optical motion capture (BROAD ``opt_pos``): the ground truth of real trials.

Pipeline, at the NN rate of a :class:`margnet.dataset.Resampler` (the one the sensors go through):

1. **Gaps.** Rows of ``opt_pos`` (``opt_quat``) with NaN are lost markers. They are filled by
   shape-preserving cubic interpolation (PCHIP; quaternions: sign-continuous linear
   interpolation, renormalised) only so that the filters below can run; every output sample
   whose filter support touches a filled raw sample is marked invalid (``valid`` False) and
   never reaches a metric.
2. **Rate.** The filled position goes through the sensors' resampler (BROAD: polyphase 7/20,
   a zero-phase FIR reaching +-10 output samples = 0.1 s; integer decimation: sampled).
3. **Derivatives.** A Savitzky-Golay fit (order ``sg_order`` = 5 over ``sg_window_s`` = 0.15 s,
   i.e. 15 samples at 100 Hz, ``scipy.signal.savgol_filter``) gives position, velocity and
   acceleration (its second derivative). The second-derivative filter factors exactly as
   ``c2 = g * D2`` with ``D2`` the central second difference ``[1, -2, 1] / T^2``: ``g`` is a
   symmetric low-pass FIR (13 taps, unit DC gain) -- the *band* of the truth. At 100 Hz it is
   -3 dB at 9.9 Hz (-1 dB at 7.4 Hz, :func:`band_cutoff_hz`); above that band the optical
   noise, differentiated twice, would swamp the signal. :func:`band_limit` applies the
   same ``g`` to any estimate, so estimate and truth are compared in the same band (the
   remaining mismatch is ``D2`` vs a true second derivative: 1 - sinc^2(f T), 0.7 % at 4.5 Hz).
4. **World frame.** BROAD's ``opt_pos`` / ``opt_quat`` are in the magnetic ENU frame of the IMU
   (the filters' frame): no rotation is applied. :func:`imu_world_acceleration` checks this:
   ``R(opt_quat) f - g e_z`` from the IMU's own accelerometer, band-limited alike, agrees with
   the optical acceleration to r >= 0.99 per axis on the translation trials (docs/real.md).
   The residual on rotation trials (r 0.93-0.98) is the lever arm between the accelerometer
   and the marker-body origin (centripetal and tangential terms), which is not modelled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.signal import deconvolve, freqz, savgol_coeffs, savgol_filter

from margnet.core.errors import ConfigError, DataError
from margnet.core.frames import GRAVITY_MPS2, quat_canonical, quat_rotate


@dataclass
class OpticalConfig:
    """Smoothing of optical positions (s, samples at the NN rate)."""

    sg_window_s: float = 0.15
    sg_order: int = 5

    def __post_init__(self):
        if not self.sg_window_s > 0:
            raise ValueError("sg_window_s must be positive")
        if self.sg_order < 2:
            raise ValueError("sg_order must be >= 2 (the acceleration is its second derivative)")

    def window(self, rate_hz: float) -> int:
        """Odd window length (samples) at ``rate_hz``; ConfigError when it cannot hold the polynomial."""
        w = int(round(self.sg_window_s * rate_hz))
        w += 1 - w % 2
        if w <= self.sg_order + 1:
            raise ConfigError(f"optical sg_window_s {self.sg_window_s} s is {w} samples at {rate_hz:g} Hz, "
                              f"too short for order {self.sg_order}")
        return w


def band_fir(rate_hz: float, cfg: OpticalConfig | None = None) -> np.ndarray:
    """The truth's band: FIR ``g`` with ``savgol_coeffs(deriv=2) = g * [1, -2, 1] rate^2`` (unit DC gain)."""
    cfg = cfg or OpticalConfig()
    w = cfg.window(rate_hz)
    c2 = savgol_coeffs(w, cfg.sg_order, deriv=2, delta=1.0 / rate_hz, use="conv")
    g, rem = deconvolve(c2, np.array([1.0, -2.0, 1.0]) * rate_hz**2)
    # c2 annihilates constants and lines, so (1 - z^-1)^2 divides it exactly
    assert np.max(np.abs(rem)) <= 1e-9 * np.max(np.abs(c2)), "Savitzky-Golay second derivative not divisible"
    return g


def band_cutoff_hz(rate_hz: float, cfg: OpticalConfig | None = None, db: float = -3.0) -> float:
    """Frequency (Hz) where the truth's band :func:`band_fir` first falls ``db`` below DC."""
    g = band_fir(rate_hz, cfg)
    f, h = freqz(g, worN=8192, fs=rate_hz)
    mag = 20 * np.log10(np.maximum(np.abs(h) / abs(h[0]), 1e-12))
    k = int(np.argmax(mag < db))
    return float(f[k])


def band_limit(x, rate_hz: float, cfg: OpticalConfig | None = None) -> np.ndarray:
    """``x`` (N, ...) through the truth's band (zero phase); the first and last ``len(g) // 2`` rows are edge-biased."""
    g = band_fir(rate_hz, cfg)
    a = np.asarray(x, dtype=np.float64)
    if a.shape[0] < g.size:
        raise DataError(f"{a.shape[0]} samples are too few for the {g.size}-tap truth band filter")
    flat = a.reshape(a.shape[0], -1)
    pad = g.size // 2
    # edge rows padded by reflection: biased, but they are outside every truth mask
    ext = np.pad(flat, ((pad, pad), (0, 0)), mode="reflect")
    out = np.column_stack([np.convolve(ext[:, k], g, mode="valid") for k in range(flat.shape[1])])
    return out.reshape(a.shape)


def _fill_rows(t: np.ndarray, x: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Rows of ``x`` where ``ok`` is False filled by PCHIP through the others (ends held)."""
    if ok.all():
        return x.copy()
    if ok.sum() < 2:
        raise DataError("fewer than two finite optical samples")
    out = np.empty_like(x)
    tk = t[ok]
    interp = PchipInterpolator(tk, x[ok], axis=0, extrapolate=False)
    out[:] = interp(np.clip(t, tk[0], tk[-1]))
    return out


def _fill_quat(q: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Quaternion rows where ``ok`` is False filled by sign-continuous linear interpolation, renormalised."""
    if ok.sum() < 2:
        raise DataError("fewer than two finite optical quaternions")
    qk = q[ok].copy()
    flip = np.concatenate([[1.0], np.where(np.sum(qk[1:] * qk[:-1], axis=1) < 0, -1.0, 1.0)])
    qk *= np.cumprod(flip)[:, None]
    idx = np.arange(q.shape[0])
    out = np.column_stack([np.interp(idx, idx[ok], qk[:, k]) for k in range(4)])
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _valid_at(bad_raw: np.ndarray, t_raw: np.ndarray, t_out: np.ndarray, half_s: float) -> np.ndarray:
    """Output samples whose window ``[t - half_s, t + half_s]`` holds no bad raw sample and lies inside the record."""
    cum = np.concatenate([[0], np.cumsum(bad_raw.astype(np.int64))])
    lo = np.searchsorted(t_raw, t_out - half_s - 1e-9, side="left")
    hi = np.searchsorted(t_raw, t_out + half_s + 1e-9, side="right")
    inside = (t_out - half_s >= t_raw[0] - 1e-9) & (t_out + half_s <= t_raw[-1] + 1e-9)
    return inside & (cum[hi] - cum[lo] == 0)


def _kernel_half_s(rs) -> float:
    """Half support (s) of the resampler's FIR (resample_poly: 10 max(up, down) taps at up x the raw rate)."""
    if rs.integer:
        return 0.0
    return 10.0 * max(rs.up, rs.down) / (rs.up * rs.raw_rate_hz)


def optical_truth(t_s, pos_m, rs, cfg: OpticalConfig | None = None, quat_wxyz=None, path=None) -> dict:
    """Position, velocity, acceleration (world ENU) at the NN rate from optical positions with gaps.

    Parameters
    ----------
    t_s : (N,) raw sample times (s), uniform at ``rs.raw_rate_hz``
    pos_m : (N, 3) optical position (m, ENU), NaN rows where markers were lost
    rs : :class:`margnet.dataset.Resampler` of the sensors
    cfg : smoothing settings
    quat_wxyz : (N, 4) optical attitude (body -> ENU), NaN rows allowed; resampled when given

    Returns
    -------
    dict
        ``t_s`` (M,), ``pos_m``, ``vel_mps``, ``acc_mps2`` (M, 3) -- finite everywhere, meaningful
        where ``valid`` (M,) bool; with ``quat_wxyz``: ``quat_wxyz`` (M, 4) and ``quat_valid``.
        ``meta``: window, order, band edges.
    """
    cfg = cfg or OpticalConfig()
    t = np.asarray(t_s, dtype=np.float64)
    p = np.asarray(pos_m, dtype=np.float64)
    if p.shape != (t.shape[0], 3):
        raise DataError(f"optical position has shape {p.shape}, expected ({t.shape[0]}, 3)", path)
    rate = rs.rate_hz
    w = cfg.window(rate)
    ok = np.all(np.isfinite(p), axis=1)
    try:
        pf = _fill_rows(t, p, ok)
    except DataError as e:
        raise DataError(str(e), path) from None
    t_out = rs.times(t)
    if t_out.shape[0] <= w:
        raise DataError(f"{t_out.shape[0]} samples at {rate:g} Hz are too few for the {w}-sample smoothing", path)
    # resample relative to the first position: the line extension of resample_poly then starts at 0
    p0 = pf[0].copy()
    pr = rs.sample(pf - p0)
    out = {
        "t_s": t_out,
        "pos_m": savgol_filter(pr, w, cfg.sg_order, deriv=0, axis=0) + p0,
        "vel_mps": savgol_filter(pr, w, cfg.sg_order, deriv=1, delta=1.0 / rate, axis=0),
        "acc_mps2": savgol_filter(pr, w, cfg.sg_order, deriv=2, delta=1.0 / rate, axis=0),
    }
    half = _kernel_half_s(rs) + (w // 2) / rate
    out["valid"] = _valid_at(~ok, t, t_out, half)
    if quat_wxyz is not None:
        q = np.asarray(quat_wxyz, dtype=np.float64)
        if q.shape != (t.shape[0], 4):
            raise DataError(f"optical quaternion has shape {q.shape}, expected ({t.shape[0]}, 4)", path)
        qok = np.all(np.isfinite(q), axis=1)
        try:
            qf = _fill_quat(q, qok)
        except DataError as e:
            raise DataError(str(e), path) from None
        out["quat_wxyz"] = quat_canonical(rs.sample(qf))
        out["quat_valid"] = _valid_at(~qok, t, t_out, _kernel_half_s(rs))
    out["meta"] = {"sg_window": w, "sg_order": cfg.sg_order, "sg_window_s": w / rate, "rate_hz": rate,
                   "band_3db_hz": band_cutoff_hz(rate, cfg), "band_1db_hz": band_cutoff_hz(rate, cfg, -1.0),
                   "filled_raw_samples": int((~ok).sum()), "guard_s": half}
    return out


def imu_world_acceleration(quat_wxyz, acc_mps2, gravity_mps2: float = GRAVITY_MPS2) -> np.ndarray:
    """``R(q) f - g e_z`` (world ENU, m/s^2) of a specific force ``f`` (body) and attitudes ``q`` (finite rows)."""
    a = quat_rotate(np.asarray(quat_wxyz, dtype=np.float64), np.asarray(acc_mps2, dtype=np.float64))
    a[:, 2] -= gravity_mps2
    return a


def agreement(a, b, mask) -> dict:
    """Pearson r per axis, RMS and mean of ``a - b`` (m/s^2) and the sample count over ``mask``."""
    a = np.asarray(a, dtype=np.float64)[mask]
    b = np.asarray(b, dtype=np.float64)[mask]
    if a.shape[0] < 3:
        raise DataError(f"only {a.shape[0]} valid samples to compare")
    return {
        "r": {ax: float(np.corrcoef(a[:, k], b[:, k])[0, 1]) for k, ax in enumerate("XYZ")},
        "rms_mps2": [float(v) for v in np.sqrt(np.mean((a - b) ** 2, axis=0))],
        "mean_mps2": [float(v) for v in np.mean(a - b, axis=0)],
        "std_truth_mps2": [float(v) for v in np.std(b, axis=0)],
        "n": int(a.shape[0]),
    }
