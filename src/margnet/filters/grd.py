"""GRD: Madgwick's gradient-descent orientation filter (paper eq. 6), MARG and IMU-only.

The corrective step is Madgwick's published one (the objective ``f = [R^T g - a; R^T b - m]``
with the Earth field ``b = [bx, 0, bz]`` re-estimated every sample from the measured field,
its Jacobian, ``qdot = 1/2 q (x) [0, w] - beta * grad/|grad|``), evaluated in float64. Madgwick
formulates it in a world frame with x along magnetic north and z up (NWU); the state is kept
in that frame so the arithmetic is exactly his, and every output quaternion is rotated into
ENU: ``q_enu = Rz(+90 deg) (x) q_nwu`` (the filter dynamics are equivariant under this fixed
world rotation, so nothing else changes).

``beta`` (rad/s) is the rate at which the accelerometer/magnetometer pull the attitude;
the default is the result of ``margnet filters tune`` (see docs/filters.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from margnet.core.errors import ConfigError
from margnet.filters.common import Q_NWU_TO_ENU, StreamingFilter, batch_start, check_gain, nb_finite3, nb_valid3

#: Default gain (rad/s), chosen by ``margnet filters tune`` on simulated data (docs/filters.md).
DEFAULT_BETA = 0.075


@dataclass
class GRDConfig:
    """Gradient-descent (Madgwick) filter settings.

    Attributes
    ----------
    beta : float
        Gain (rad/s) of the normalised gradient step, >= 0 (0 is pure gyro integration).
    legacy_c_field : bool
        Reproduce Madgwick's 2011 C code, whose Earth-field reference ``b`` is half the
        measured field (``_2bx = |h_xy|``); the benchmark BROAD published its Madgwick
        results with that code. False (default) is the report's eq. (46), as in ``ahrs``.
    """

    beta: float = DEFAULT_BETA
    legacy_c_field: bool = False

    def __post_init__(self):
        self.beta = check_gain("grd.beta", self.beta)
        if not isinstance(self.legacy_c_field, bool):
            raise ConfigError(f"grd.legacy_c_field must be true/false, got {self.legacy_c_field!r}")

    @property
    def field_k(self) -> float:
        """Scale of the Earth-field reference inside the step kernel (2: report, 1: C code)."""
        return 1.0 if self.legacy_c_field else 2.0


@njit(cache=True)
def grd_step(q, gx, gy, gz, ax, ay, az, mx, my, mz, use_mag, beta, field_k, dt):
    """One Madgwick update of the NWU state ``q`` (4,) in place; see the module doc for invalid samples."""
    q0 = q[0]
    q1 = q[1]
    q2 = q[2]
    q3 = q[3]
    if not nb_finite3(gx, gy, gz):
        gx = 0.0
        gy = 0.0
        gz = 0.0
    # rate of change of quaternion from the gyroscope: 1/2 q (x) [0, w]
    qd0 = 0.5 * (-q1 * gx - q2 * gy - q3 * gz)
    qd1 = 0.5 * (q0 * gx + q2 * gz - q3 * gy)
    qd2 = 0.5 * (q0 * gy - q1 * gz + q3 * gx)
    qd3 = 0.5 * (q0 * gz + q1 * gy - q2 * gx)
    if nb_valid3(ax, ay, az) and beta > 0.0:
        r = 1.0 / math.sqrt(ax * ax + ay * ay + az * az)
        ax *= r
        ay *= r
        az *= r
        if use_mag and nb_valid3(mx, my, mz):
            r = 1.0 / math.sqrt(mx * mx + my * my + mz * mz)
            mx *= r
            my *= r
            mz *= r
            q0q0 = q0 * q0
            q0q1 = q0 * q1
            q0q2 = q0 * q2
            q0q3 = q0 * q3
            q1q1 = q1 * q1
            q1q2 = q1 * q2
            q1q3 = q1 * q3
            q2q2 = q2 * q2
            q2q3 = q2 * q3
            q3q3 = q3 * q3
            # measured field rotated into the world frame; its horizontal part defines north (x).
            # b2x, b2z are Madgwick's "2 bx", "2 bz": with field_k = 2 the reference is the measured
            # field (his report, eq. 46, and ahrs); his 2011 C code (used by BROAD) has field_k = 1.
            hx = (mx * q0q0 - 2.0 * q0 * my * q3 + 2.0 * q0 * mz * q2 + mx * q1q1 + 2.0 * q1 * my * q2
                  + 2.0 * q1 * mz * q3 - mx * q2q2 - mx * q3q3)
            hy = (2.0 * q0 * mx * q3 + my * q0q0 - 2.0 * q0 * mz * q1 + 2.0 * q1 * mx * q2 - my * q1q1
                  + my * q2q2 + 2.0 * q2 * mz * q3 - my * q3q3)
            bx = field_k * math.sqrt(hx * hx + hy * hy)
            bz = field_k * (-2.0 * q0 * mx * q2 + 2.0 * q0 * my * q1 + mz * q0q0 + 2.0 * q1 * mx * q3
                            - mz * q1q1 + 2.0 * q2 * my * q3 - mz * q2q2 + mz * q3q3)
            # objective function f (6 rows)
            fa0 = 2.0 * (q1q3 - q0q2) - ax
            fa1 = 2.0 * (q0q1 + q2q3) - ay
            fa2 = 1.0 - 2.0 * (q1q1 + q2q2) - az
            fm0 = bx * (0.5 - q2q2 - q3q3) + bz * (q1q3 - q0q2) - mx
            fm1 = bx * (q1q2 - q0q3) + bz * (q0q1 + q2q3) - my
            fm2 = bx * (q0q2 + q1q3) + bz * (0.5 - q1q1 - q2q2) - mz
            # gradient J^T f
            s0 = (-2.0 * q2 * fa0 + 2.0 * q1 * fa1 - bz * q2 * fm0 + (-bx * q3 + bz * q1) * fm1
                  + bx * q2 * fm2)
            s1 = (2.0 * q3 * fa0 + 2.0 * q0 * fa1 - 4.0 * q1 * fa2 + bz * q3 * fm0 + (bx * q2 + bz * q0) * fm1
                  + (bx * q3 - 2.0 * bz * q1) * fm2)
            s2 = (-2.0 * q0 * fa0 + 2.0 * q3 * fa1 - 4.0 * q2 * fa2 + (-2.0 * bx * q2 - bz * q0) * fm0
                  + (bx * q1 + bz * q3) * fm1 + (bx * q0 - 2.0 * bz * q2) * fm2)
            s3 = (2.0 * q1 * fa0 + 2.0 * q2 * fa1 + (-2.0 * bx * q3 + bz * q1) * fm0
                  + (-bx * q0 + bz * q2) * fm1 + bx * q1 * fm2)
        else:
            # IMU-only objective: gravity direction alone
            fa0 = 2.0 * (q1 * q3 - q0 * q2) - ax
            fa1 = 2.0 * (q0 * q1 + q2 * q3) - ay
            fa2 = 1.0 - 2.0 * (q1 * q1 + q2 * q2) - az
            s0 = -2.0 * q2 * fa0 + 2.0 * q1 * fa1
            s1 = 2.0 * q3 * fa0 + 2.0 * q0 * fa1 - 4.0 * q1 * fa2
            s2 = -2.0 * q0 * fa0 + 2.0 * q3 * fa1 - 4.0 * q2 * fa2
            s3 = 2.0 * q1 * fa0 + 2.0 * q2 * fa1
        sn = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2 + s3 * s3)
        # at the exact optimum (e.g. right after initialising from this very sample) the gradient
        # is rounding noise and normalising it would kick the attitude by beta*dt in a random
        # direction: skip the correction below a threshold far under any sensor noise
        if sn > 1e-12:
            sn = beta / sn
            qd0 -= sn * s0
            qd1 -= sn * s1
            qd2 -= sn * s2
            qd3 -= sn * s3
    q0 += qd0 * dt
    q1 += qd1 * dt
    q2 += qd2 * dt
    q3 += qd3 * dt
    r = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    q[0] = q0 * r
    q[1] = q1 * r
    q[2] = q2 * r
    q[3] = q3 * r


@njit(cache=True)
def _nwu_to_enu_into(q, out, i):
    """``out[i] = canonical(Rz(90) (x) q)`` for an NWU state ``q`` (no temporary: this runs per sample)."""
    c = math.sqrt(0.5)
    w = c * (q[0] - q[3])
    x = c * (q[1] - q[2])
    y = c * (q[2] + q[1])
    z = c * (q[3] + q[0])
    s = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        s = -s
    out[i, 0] = w * s
    out[i, 1] = x * s
    out[i, 2] = y * s
    out[i, 3] = z * s


@njit(cache=True)
def grd_batch(q_nwu, gyr, acc, mag, use_mag, beta, field_k, dt, out):
    """Run :func:`grd_step` over all samples from state ``q_nwu`` (mutated); ENU quaternions into ``out``."""
    n = gyr.shape[0]
    for i in range(n):
        if use_mag:
            grd_step(q_nwu, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1], acc[i, 2],
                     mag[i, 0], mag[i, 1], mag[i, 2], True, beta, field_k, dt)
        else:
            grd_step(q_nwu, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1], acc[i, 2],
                     0.0, 0.0, 0.0, False, beta, field_k, dt)
        _nwu_to_enu_into(q_nwu, out, i)


def enu_to_nwu(q_enu: np.ndarray) -> np.ndarray:
    """NWU-world quaternion of an ENU-world one (``Rz(-90 deg) (x) q``)."""
    c = Q_NWU_TO_ENU
    w, x, y, z = q_enu
    # conj(c) (x) q with c = [s, 0, 0, s]
    s = c[0]
    return np.array([s * (w + z), s * (x + y), s * (y - x), s * (z - w)])


class GRDFilter(StreamingFilter):
    """Streaming GRD filter: ``update(gyr, acc, mag) -> quat_wxyz`` (body -> ENU, ``w >= 0``).

    Parameters
    ----------
    rate_hz : float
        Sampling rate (Hz); the step is ``1 / rate_hz``.
    cfg : GRDConfig, optional
    use_mag : bool
        False gives the IMU-only variant (GRD6; heading from the initial yaw = 0).
    q0_wxyz : array_like, optional
        Initial attitude (body -> ENU); default: from the first valid acc/mag sample.
    """

    config_cls = GRDConfig

    def __init__(self, rate_hz: float, cfg: GRDConfig | None = None, use_mag: bool = True, q0_wxyz=None):
        super().__init__(rate_hz, cfg, use_mag, q0_wxyz)  # the NWU state outputs the ENU identity until initialised
        self._out = np.empty((1, 4))

    def _reset(self, q0: np.ndarray) -> None:
        self._q = enu_to_nwu(q0)

    @property
    def quat_wxyz(self) -> np.ndarray:
        """Current attitude, body -> ENU, ``w >= 0``."""
        _nwu_to_enu_into(self._q, self._out, 0)
        return self._out[0].copy()

    def _step(self, g: np.ndarray, a: np.ndarray, m: np.ndarray) -> None:
        grd_step(self._q, g[0], g[1], g[2], a[0], a[1], a[2], m[0], m[1], m[2], self.use_mag,
                 self.cfg.beta, self.cfg.field_k, self.dt)


def run_grd(gyr, acc, mag, rate_hz: float, cfg: GRDConfig | None = None, q0_wxyz=None) -> np.ndarray:
    """Batch GRD over arrays (N,3); ``mag=None`` runs the IMU-only variant. Returns (N,4) body -> ENU.

    Samples before the first usable one (see :mod:`.common`) output the identity, exactly
    like :class:`GRDFilter`.
    """
    cfg = cfg or GRDConfig()
    b = batch_start(gyr, acc, mag, rate_hz, q0_wxyz)
    if b.k < 0:
        return b.out
    k = b.k
    grd_batch(enu_to_nwu(b.q0), b.gyr[k:], b.acc[k:], b.mag[k:] if b.use_mag else b.mag, b.use_mag,
              float(cfg.beta), cfg.field_k, b.dt, b.out[k:])
    return b.out
