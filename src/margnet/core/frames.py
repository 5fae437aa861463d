"""Quaternion and frame conventions: the one place they are defined.

Conventions
-----------
* World frame: **ENU** (x east, y north, z up). Gravity points along -z:
  ``g_vec = (0, 0, -GRAVITY_MPS2)``; an accelerometer at rest reads ``+GRAVITY_MPS2``
  on the axis that points up (specific force ``f = R^T (a - g_vec)``).
* Body / sensor frame: **FLU** (x forward, y left, z up).
* Quaternions are scalar-first ``[w, x, y, z]`` (``quat_wxyz``), unit norm, and rotate
  body vectors into the world frame: ``v_world = q (x) v_body (x) q*``; ``R(q)`` is the
  matching body-to-world rotation matrix. ``q`` and ``-q`` are the same rotation;
  :func:`quat_canonical` picks ``w >= 0``.
* Euler angles are intrinsic **ZYX** (yaw, then pitch, then roll):
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``. Ranges returned by :func:`quat_to_euler`:
  roll in (-pi, pi], pitch in [-pi/2, pi/2], yaw in (-pi, pi]. Arrays of Euler angles
  are always ordered ``[roll, pitch, yaw]`` in radians.

Other frames met in data (conversions below): NED (aerospace, Betaflight world),
NWU (``ahrs`` package), FRD (aerospace body, Betaflight body).

scipy's :class:`~scipy.spatial.transform.Rotation` stores scalar-last quaternions;
:func:`to_rotation` / :func:`from_rotation` are the only crossings.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

#: Local gravity magnitude used everywhere (m/s^2); Szeged, Hungary is ~9.808.
GRAVITY_MPS2 = 9.81
#: Gravity vector in the world ENU frame (m/s^2).
G_WORLD_MPS2 = np.array([0.0, 0.0, -GRAVITY_MPS2])


def _as_quat(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f"quaternion arrays need a last axis of 4 (w, x, y, z), got {q.shape}")
    return q


def quat_normalize(q) -> np.ndarray:
    """Return ``q / |q|`` along the last axis; raises on zero-norm quaternions."""
    q = _as_quat(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0) or not np.all(np.isfinite(n)):
        raise ValueError("cannot normalise a zero-norm or non-finite quaternion")
    return q / n


def quat_canonical(q) -> np.ndarray:
    """Unit quaternion with ``w >= 0`` (the same rotation, one sign; ties at ``w = 0`` broken by x, y, z)."""
    q = quat_normalize(q)
    # sign of the first non-zero component (w unless w == 0 exactly), so ties are stable
    lead = np.take_along_axis(q, np.argmax(q != 0, axis=-1)[..., None], axis=-1)
    return np.where(lead < 0, -q, q)


def quat_conj(q) -> np.ndarray:
    """Conjugate ``[w, -x, -y, -z]`` (the inverse rotation of a unit quaternion)."""
    q = _as_quat(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_mul(p, q) -> np.ndarray:
    """Hamilton product ``p (x) q`` (apply ``q`` first, then ``p``), broadcasting."""
    p = _as_quat(p)
    q = _as_quat(q)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_to_matrix(q) -> np.ndarray:
    """Body-to-world rotation matrices ``R(q)``, shape ``(..., 3, 3)``."""
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def matrix_to_quat(R) -> np.ndarray:
    """Quaternion (``w >= 0``) of body-to-world rotation matrices ``(..., 3, 3)``."""
    R = np.asarray(R, dtype=float)
    flat = R.reshape(-1, 3, 3)
    q = from_rotation(Rotation.from_matrix(flat))
    return quat_canonical(q).reshape(R.shape[:-2] + (4,))


def quat_rotate(q, v) -> np.ndarray:
    """Rotate body vectors into the world frame: ``R(q) @ v`` (broadcasting)."""
    return np.einsum("...ij,...j->...i", quat_to_matrix(q), np.asarray(v, dtype=float))


def quat_rotate_inv(q, v) -> np.ndarray:
    """Rotate world vectors into the body frame: ``R(q)^T @ v`` (broadcasting)."""
    return np.einsum("...ji,...j->...i", quat_to_matrix(q), np.asarray(v, dtype=float))


def to_rotation(q) -> Rotation:
    """scipy ``Rotation`` from our scalar-first quaternions."""
    q = quat_normalize(q)
    return Rotation.from_quat(np.roll(q, -1, axis=-1))


def from_rotation(r: Rotation) -> np.ndarray:
    """Our scalar-first quaternions from a scipy ``Rotation``."""
    return np.roll(r.as_quat(), 1, axis=-1)


def quat_from_euler(rpy) -> np.ndarray:
    """Quaternion from ZYX Euler angles ``[roll, pitch, yaw]`` (rad), shape ``(..., 3)``."""
    rpy = np.asarray(rpy, dtype=float)
    if rpy.shape[-1] != 3:
        raise ValueError(f"Euler arrays need a last axis of 3 (roll, pitch, yaw), got {rpy.shape}")
    hr, hp, hy = np.moveaxis(rpy / 2.0, -1, 0)
    cr, sr, cp, sp, cy, sy = np.cos(hr), np.sin(hr), np.cos(hp), np.sin(hp), np.cos(hy), np.sin(hy)
    return np.stack(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ],
        axis=-1,
    )


def quat_to_euler(q) -> np.ndarray:
    """ZYX Euler angles ``[roll, pitch, yaw]`` (rad) of unit quaternions.

    Ranges: roll and yaw in (-pi, pi], pitch in [-pi/2, pi/2]. At pitch = +-pi/2
    (gimbal lock) roll and yaw are not unique; the returned pair still reproduces
    the rotation.
    """
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    r21, r22 = 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    r10, r00 = 2 * (x * y + w * z), 1 - 2 * (y * y + z * z)
    r20 = 2 * (x * z - w * y)
    cp = np.hypot(r00, r10)
    # atan2 with hypot keeps pitch accurate near +-90 deg where arcsin loses digits
    pitch = np.arctan2(-r20, cp)
    lock = cp < 1e-9
    roll = np.where(lock, 0.0, np.arctan2(r21, r22))
    # at gimbal lock only yaw -+ roll is defined: put it all in yaw (roll = 0)
    yaw_lock = np.arctan2(2 * (w * z - x * y), 1 - 2 * (x * x + z * z))
    yaw = np.where(lock, yaw_lock, np.arctan2(r10, r00))
    return np.stack([roll, pitch, yaw], axis=-1)


def euler_rates_to_body_rates(rpy, rpy_dot) -> np.ndarray:
    """Body angular rate ``omega_b`` (rad/s) from ZYX Euler angles and their derivatives."""
    rpy = np.asarray(rpy, dtype=float)
    rpy_dot = np.asarray(rpy_dot, dtype=float)
    r, p = rpy[..., 0], rpy[..., 1]
    dr, dp, dy = np.moveaxis(rpy_dot, -1, 0)
    sr, cr, sp, cp = np.sin(r), np.cos(r), np.sin(p), np.cos(p)
    return np.stack([dr - dy * sp, dp * cr + dy * sr * cp, -dp * sr + dy * cr * cp], axis=-1)


def quat_angle(p, q) -> np.ndarray:
    """Geodesic angle (rad, in [0, pi]) between rotations ``p`` and ``q``."""
    d = np.abs(np.sum(quat_normalize(p) * quat_normalize(q), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def quat_from_rotvec(rv) -> np.ndarray:
    """Quaternion from rotation vectors (axis * angle, rad)."""
    rv = np.asarray(rv, dtype=float)
    ang = np.linalg.norm(rv, axis=-1, keepdims=True)
    half = ang / 2.0
    # sin(half)/ang -> 1/2 as ang -> 0; use the series below 1e-8 to avoid 0/0.
    k = np.where(ang > 1e-8, np.sin(half) / np.where(ang > 0, ang, 1.0), 0.5 - ang**2 / 48.0)
    return np.concatenate([np.cos(half), rv * k], axis=-1)


# --- frame conversions -----------------------------------------------------------------
# Each matrix maps a vector's coordinates in the named frame to its coordinates in ours.

#: NED world -> ENU world (x<->y swap, z flipped).
NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: NWU world -> ENU world (rotation of -90 deg about z).
NWU_TO_ENU = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
#: FRD body -> FLU body (y and z flipped).
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])


def convert_world_quat(q, world_to_enu: np.ndarray, body_to_flu: np.ndarray | None = None):
    """Re-express body-to-world quaternions given in another world/body frame pair.

    ``q`` rotates body vectors (frame B') into world W'; the result rotates FLU body
    vectors into ENU: ``R = C_w @ R' @ C_b^T`` with ``C_w = world_to_enu``,
    ``C_b = body_to_flu`` (identity when None).
    """
    Rp = quat_to_matrix(q)
    Cb = np.eye(3) if body_to_flu is None else body_to_flu
    return matrix_to_quat(world_to_enu @ Rp @ Cb.T)


def wrap_angle(a) -> np.ndarray:
    """Wrap angles (rad) into (-pi, pi]."""
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)
