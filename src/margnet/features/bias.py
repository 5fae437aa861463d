"""Causal bias handling of a world-frame acceleration estimate: stillness, hover calibration, ZUPT, baro.

Position error after a few seconds is dominated by the *mean* acceleration error over
the window (a constant error ``b`` costs ``|b| T^2 / 2``), which Pearson r hardly sees.
Two online, causal corrections remove part of it where their assumption holds, and do
nothing otherwise:

* **Stillness** (:func:`still_mask`): the vehicle is quasi-static (at rest, or in a steady
  hover) when the low-passed gyro rate is small, the low-passed specific force has the
  magnitude of gravity and the specific force varies little about it. During such a run
  the true external acceleration is ~0, so the estimate *is* its error.
* **Calibration** (:func:`bias_correct`): ``mode="start"`` takes the mean estimate over the
  initial still run (pre-flight / hover calibration, at least ``min_still_s``; its first
  ``settle_s`` and its last ``2 tau_s``, the detector's lag, left out) as the bias and
  subtracts it from the run's end on; ``mode="zupt"`` also updates it (exponential average,
  ``tau_bias_s``) on every later still run (zero-velocity / zero-acceleration update). A
  record that never starts still is left unchanged. ``frame="body"`` holds the bias fixed to
  the sensor (rotated by the filter's attitude), as an accelerometer bias is;
  ``frame="world"`` holds it fixed in ENU.
* **Barometer** (:func:`baro_fuse_z`, states from :func:`baro_kalman_z`): a Kalman filter on
  ``[z, v_z, b_z]`` driven by the vertical acceleration estimate and corrected by barometric
  altitude. ``output="bias"`` returns the vertical acceleration corrected by the estimated bias
  ``b_z``; ``output="effective"`` returns the filter's *effective* acceleration
  ``(v_z[k] - v_z[k-1]) * rate`` (whose integral is the baro-fused velocity, innovations
  included) with its difference to the input low-passed (``lp_tau_s``), which also removes
  slow non-bias errors (the default estimator's Z).

Everything is causal (sample ``k`` uses samples ``<= k``), so it runs onboard sample by
sample; the loops are compiled with numba.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numba
import numpy as np
from scipy.signal import lfilter

from margnet.core.errors import ConfigError, DataError, check_finite
from margnet.core.frames import GRAVITY_MPS2, quat_to_matrix
from margnet.features.channels import filter_of, quat_token


@dataclass
class BiasConfig:
    """Settings of the stillness detector and the bias calibration.

    Attributes
    ----------
    mode : {"off", "start", "zupt"}
        No correction; calibration on the initial still run; also update on later still runs.
    frame : {"body", "world"}
        Bias fixed to the sensor (rotated with the attitude) or fixed in the world frame.
    gyr_thr_rads : float
        Still when the low-passed angular rate is below this (rad/s).
    acc_thr_mps2 : float
        ... and the low-passed specific force is within this of gravity (m/s^2) ...
    std_thr_mps2 : float
        ... and its standard deviation about the low-passed value is below this (m/s^2).
    tau_s : float
        Time constant of the detector's low-pass filters (s).
    min_still_s : float
        Shortest still run used for calibration (s).
    settle_s : float
        Samples skipped at the start of the initial run (the filter is still converging), s.
    tau_bias_s : float
        Time constant of the ZUPT bias update (s).
    """

    mode: Literal["off", "start", "zupt"] = "start"
    frame: Literal["body", "world"] = "body"
    gyr_thr_rads: float = 0.06
    acc_thr_mps2: float = 0.25
    std_thr_mps2: float = 0.6
    tau_s: float = 0.3
    min_still_s: float = 0.5
    settle_s: float = 0.2
    tau_bias_s: float = 2.0

    def __post_init__(self):
        if self.mode not in ("off", "start", "zupt"):
            raise ConfigError(f"bias mode must be off, start or zupt, got {self.mode!r}")
        if self.frame not in ("body", "world"):
            raise ConfigError(f"bias frame must be body or world, got {self.frame!r}")
        for k in ("gyr_thr_rads", "acc_thr_mps2", "std_thr_mps2", "tau_s", "min_still_s", "tau_bias_s"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"bias {k} must be a positive number, got {v!r}")
        if not (np.isfinite(self.settle_s) and self.settle_s >= 0):
            raise ConfigError(f"bias settle_s must be >= 0, got {self.settle_s!r}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class BaroConfig:
    """Kalman filter on ``[z, v_z, b_z]`` fusing barometric altitude into the vertical axis.

    Attributes
    ----------
    sigma_baro_m : float
        Barometer noise (m, 1 sigma).
    sigma_acc_mps2 : float
        Process noise of the vertical acceleration input (m/s^2, 1 sigma).
    q_bias : float
        Random-walk density of the acceleration bias ((m/s^2)^2 / s).

    output : {"bias", "effective"}
        What :func:`baro_fuse_z` returns: the input less the estimated bias, or the filter's
        effective acceleration (correction low-passed with ``lp_tau_s``).
    lp_tau_s : float
        Time constant of the low-pass on the effective acceleration's correction (s; 0: none).
    """

    sigma_baro_m: float = 0.06
    sigma_acc_mps2: float = 0.3
    q_bias: float = 1e-5
    output: Literal["bias", "effective"] = "bias"
    lp_tau_s: float = 1.0

    def __post_init__(self):
        for k in ("sigma_baro_m", "sigma_acc_mps2", "q_bias"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"baro {k} must be a positive number, got {v!r}")
        if self.output not in ("bias", "effective"):
            raise ConfigError(f"baro output must be bias or effective, got {self.output!r}")
        if not (np.isfinite(self.lp_tau_s) and self.lp_tau_s >= 0):
            raise ConfigError(f"baro lp_tau_s must be >= 0, got {self.lp_tau_s!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def lowpass(x, tau_s: float, rate_hz: float) -> np.ndarray:
    """Causal first-order low-pass (exponential moving average) along axis 0.

    ``y[k] = y[k-1] + a (x[k] - y[k-1])`` with ``a = 1 - exp(-1 / (tau_s rate_hz))`` and the state
    started at the first sample (``y[0] = x[0]``): 3 FLOPs per channel and sample.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] == 0:
        return x.copy()
    a = 1.0 - np.exp(-1.0 / (tau_s * rate_hz))
    zi = (1.0 - a) * x[:1]
    y, _ = lfilter([a], [1.0, -(1.0 - a)], x, axis=0, zi=zi)
    return y


