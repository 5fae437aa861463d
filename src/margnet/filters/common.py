"""Pieces shared by the orientation filters: input checks, initial attitude, numba quaternion kernels.

Invalid samples (the same rule for every filter, batch and streaming alike):

* a gyroscope sample with a NaN/inf component is treated as *zero rotation* for that
  step (the attitude is held; the EKF still grows its covariance);
* an accelerometer sample that is non-finite or has zero norm skips the accelerometer
  correction of that step (gyro-only predict);
* a magnetometer sample that is non-finite or has zero norm skips the magnetometer
  correction (GRD falls back to its IMU update, the EKF to the accelerometer update).

So a filter never emits a NaN quaternion. Before the first sample with a valid
accelerometer (and, for 9-axis filters, magnetometer) reading the filter is
*uninitialised* and outputs the identity quaternion; it then initialises its attitude
from that sample (:func:`quat_from_acc_mag` / :func:`quat_from_acc`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from margnet.core import frames
from margnet.core.errors import ConfigError, DataError
from margnet.core.records import MargRecord

#: Rotation of +90 deg about z: NWU world -> ENU world (``q_enu = Q_NWU_TO_ENU (x) q_nwu``).
Q_NWU_TO_ENU = np.array([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])


def check_gain(name: str, value, positive: bool = False) -> float:
    """Return ``float(value)``; raise :class:`ConfigError` if it is not finite (or not > 0 / >= 0)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    if positive and v <= 0:
        raise ConfigError(f"{name} must be > 0, got {v}")
    if not positive and v < 0:
        raise ConfigError(f"{name} must be >= 0, got {v}")
    return v


def valid_vec(v: np.ndarray) -> bool:
    """True when the 3-vector is finite and not all zero (usable as a direction)."""
    return bool(np.all(np.isfinite(v)) and np.any(v != 0.0))


def quat_from_acc(acc) -> np.ndarray:
    """Attitude (``w >= 0``) from one accelerometer sample: roll and pitch, yaw = 0.

    Parameters
    ----------
    acc : array_like, (3,)
        Specific force in the body frame (any unit; only the direction is used).
    """
    a = np.asarray(acc, dtype=float)
    roll = math.atan2(a[1], a[2])
    pitch = math.atan2(-a[0], math.hypot(a[1], a[2]))
    return frames.quat_canonical(frames.quat_from_euler([roll, pitch, 0.0]))


def quat_from_acc_mag(acc, mag) -> np.ndarray:
    """Attitude (``w >= 0``, body -> ENU) from one accelerometer and magnetometer sample (TRIAD).

    Up is the accelerometer direction; east is ``mag x up`` (so the horizontal field
    points to world +y, magnetic north); north completes the frame. Falls back to
    :func:`quat_from_acc` when the field is parallel to gravity.
    """
    up = np.asarray(acc, dtype=float)
    up = up / np.linalg.norm(up)
    east = np.cross(np.asarray(mag, dtype=float), up)
    ne = np.linalg.norm(east)
    if not ne > 1e-12 * np.linalg.norm(mag):
        return quat_from_acc(acc)
    east /= ne
    north = np.cross(up, east)
    # rows of R (body -> world) are the world axes expressed in body coordinates
    return frames.matrix_to_quat(np.stack([east, north, up]))


