"""EKF: quaternion + gyro-bias extended Kalman filter (paper eqs. 4-5), MARG and IMU-only.

State ``x = [q (4), b (3)]``: attitude ``q`` (body -> ENU, ``[w, x, y, z]``) and gyroscope
bias ``b`` (rad/s).

* **Predict** (eq. 4): ``q <- q + Ts/2 * Xi(q) (w - b)``, ``b <- b``, with ``Xi(q) v = q (x) [0, v]``;
  ``P <- Phi P Phi^T + Sigma_Q`` with ``Phi = df/dx``. ``Sigma_Q`` comes from the gyro white
  noise ``sigma_g`` (``(Ts/2)^2 sigma_g^2 Xi Xi^T`` on the quaternion block) and a bias
  random walk ``sigma_b`` (``sigma_b^2 Ts I`` on the bias block).
* **Correct** (eq. 5): the measurements are the *normalised* accelerometer and magnetometer
  vectors in the sensor frame, predicted as ``R(q)^T g_E`` and ``R(q)^T h_E`` with unit
  references ``g_E = [0, 0, 1]`` (specific force at rest points up) and ``h_E`` = the unit
  Earth field in ENU with no east component, ``[0, cos(dip), -sin(dip)]``, the dip being
  the angle between the first usable accelerometer and magnetometer samples (or
  ``EKFConfig.mag_ref``). So the heading is relative to *magnetic* north. ``Sigma_R`` is
  ``diag(sigma_a^2 I3, sigma_m^2 I3)``; unit vectors make it independent of the field
  strength and of the accelerometer scale. Gain ``G = P Psi^T (Psi P Psi^T + Sigma_R)^-1``,
  ``x <- x + G (z - h(x))``, ``P <- (I - G Psi) P``; ``q`` is renormalised afterwards.

The 6-row update is computed as two 3-row updates, accelerometer then magnetometer, both
linearised at the predicted state; with a block-diagonal ``Sigma_R`` that is algebraically
the joint update of eq. (5) (tested against a direct 6-row implementation) and needs only
3x3 inverses (throughput: docs/filters.md, Benchmark).

The noise defaults are the result of ``margnet filters tune`` on simulated data
(docs/filters.md). They are per-sample quantities: at another sampling rate the same
``sigma_a`` corrects more (or less) often, so re-tune when the rate changes a lot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from margnet.core.errors import ConfigError
from margnet.filters.common import (
    StreamingFilter,
    batch_start,
    check_gain,
    first_init_index,
    nb_canonical_into,
    nb_finite3,
    nb_valid3,
    valid_vec,
)

N_STATE = 7


@dataclass
class EKFConfig:
    """Extended Kalman filter noise settings (all standard deviations, > 0).

    Attributes
    ----------
    gyro_noise : float
        Gyroscope white noise ``sigma_g`` (rad/s).
    bias_noise : float
        Gyro-bias random walk ``sigma_b`` (rad/s per sqrt(s)).
    acc_noise : float
        Noise of the normalised accelerometer direction ``sigma_a`` (dimensionless, ~rad);
        it also absorbs external accelerations, which the filter does not model.
    mag_noise : float
        Noise of the normalised magnetometer direction ``sigma_m`` (dimensionless).
    init_quat_std : float
        Initial standard deviation of each quaternion component.
    init_bias_std : float
        Initial standard deviation of each bias component (rad/s).
    mag_ref : tuple of 3 floats or None
        Earth field direction in ENU (any unit). None: from the first usable sample.
    """

    # defaults: `margnet filters tune` on `margnet simulate --scale paper --seed 1` (docs/filters.md)
    gyro_noise: float = 0.1
    bias_noise: float = 1e-6
    acc_noise: float = 0.5
    mag_noise: float = 0.5
    init_quat_std: float = 0.05
    init_bias_std: float = 0.01
    mag_ref: tuple[float, float, float] | None = None

    def __post_init__(self):
        for k in ("gyro_noise", "bias_noise", "acc_noise", "mag_noise", "init_quat_std", "init_bias_std"):
            setattr(self, k, check_gain(f"ekf.{k}", getattr(self, k), positive=True))
        if self.mag_ref is not None:
            h = np.asarray(self.mag_ref, dtype=float)
            if h.shape != (3,) or not np.all(np.isfinite(h)) or not np.any(h != 0):
                raise ConfigError(f"ekf.mag_ref must be 3 finite numbers, not all zero; got {self.mag_ref!r}")
            self.mag_ref = tuple(float(v) for v in h)

    def initial_cov(self) -> np.ndarray:
        """Initial covariance ``P0`` (7,7)."""
        return np.diag([self.init_quat_std**2] * 4 + [self.init_bias_std**2] * 3)


# --- kernels ------------------------------------------------------------------------------


@njit(cache=True)
def _meas_jac(q, d0, d1, d2, h, H):
    """Predicted body vector ``h = R(q)^T d`` (3,) and its Jacobian ``H = dh/dq`` (3,4).

    Homogeneous quadratic form of ``R(q)^T d`` (exact for unit q), so ``H`` is its exact derivative.
    """
    w = q[0]
    x = q[1]
    y = q[2]
    z = q[3]
    h[0] = (w * w + x * x - y * y - z * z) * d0 + 2.0 * (x * y + w * z) * d1 + 2.0 * (x * z - w * y) * d2
    h[1] = 2.0 * (x * y - w * z) * d0 + (w * w - x * x + y * y - z * z) * d1 + 2.0 * (y * z + w * x) * d2
    h[2] = 2.0 * (x * z + w * y) * d0 + 2.0 * (y * z - w * x) * d1 + (w * w - x * x - y * y + z * z) * d2
    H[0, 0] = 2.0 * (w * d0 + z * d1 - y * d2)
    H[0, 1] = 2.0 * (x * d0 + y * d1 + z * d2)
    H[0, 2] = 2.0 * (-y * d0 + x * d1 - w * d2)
    H[0, 3] = 2.0 * (-z * d0 + w * d1 + x * d2)
    H[1, 0] = 2.0 * (-z * d0 + w * d1 + x * d2)
    H[1, 1] = 2.0 * (y * d0 - x * d1 + w * d2)
    H[1, 2] = 2.0 * (x * d0 + y * d1 + z * d2)
    H[1, 3] = 2.0 * (-w * d0 - z * d1 + y * d2)
    H[2, 0] = 2.0 * (y * d0 - x * d1 + w * d2)
    H[2, 1] = 2.0 * (z * d0 - w * d1 - x * d2)
    H[2, 2] = 2.0 * (w * d0 + z * d1 - y * d2)
    H[2, 3] = 2.0 * (x * d0 + y * d1 + z * d2)


@njit(cache=True)
def _update3(x, P, H, innov, r2, PHt, K):
    """One 3-row Kalman update with ``Psi = [H (3,4), 0 (3,3)]`` and ``Sigma_R = r2 I``, in place."""
    n = 7
    # PHt = P Psi^T (7,3): only the quaternion columns of P meet H
    for i in range(n):
        for j in range(3):
            s = 0.0
            for k in range(4):
                s += P[i, k] * H[j, k]
            PHt[i, j] = s
    # S = Psi P Psi^T + r2 I (3,3), symmetric
    s00 = r2
    s01 = 0.0
    s02 = 0.0
    s11 = r2
    s12 = 0.0
    s22 = r2
    for k in range(4):
        s00 += H[0, k] * PHt[k, 0]
        s01 += H[0, k] * PHt[k, 1]
        s02 += H[0, k] * PHt[k, 2]
        s11 += H[1, k] * PHt[k, 1]
        s12 += H[1, k] * PHt[k, 2]
        s22 += H[2, k] * PHt[k, 2]
    # closed-form inverse of the symmetric positive-definite 3x3 S
    c00 = s11 * s22 - s12 * s12
    c01 = s02 * s12 - s01 * s22
    c02 = s01 * s12 - s02 * s11
    c11 = s00 * s22 - s02 * s02
    c12 = s01 * s02 - s00 * s12
    c22 = s00 * s11 - s01 * s01
    idet = 1.0 / (s00 * c00 + s01 * c01 + s02 * c02)
    i00 = c00 * idet
    i01 = c01 * idet
    i02 = c02 * idet
    i11 = c11 * idet
    i12 = c12 * idet
    i22 = c22 * idet
    for i in range(n):
        a0 = PHt[i, 0]
        a1 = PHt[i, 1]
        a2 = PHt[i, 2]
        K[i, 0] = a0 * i00 + a1 * i01 + a2 * i02
        K[i, 1] = a0 * i01 + a1 * i11 + a2 * i12
        K[i, 2] = a0 * i02 + a1 * i12 + a2 * i22
    for i in range(n):
        x[i] += K[i, 0] * innov[0] + K[i, 1] * innov[1] + K[i, 2] * innov[2]
    # P <- P - K (Psi P) with Psi P = PHt^T
    for i in range(n):
        for j in range(n):
            P[i, j] -= K[i, 0] * PHt[j, 0] + K[i, 1] * PHt[j, 1] + K[i, 2] * PHt[j, 2]


@njit(cache=True)
def ekf_step(x, P, hE, gx, gy, gz, ax, ay, az, mx, my, mz, use_mag, dt, qg, qb, ra2, rm2, F, T, H, h,
             PHt, K, x0, innov):
    """One predict + correct of the EKF state ``x`` (7,) and covariance ``P`` (7,7), in place.

    ``qg = sigma_g^2``, ``qb = sigma_b^2`` (per second), ``ra2``, ``rm2`` measurement variances;
    ``hE`` (3,) unit Earth field in ENU. The remaining arguments are scratch buffers.
    """
    n = 7
    w = x[0]
    qx = x[1]
    qy = x[2]
    qz = x[3]
    if nb_finite3(gx, gy, gz):
        vx = gx - x[4]
        vy = gy - x[5]
        vz = gz - x[6]
        gyr_ok = True
    else:  # unusable gyro sample: hold the attitude (common.py)
        vx = 0.0
        vy = 0.0
        vz = 0.0
        gyr_ok = False
    hd = 0.5 * dt
    # Phi = [[I + dt/2 Omega(v), -dt/2 Xi(q)], [0, I]]: only its top four rows are stored in F
    for i in range(4):
        for j in range(n):
            F[i, j] = 1.0 if i == j else 0.0
    F[0, 1] = -hd * vx
    F[0, 2] = -hd * vy
    F[0, 3] = -hd * vz
    F[1, 0] = hd * vx
    F[1, 2] = hd * vz
    F[1, 3] = -hd * vy
    F[2, 0] = hd * vy
    F[2, 1] = -hd * vz
    F[2, 3] = hd * vx
    F[3, 0] = hd * vz
    F[3, 1] = hd * vy
    F[3, 2] = -hd * vx
    if gyr_ok:
        # Xi(q) = [[-x,-y,-z],[w,-z,y],[z,w,-x],[-y,x,w]]; d q / d b = -dt/2 Xi(q)
        F[0, 4] = hd * qx
        F[0, 5] = hd * qy
        F[0, 6] = hd * qz
        F[1, 4] = -hd * w
        F[1, 5] = hd * qz
        F[1, 6] = -hd * qy
        F[2, 4] = -hd * qz
        F[2, 5] = -hd * w
        F[2, 6] = hd * qx
        F[3, 4] = hd * qy
        F[3, 5] = -hd * qx
        F[3, 6] = -hd * w
    # state propagation q <- q + dt/2 Xi(q) v
    x[0] = w + hd * (-qx * vx - qy * vy - qz * vz)
    x[1] = qx + hd * (w * vx - qz * vy + qy * vz)
    x[2] = qy + hd * (qz * vx + w * vy - qx * vz)
    x[3] = qz + hd * (-qy * vx + qx * vy + w * vz)
    # P <- Phi P Phi^T + Sigma_Q, by blocks: the bias rows of Phi are [0, I], so only the rows
    # 0..3 of Phi P (in T) are needed, P_bb is unchanged and P_qb' = (Phi P)_qb
    for i in range(4):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += F[i, k] * P[k, j]
            T[i, j] = s
    for i in range(4):
        for j in range(i, 4):
            s = 0.0
            for k in range(n):
                s += T[i, k] * F[j, k]
            P[i, j] = s
            P[j, i] = s
        for j in range(4, n):
            P[i, j] = T[i, j]
            P[j, i] = T[i, j]
    # Sigma_Q quaternion block: (dt/2)^2 sigma_g^2 Xi Xi^T at the prior attitude, where
    # Xi(q) Xi(q)^T = |q|^2 I - q q^T (the columns of Xi are orthogonal to q)
    cq = hd * hd * qg
    nq = w * w + qx * qx + qy * qy + qz * qz
    x0[0] = w  # x0 is scratch here (prior attitude); it is overwritten before the correction
    x0[1] = qx
    x0[2] = qy
    x0[3] = qz
    for i in range(4):
        for j in range(4):
            P[i, j] += cq * ((nq if i == j else 0.0) - x0[i] * x0[j])
    cb = qb * dt
    P[4, 4] += cb
    P[5, 5] += cb
    P[6, 6] += cb
    r = 1.0 / math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3])
    for i in range(4):
        x[i] *= r
    # correct: acc then mag, both linearised at the predicted state x0 (= joint update of eq. 5)
    acc_ok = nb_valid3(ax, ay, az)
    mag_ok = use_mag and nb_valid3(mx, my, mz)
    if acc_ok or mag_ok:
        for i in range(n):
            x0[i] = x[i]
    if acc_ok:
        r = 1.0 / math.sqrt(ax * ax + ay * ay + az * az)
        _meas_jac(x0, 0.0, 0.0, 1.0, h, H)
        innov[0] = ax * r - h[0]
        innov[1] = ay * r - h[1]
        innov[2] = az * r - h[2]
        _update3(x, P, H, innov, ra2, PHt, K)
    if mag_ok:
        r = 1.0 / math.sqrt(mx * mx + my * my + mz * mz)
        _meas_jac(x0, hE[0], hE[1], hE[2], h, H)
        # innovation w.r.t. the linearisation at x0 moved by the acc update: z - h(x0) - H (x - x0)
        for j in range(3):
            s = h[j]
            for k in range(4):
                s += H[j, k] * (x[k] - x0[k])
            h[j] = s
        innov[0] = mx * r - h[0]
        innov[1] = my * r - h[1]
        innov[2] = mz * r - h[2]
        _update3(x, P, H, innov, rm2, PHt, K)
    if acc_ok or mag_ok:
        r = 1.0 / math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3])
        for i in range(4):
            x[i] *= r
        for i in range(n):  # keep P exactly symmetric against rounding
            for j in range(i + 1, n):
                s = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = s
                P[j, i] = s


@njit(cache=True)
def ekf_batch(x, P, hE, gyr, acc, mag, use_mag, dt, qg, qb, ra2, rm2, out, bias_out):
    """Run :func:`ekf_step` over all samples; quaternions (``w >= 0``) into ``out``, bias into ``bias_out``."""
    F = np.empty((7, 7))
    T = np.empty((7, 7))
    H = np.empty((3, 4))
    h = np.empty(3)
    PHt = np.empty((7, 3))
    K = np.empty((7, 3))
    x0 = np.empty(7)
    innov = np.empty(3)
    for i in range(gyr.shape[0]):
        if use_mag:
            ekf_step(x, P, hE, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1], acc[i, 2],
                     mag[i, 0], mag[i, 1], mag[i, 2], True, dt, qg, qb, ra2, rm2, F, T, H, h, PHt, K, x0, innov)
        else:
            ekf_step(x, P, hE, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1], acc[i, 2],
                     0.0, 0.0, 0.0, False, dt, qg, qb, ra2, rm2, F, T, H, h, PHt, K, x0, innov)
        nb_canonical_into(x, out, i)
        bias_out[i, 0] = x[4]
        bias_out[i, 1] = x[5]
        bias_out[i, 2] = x[6]


# --- Python side ---------------------------------------------------------------------------


def earth_field_ref(acc, mag) -> np.ndarray:
    """Unit Earth-field reference ``[0, cos(dip), -sin(dip)]`` (ENU) from one acc + mag sample.

    The dip follows from the angle between the two measured vectors alone (``sin(dip) =
    -a.m / |a||m|``), so it does not depend on the attitude estimate at that moment.
    """
    a = np.asarray(acc, dtype=float)
    m = np.asarray(mag, dtype=float)
    c = float(np.dot(a, m) / (np.linalg.norm(a) * np.linalg.norm(m)))
    c = min(1.0, max(-1.0, c))
    return np.array([0.0, math.sqrt(1.0 - c * c), c])


def _init_state(cfg: EKFConfig, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = np.zeros(N_STATE)
    x[:4] = q0
    return x, cfg.initial_cov()


def _mag_ref(cfg: EKFConfig) -> np.ndarray | None:
    if cfg.mag_ref is None:
        return None
    h = np.asarray(cfg.mag_ref, dtype=float)
    return h / np.linalg.norm(h)


class EKFFilter(StreamingFilter):
    """Streaming EKF: ``update(gyr, acc, mag) -> quat_wxyz`` (body -> ENU, ``w >= 0``).

    Parameters
    ----------
    rate_hz : float
        Sampling rate (Hz).
    cfg : EKFConfig, optional
    use_mag : bool
        False gives the 6-axis variant EKF6 (no magnetometer; heading starts at yaw = 0).
    q0_wxyz : array_like, optional
        Initial attitude; default: from the first usable acc/mag sample.
    """

    config_cls = EKFConfig

    def __init__(self, rate_hz: float, cfg: EKFConfig | None = None, use_mag: bool = True, q0_wxyz=None):
        super().__init__(rate_hz, cfg, use_mag, q0_wxyz)
        self._hE = np.zeros(3)
        self._hE_set = False
        ref = _mag_ref(self.cfg)
        if ref is not None:
            self._hE[:] = ref
            self._hE_set = True
        self._buf = (np.empty((7, 7)), np.empty((7, 7)), np.empty((3, 4)), np.empty(3), np.empty((7, 3)),
                     np.empty((7, 3)), np.empty(7), np.empty(3))
        self._out = np.empty((1, 4))

    def _reset(self, q0: np.ndarray) -> None:
        self._x, self._P = _init_state(self.cfg, q0)

    @property
    def quat_wxyz(self) -> np.ndarray:
        """Current attitude, body -> ENU, ``w >= 0``."""
        nb_canonical_into(self._x, self._out, 0)
        return self._out[0].copy()

    @property
    def bias_rads(self) -> np.ndarray:
        """Current gyro-bias estimate (rad/s)."""
        return self._x[4:].copy()

    @property
    def cov(self) -> np.ndarray:
        """Current state covariance (7,7)."""
        return self._P.copy()

    def _step(self, g: np.ndarray, a: np.ndarray, m: np.ndarray) -> None:
        if self.use_mag and not self._hE_set and valid_vec(m) and valid_vec(a):
            self._hE[:] = earth_field_ref(a, m)
            self._hE_set = True
        c = self.cfg
        ekf_step(self._x, self._P, self._hE, g[0], g[1], g[2], a[0], a[1], a[2], m[0], m[1], m[2],
                 self.use_mag and self._hE_set, self.dt, c.gyro_noise**2, c.bias_noise**2, c.acc_noise**2,
                 c.mag_noise**2, *self._buf)


def run_ekf(gyr, acc, mag, rate_hz: float, cfg: EKFConfig | None = None, q0_wxyz=None,
            return_bias: bool = False):
    """Batch EKF over arrays (N,3); ``mag=None`` runs EKF6. Returns (N,4) body -> ENU (and (N,3) bias).

    Identical, sample for sample, to feeding :class:`EKFFilter` (tested).
    """
    cfg = cfg or EKFConfig()
    b = batch_start(gyr, acc, mag, rate_hz, q0_wxyz)
    gyr, acc, magc, use_mag, out, k, dt = b.gyr, b.acc, b.mag, b.use_mag, b.out, b.k, b.dt
    bias = np.zeros((gyr.shape[0], 3))
    if k < 0:
        return (out, bias) if return_bias else out
    x, P = _init_state(cfg, b.q0)
    hE = _mag_ref(cfg)
    if use_mag and hE is None:
        # the field reference needs a sample with both acc and mag usable: run up to it without mag
        j = first_init_index(acc[k:], magc[k:])
        if j < 0:  # no such sample at all: the mag update never runs
            use_mag = False
        else:
            if j > 0:
                ekf_batch(x, P, np.zeros(3), gyr[k:k + j], acc[k:k + j], magc, False, dt, cfg.gyro_noise**2,
                          cfg.bias_noise**2, cfg.acc_noise**2, cfg.mag_noise**2, out[k:k + j], bias[k:k + j])
                k += j
            hE = earth_field_ref(acc[k], magc[k])
    if hE is None:
        hE = np.zeros(3)
    ekf_batch(x, P, hE, gyr[k:], acc[k:], magc[k:] if use_mag else magc, use_mag, dt, cfg.gyro_noise**2,
              cfg.bias_noise**2, cfg.acc_noise**2, cfg.mag_noise**2, out[k:], bias[k:])
    return (out, bias) if return_bias else out