def _check(name: str, x, shape_tail: tuple[int, ...], n: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail or (n is not None and a.shape[0] != n):
        want = ("N" if n is None else str(n),) + tuple(str(s) for s in shape_tail)
        raise DataError(f"{name}: expected shape ({', '.join(want)}), got {a.shape}")
    check_finite(name, a)
    return a


def still_mask(acc_mps2, gyr_rads, rate_hz: float, cfg: BiasConfig | None = None) -> np.ndarray:
    """Causal quasi-static detector.

    Parameters
    ----------
    acc_mps2 : array_like, shape (N, 3)
        Specific force, body frame (m/s^2).
    gyr_rads : array_like, shape (N, 3)
        Angular rate, body frame (rad/s).
    rate_hz : float
        Sample rate (Hz).
    cfg : BiasConfig

    Returns
    -------
    ndarray of bool, shape (N,)
        True where the vehicle is still by all three criteria.
    """
    cfg = cfg or BiasConfig()
    acc = _check("acc_mps2", acc_mps2, (3,))
    gyr = _check("gyr_rads", gyr_rads, (3,), acc.shape[0])
    if acc.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    g_lp = np.linalg.norm(lowpass(gyr, cfg.tau_s, rate_hz), axis=1)
    a_lp = lowpass(acc, cfg.tau_s, rate_hz)
    a_dev = np.abs(np.linalg.norm(a_lp, axis=1) - GRAVITY_MPS2)
    a_std = np.sqrt(np.sum(lowpass((acc - a_lp) ** 2, cfg.tau_s, rate_hz), axis=1))
    return (g_lp < cfg.gyr_thr_rads) & (a_dev < cfg.acc_thr_mps2) & (a_std < cfg.std_thr_mps2)


@numba.njit(cache=True)
def _bias_kernel(a, R, still, k0, skip, lag, need, alpha, zupt, body):  # pragma: no cover - numba
    n = a.shape[0]
    out = np.zeros((n, 3))
    bb = np.zeros(3)
    have = False
    # initial calibration: mean over the initial still run, less its last `lag` samples (the
    # detector's low-pass still says "still" for a moment after motion starts), applied from its end on
    if k0 >= need and k0 - lag > skip:
        m = 0
        for k in range(skip, k0 - lag):
            for j in range(3):
                v = a[k, j]
                if body:
                    v = R[k, 0, j] * a[k, 0] + R[k, 1, j] * a[k, 1] + R[k, 2, j] * a[k, 2]
                bb[j] += v
            m += 1
        for j in range(3):
            bb[j] /= m
        have = True
    run = 0
    for k in range(k0, n):
        if zupt:
            run = run + 1 if still[k] else 0
            if run >= need + lag:  # update with the sample `lag` ago, known to lie inside the run
                i = k - lag
                for j in range(3):
                    v = a[i, j]
                    if body:
                        v = R[i, 0, j] * a[i, 0] + R[i, 1, j] * a[i, 1] + R[i, 2, j] * a[i, 2]
                    bb[j] = v if not have else bb[j] + alpha * (v - bb[j])
                have = True
        if have:
            for i in range(3):
                if body:
                    out[k, i] = R[k, i, 0] * bb[0] + R[k, i, 1] * bb[1] + R[k, i, 2] * bb[2]
                else:
                    out[k, i] = bb[i]
    return out


def bias_correct(acc_world_mps2, quat_wxyz, acc_mps2, gyr_rads, rate_hz: float,
                 cfg: BiasConfig | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Subtract the causally estimated bias from a world-frame acceleration estimate.

    Parameters
    ----------
    acc_world_mps2 : array_like, shape (N, 3)
        External acceleration estimate, world ENU (m/s^2), e.g. a filter's ``GRDa``.
    quat_wxyz : array_like, shape (N, 4)
        The estimate's attitude, body -> world (used by ``frame="body"``).
    acc_mps2, gyr_rads : array_like, shape (N, 3)
        Body-frame specific force (m/s^2) and angular rate (rad/s) for the detector.
    rate_hz : float
        Sample rate (Hz).
    cfg : BiasConfig

    Returns
    -------
    corrected : ndarray, shape (N, 3)
        ``acc_world_mps2 - bias`` (m/s^2).
    bias : ndarray, shape (N, 3)
        The bias subtracted at every sample, world ENU (m/s^2); zero before it is known.
    info : dict
        ``calibrated`` (the record started still for at least ``min_still_s``),
        ``calibration_s`` (length of the initial still run), ``still_share``.
    """
    cfg = cfg or BiasConfig()
    a = _check("acc_world_mps2", acc_world_mps2, (3,))
    n = a.shape[0]
    q = _check("quat_wxyz", quat_wxyz, (4,), n)
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise DataError(f"bias correction: rate must be positive, got {rate_hz!r}")
    if cfg.mode == "off" or n == 0:
        return a.copy(), np.zeros_like(a), {"calibrated": False, "calibration_s": 0.0, "still_share": 0.0}
    still = still_mask(acc_mps2, gyr_rads, rate_hz, cfg)
    if still.shape[0] != n:
        raise DataError(f"bias correction: {still.shape[0]} detector samples for {n} estimates")
    k0 = n if still.all() else int(np.argmin(still))  # length of the initial still run
    need = max(1, round(cfg.min_still_s * rate_hz))
    skip = min(round(cfg.settle_s * rate_hz), k0 // 4)
    lag = round(2 * cfg.tau_s * rate_hz)  # the detector's low-pass lag, trimmed off every still run
    alpha = 1.0 - np.exp(-1.0 / (cfg.tau_bias_s * rate_hz))
    R = quat_to_matrix(q / np.linalg.norm(q, axis=1, keepdims=True))
    bias = _bias_kernel(a, np.ascontiguousarray(R), still, k0, skip, lag, need, alpha, cfg.mode == "zupt",
                        cfg.frame == "body")
    calibrated = bool(k0 >= need and k0 - lag > skip)
    info = {"calibrated": calibrated, "calibration_s": k0 / rate_hz, "still_share": float(still.mean())}
    return a - bias, bias, info


@numba.njit(cache=True)
def _baro_kernel(a_z, baro, dt, r, q_a, q_b):  # pragma: no cover - numba
    n = a_z.shape[0]
    states = np.zeros((n, 3))
    x0, x1, x2 = baro[0], 0.0, 0.0
    p = np.zeros((3, 3))
    p[0, 0] = r
    p[1, 1] = 0.01
    p[2, 2] = 0.05
    F = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
    Q = np.zeros((3, 3))
    Q[0, 0] = 0.25 * dt**4 * q_a
    Q[1, 1] = dt * dt * q_a
    Q[2, 2] = q_b * dt
    # scratch allocated once: `F @ p @ F.T + Q` and a tuple per step allocated ~1 us a sample; the
    # written-out products give the same numbers to float rounding (~1e-16 relative: BLAS may fuse)
    fp = np.empty((3, 3))
    kg = np.empty(3)
    row = np.empty(3)
    for k in range(n):
        if k > 0:
            u = a_z[k - 1]
            y0 = x0 + dt * x1 - 0.5 * dt * dt * x2 + 0.5 * dt * dt * u
            y1 = x1 - dt * x2 + dt * u
            x0, x1 = y0, y1
            for i in range(3):  # P <- F P F^T + Q
                for j in range(3):
                    fp[i, j] = F[i, 0] * p[0, j] + F[i, 1] * p[1, j] + F[i, 2] * p[2, j]
            for i in range(3):
                for j in range(3):
                    p[i, j] = (fp[i, 0] * F[j, 0] + fp[i, 1] * F[j, 1] + fp[i, 2] * F[j, 2]) + Q[i, j]
        s = p[0, 0] + r
        kg[0] = p[0, 0] / s
        kg[1] = p[1, 0] / s
        kg[2] = p[2, 0] / s
        innov = baro[k] - x0
        x0 += kg[0] * innov
        x1 += kg[1] * innov
        x2 += kg[2] * innov
        for j in range(3):
            row[j] = p[0, j]
        for i in range(3):  # P <- (I - K H) P with H = [1, 0, 0]
            for j in range(3):
                p[i, j] -= kg[i] * row[j]
        states[k, 0] = x0
        states[k, 1] = x1
        states[k, 2] = x2
    return states


def _baro_inputs(acc_z_mps2, baro_m, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(acc_z_mps2, dtype=np.float64).ravel()
    b = np.asarray(baro_m, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise DataError(f"baro fusion: {a.shape[0]} accelerations for {b.shape[0]} altitudes")
    check_finite("acc_z_mps2", a)
    check_finite("baro_m", b)
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise DataError(f"baro fusion: rate must be positive, got {rate_hz!r}")
    return a, b


def baro_kalman_z(acc_z_mps2, baro_m, rate_hz: float, cfg: BaroConfig | None = None) -> np.ndarray:
    """States ``[z, v_z, b_z]`` (N, 3) of the vertical Kalman filter after each sample's update.

    The filter predicts with the previous sample's acceleration (``a_z[k-1] - b_z``, constant over
    the step), then corrects with the barometer; it starts at ``z = baro[0]``, ``v_z = 0``, ``b_z = 0``.
    Units m, m/s, m/s^2.
    """
    cfg = cfg or BaroConfig()
    a, b = _baro_inputs(acc_z_mps2, baro_m, rate_hz)
    if a.size == 0:
        return np.zeros((0, 3))
    return _baro_kernel(a, b, 1.0 / rate_hz, cfg.sigma_baro_m**2, cfg.sigma_acc_mps2**2, cfg.q_bias)


def baro_fuse_z(acc_z_mps2, baro_m, rate_hz: float, cfg: BaroConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Vertical acceleration corrected by what a barometer makes observable.

    Parameters
    ----------
    acc_z_mps2 : array_like, shape (N,)
        Vertical (ENU up) external acceleration estimate (m/s^2).
    baro_m : array_like, shape (N,)
        Barometric altitude at the same instants (m; any offset).
    rate_hz : float
        Sample rate (Hz).
    cfg : BaroConfig
        ``output="bias"``: ``acc_z - b_z``; ``output="effective"``: ``acc_z + LP(a_eff - acc_z)``
        with the effective acceleration ``a_eff[k] = (v_z[k] - v_z[k-1]) * rate_hz``
        (``a_eff[0] = acc_z[0]``) and the low-pass :func:`lowpass` of ``cfg.lp_tau_s``
        (none when 0). The effective acceleration lags the input by one sample (the filter
        predicts with the previous sample), hence the low-pass on the correction.

    Returns
    -------
    corrected : ndarray, shape (N,)
        The corrected vertical acceleration (m/s^2).
    correction : ndarray, shape (N,)
        ``acc_z_mps2 - corrected`` (m/s^2): the causal bias estimate ``b_z`` for ``output="bias"``.
    """
    cfg = cfg or BaroConfig()
    a, _ = _baro_inputs(acc_z_mps2, baro_m, rate_hz)
    if a.size == 0:
        return a.copy(), a.copy()
    x = baro_kalman_z(a, baro_m, rate_hz, cfg)
    if cfg.output == "bias":
        return a - x[:, 2], x[:, 2]
    eff = np.empty_like(a)
    eff[0] = a[0]
    eff[1:] = np.diff(x[:, 1]) * rate_hz
    c = eff - a
    if cfg.lp_tau_s > 0:
        c = lowpass(c, cfg.lp_tau_s, rate_hz)
    out = a + c
    return out, a - out


def correct_channels(channels, token: str, rate_hz: float, bias: BiasConfig | None = None,
                     baro: BaroConfig | None = None, acc_world_mps2=None) -> np.ndarray:
    """Bias handling of a filter's world-frame acceleration, from a record's NN-rate channels.

    Parameters
    ----------
    channels : mapping token -> array
        ``Acc``, ``Gyr`` (N, 3), the filter's quaternion ``<F>q`` (N, 4) and, for baro fusion,
        ``Baro`` (N, 1) m; e.g. ``Dataset.scenario(name)`` or :func:`record_channels` output.
    token : str
        The filter acceleration channel, e.g. ``"GRDa"`` (its attitude is ``GRDq``) or the 6-axis
        ``"GRD6a"`` (``GRD6q``): :func:`margnet.features.channels.quat_token`.
    rate_hz : float
        NN rate (Hz).
    bias : BiasConfig
        Calibration settings (``mode="off"`` for none).
    baro : BaroConfig or None
        Fuse ``Baro`` into Z when given and the channels have it.
    acc_world_mps2 : array_like (N, 3), optional
        The estimate to correct (default ``channels[token]``).

    Returns
    -------
    ndarray, shape (N, 3)
        The corrected world-frame acceleration (m/s^2).
    """
    if filter_of(token) is None or not token.endswith("a"):
        raise ConfigError(f"bias handling needs a filter acceleration token such as GRDa or GRD6a, got {token!r}")
    q = quat_token(token)
    for need in ("Acc", "Gyr", q):
        if need not in channels:
            raise DataError(f"bias handling of {token}: channel {need!r} is missing")
    a = channels[token] if acc_world_mps2 is None else acc_world_mps2
    out, _, _ = bias_correct(a, channels[q], channels["Acc"], channels["Gyr"], rate_hz, bias)
    if baro is not None and "Baro" in channels:
        out[:, 2] = baro_fuse_z(out[:, 2], np.asarray(channels["Baro"])[:, 0], rate_hz, baro)[0]
    return out