def check_marg(marg: MargRecord, need_mag: bool, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Validate a record for a batch filter run; returns C-contiguous float64 ``gyr, acc, mag``.

    Raises
    ------
    DataError
        On bad shapes, non-positive rate, non-monotonic time, a missing magnetometer for a
        9-axis filter, or an input with no usable sample at all.
    """
    src = marg.source or None
    n = marg.n
    if not (np.isfinite(marg.rate_hz) and marg.rate_hz > 0):
        raise DataError(f"{name}: rate_hz must be positive and finite, got {marg.rate_hz}", src)
    t = np.asarray(marg.t_s, dtype=float)
    if t.ndim != 1 or n < 1:
        raise DataError(f"{name}: t_s must be a non-empty 1-D array, got shape {t.shape}", src)
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise DataError(f"{name}: time t_s is not finite and strictly increasing", src)
    arrs = {}
    for key, a in (("gyr_rads", marg.gyr_rads), ("acc_mps2", marg.acc_mps2), ("mag_uT", marg.mag_uT)):
        if a is None:
            arrs[key] = None
            continue
        a = np.ascontiguousarray(a, dtype=np.float64)
        if a.shape != (n, 3):
            raise DataError(f"{name}: {key} has shape {a.shape}, expected ({n}, 3)", src)
        arrs[key] = a
    gyr, acc, mag = arrs["gyr_rads"], arrs["acc_mps2"], arrs["mag_uT"]
    if gyr is None or acc is None:
        raise DataError(f"{name}: needs gyroscope and accelerometer channels", src)
    if need_mag and mag is None:
        raise DataError(f"{name}: needs a magnetometer channel (use the 6-axis variant {name}6)", src)
    if _nb_first_row(gyr, gyr, False, False) < 0:
        raise DataError(f"{name}: the gyroscope holds no finite sample", src)
    if _nb_first_row(acc, acc, True, False) < 0:
        raise DataError(f"{name}: the accelerometer holds no finite, non-zero sample", src)
    if need_mag and first_init_index(acc, mag) < 0:
        raise DataError(f"{name}: no sample has both a valid accelerometer and magnetometer reading", src)
    return gyr, acc, (mag if need_mag else None)


@njit(cache=True)
def _nb_first_row(a, b, nonzero, with_b):  # pragma: no cover - numba
    """First row of ``a`` (N, 3) that is finite (and, with ``nonzero``, not all zero), and so is ``b``'s
    row when ``with_b``; -1 when none. A scan that stops at the first hit: on a clean record that
    is row 0, where the numpy masks (``np.all(np.isfinite(a), axis=1)``, ...) cost ~50 ms a
    filter run on a 1-hour log."""
    for i in range(a.shape[0]):
        if nonzero:
            ok = nb_valid3(a[i, 0], a[i, 1], a[i, 2])
        else:
            ok = nb_finite3(a[i, 0], a[i, 1], a[i, 2])
        if ok and with_b:
            ok = nb_valid3(b[i, 0], b[i, 1], b[i, 2])
        if ok:
            return i
    return -1


def first_init_index(acc: np.ndarray, mag: np.ndarray | None) -> int:
    """Index of the first sample usable for initialisation (valid acc, and mag when given); -1 if none."""
    a = np.ascontiguousarray(acc, dtype=np.float64)
    return int(_nb_first_row(a, a if mag is None else np.ascontiguousarray(mag, dtype=np.float64), True,
                             mag is not None))


def as_quat0(q0) -> np.ndarray:
    """Validate a user-given initial quaternion ``[w, x, y, z]`` (normalised copy)."""
    q = np.asarray(q0, dtype=float).reshape(-1)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) == 0:
        raise ConfigError(f"initial quaternion must be 4 finite numbers, not all zero; got {q0!r}")
    return q / np.linalg.norm(q)


def sample_period_s(rate_hz) -> float:
    """Sample period ``1 / rate_hz`` (s); raises :class:`ConfigError` unless the rate is finite and > 0."""
    return 1.0 / check_gain("rate_hz", rate_hz, positive=True)


def startup_quat(acc: np.ndarray, mag: np.ndarray | None, use_mag: bool) -> np.ndarray | None:
    """Initial attitude (body -> ENU) from one sample, or None while the sample is unusable.

    Parameters
    ----------
    acc : ndarray, (3,)
        Accelerometer sample (m/s^2).
    mag : ndarray, (3,) or None
        Magnetometer sample (uT); only read when ``use_mag``.
    use_mag : bool
        9-axis start-up (TRIAD, needs a usable ``mag``) or 6-axis (yaw = 0).
    """
    if not valid_vec(acc) or (use_mag and not valid_vec(mag)):
        return None
    return quat_from_acc_mag(acc, mag) if use_mag else quat_from_acc(acc)


class StreamingFilter:
    """Start-up shared by the streaming EKF and GRD: ``update(gyr, acc, mag) -> quat_wxyz``.

    The filter outputs the identity until the first usable sample (module doc), then
    initialises from it and steps. Subclasses set ``config_cls`` and implement
    ``_reset(q0)`` (state at attitude ``q0``, body -> ENU), ``_step(g, a, m)`` and the
    ``quat_wxyz`` property.

    Parameters
    ----------
    rate_hz : float
        Sampling rate (Hz); the step is ``1 / rate_hz``.
    cfg : the subclass's config, optional
    use_mag : bool
        False gives the 6-axis variant (heading starts at yaw = 0).
    q0_wxyz : array_like, optional
        Initial attitude (body -> ENU); default: from the first usable acc/mag sample.
    """

    config_cls: type

    def __init__(self, rate_hz: float, cfg=None, use_mag: bool = True, q0_wxyz=None):
        self.cfg = cfg or self.config_cls()
        self.dt = sample_period_s(rate_hz)
        self.use_mag = bool(use_mag)
        self.initialized = False
        self._reset(np.array([1.0, 0.0, 0.0, 0.0]))
        if q0_wxyz is not None:
            self._reset(as_quat0(q0_wxyz))
            self.initialized = True

    def _reset(self, q0: np.ndarray) -> None:
        raise NotImplementedError

    def _step(self, g: np.ndarray, a: np.ndarray, m: np.ndarray) -> None:
        raise NotImplementedError

    @property
    def quat_wxyz(self) -> np.ndarray:
        raise NotImplementedError

    def update(self, gyr, acc, mag=None) -> np.ndarray:
        """Process one sample (rad/s, m/s^2, uT) and return the attitude (4,)."""
        g = np.asarray(gyr, dtype=float)
        a = np.asarray(acc, dtype=float)
        m = np.zeros(3) if (mag is None or not self.use_mag) else np.asarray(mag, dtype=float)
        if g.shape != (3,) or a.shape != (3,) or m.shape != (3,):
            raise ConfigError(f"{type(self).__name__}.update expects three 3-vectors (gyr, acc, mag)")
        if not self.initialized:
            q0 = startup_quat(a, m, self.use_mag)
            if q0 is None:
                return self.quat_wxyz  # identity until a usable sample arrives
            self._reset(q0)
            self.initialized = True
        self._step(g, a, m)
        return self.quat_wxyz


@dataclass
class BatchStart:
    """Checked inputs and start-up of a batch EKF / GRD run (:func:`batch_start`).

    Attributes
    ----------
    dt : float
        Sample period (s).
    gyr, acc : ndarray, (N,3)
        C-contiguous float64 inputs.
    mag : ndarray, (N,3) or (1,3)
        Magnetometer; a (1,3) zero placeholder when ``use_mag`` is False (numba wants an array).
    use_mag : bool
        A magnetometer was given (9-axis run).
    out : ndarray, (N,4)
        Output quaternions, every row the identity.
    k : int
        First sample the filter runs from (rows before it stay the identity); -1 when
        no sample is usable, so the whole output stays the identity.
    q0 : ndarray, (4,) or None
        Attitude (body -> ENU) the filter starts from at sample ``k``; None when ``k < 0``.
    """

    dt: float
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    use_mag: bool
    out: np.ndarray
    k: int
    q0: np.ndarray | None


def batch_start(gyr, acc, mag, rate_hz: float, q0_wxyz=None) -> BatchStart:
    """The prologue of ``run_ekf`` / ``run_grd``: arrays, sample period and the start-up sample.

    With ``q0_wxyz`` the run starts at sample 0 from that attitude; otherwise at the first
    usable sample (:func:`first_init_index`), initialised from it as the streaming filters do.
    """
    dt = sample_period_s(rate_hz)
    use_mag = mag is not None
    gyr = np.ascontiguousarray(gyr, dtype=np.float64)
    acc = np.ascontiguousarray(acc, dtype=np.float64)
    magc = np.ascontiguousarray(mag, dtype=np.float64) if use_mag else np.zeros((1, 3))
    out = np.empty((gyr.shape[0], 4))
    out[:] = (1.0, 0.0, 0.0, 0.0)
    if q0_wxyz is not None:
        k, q0 = 0, as_quat0(q0_wxyz)
    else:
        k = first_init_index(acc, magc if use_mag else None)
        q0 = None if k < 0 else startup_quat(acc[k], magc[k] if use_mag else None, use_mag)
    return BatchStart(dt, gyr, acc, magc, use_mag, out, k, q0)


# --- numba kernels -------------------------------------------------------------------------


@njit(cache=True)
def nb_finite3(x, y, z):
    """True when all three components are finite."""
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(z)


@njit(cache=True)
def nb_valid3(x, y, z):
    """True when finite and not all zero (a usable direction)."""
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and (x != 0.0 or y != 0.0 or z != 0.0)


@njit(cache=True)
def nb_canonical_into(q, out, i):
    """Write ``q`` normalised with ``w >= 0`` into row ``i`` of ``out``."""
    s = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        s = -s
    out[i, 0] = q[0] * s
    out[i, 1] = q[1] * s
    out[i, 2] = q[2] * s
    out[i, 3] = q[3] * s
