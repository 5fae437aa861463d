"""Orientation error metrics: BROAD's total / heading / inclination RMSE, plain geodesic RMSE.

BROAD (Laidig et al., Data 2021; its ``example_code/broad_utils.py``) defines, per sample,
the error quaternion *in the Earth frame* ``q_err = q_est (x) q_ref^-1`` and

* total error       ``2 acos(|w|)``                      (rotation angle of ``q_err``),
* heading error     ``2 atan(|z| / |w|)``                (its rotation about the vertical),
* inclination error ``2 acos(sqrt(w^2 + z^2))``          (the rest: tilt),

then the RMS over the samples with ``movement == 1``, ignoring samples whose reference is
NaN (``nanmean``). No heading offset is estimated or removed at evaluation time: the
benchmark's ``opt_quat`` is already expressed in the magnetic ENU frame of the IMU (the
offset between the optical frame and magnetic ENU was removed when the dataset was made),
so an estimator must output body -> ENU with north = magnetic north -- exactly our
convention.
"""

from __future__ import annotations

import math

import numpy as np

from margnet.core import frames
from margnet.core.errors import DataError

METRICS = ("total", "heading", "inclination")


def error_quat_earth(q_est, q_ref) -> np.ndarray:
    """``q_est (x) q_ref^-1`` row-wise (both normalised first), shape (N,4); NaN where ``q_ref`` is NaN."""
    qe = np.asarray(q_est, dtype=float)
    qr = np.asarray(q_ref, dtype=float)
    qe = qe / np.linalg.norm(qe, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore"):
        qr = qr / np.linalg.norm(qr, axis=-1, keepdims=True)
    out = frames.quat_mul(qe, frames.quat_conj(qr))
    with np.errstate(invalid="ignore"):
        return out / np.linalg.norm(out, axis=-1, keepdims=True)


def error_angles(q_est, q_ref) -> dict[str, np.ndarray]:
    """Per-sample total / heading / inclination errors (rad), BROAD definitions; NaN where the reference is."""
    d = error_quat_earth(q_est, q_ref)
    w, z = np.abs(d[:, 0]), np.abs(d[:, 3])
    with np.errstate(invalid="ignore"):
        return {
            "total": 2.0 * np.arccos(np.clip(w, 0.0, 1.0)),
            # arctan2(|z|, |w|) = atan(|z/w|) for w != 0 and stays defined at w = 0 (heading error 180 deg)
            "heading": 2.0 * np.arctan2(z, w),
            "inclination": 2.0 * np.arccos(np.clip(np.sqrt(w * w + z * z), 0.0, 1.0)),
        }


def broad_rmse(q_est, q_ref, movement, name: str = "") -> dict[str, float]:
    """BROAD's RMSE (deg) of total / heading / inclination error over movement samples.

    Parameters
    ----------
    q_est, q_ref : (N,4) body -> ENU quaternions ``[w, x, y, z]``; ``q_ref`` may hold NaN rows.
    movement : (N,) bool, samples that count.

    Raises
    ------
    DataError
        If the estimate holds non-finite values or no movement sample has a reference.
    """
    q_est = np.asarray(q_est, dtype=float)
    mv = np.asarray(movement).astype(bool)
    if q_est.shape != np.shape(q_ref) or mv.shape != q_est.shape[:1]:
        raise DataError(f"{name}: shapes differ: estimate {q_est.shape}, reference {np.shape(q_ref)}, "
                        f"movement {mv.shape}")
    if not np.all(np.isfinite(q_est)):
        raise DataError(f"{name}: estimated quaternions hold non-finite values")
    err = error_angles(q_est, q_ref)
    ok = mv & np.all(np.isfinite(np.asarray(q_ref, dtype=float)), axis=1)
    if not ok.any():
        raise DataError(f"{name}: no movement sample has a finite reference quaternion")
    return {k: math.degrees(math.sqrt(float(np.mean(err[k][ok] ** 2)))) for k in METRICS}


def orientation_rmse_deg(q_est, q_true) -> float:
    """RMS (deg) of the geodesic angle between estimated and true attitude (both finite)."""
    return math.degrees(math.sqrt(float(np.mean(frames.quat_angle(q_est, q_true) ** 2))))


def benchmark_madgwick_init(acc, mag) -> np.ndarray:
    """The initial attitude BROAD's ``process_data.py`` gives its Madgwick filter, as body -> ENU.

    The benchmark builds a matrix whose columns are ``x = (a x -m) x a``, ``y = a x x``,
    ``z = a`` (normalised) from the first sample, takes its quaternion as the filter state
    in Madgwick's NWU world and rotates the output by +90 deg about z. That matrix is the
    *transpose* of the body -> world rotation with axes (south, east, up), so the start is
    exact only for a level sensor heading along +-x (ENU); otherwise the filter has to
    converge from a wrong start. Reproduced here (ENU-world form: ``Rz(90) (x) q_c`` with
    ``q_c`` the quaternion of that matrix) so our GRD can match the published numbers.
    """
    a = np.asarray(acc, dtype=float)
    m = np.asarray(mag, dtype=float)
    x = np.cross(np.cross(a, -m), a)
    y = np.cross(a, x)
    M = np.column_stack([x / np.linalg.norm(x), y / np.linalg.norm(y), a / np.linalg.norm(a)])
    # the benchmark's own matrix -> quaternion formula (sqrt of the diagonal terms, signs from
    # the off-diagonal differences); it is exact for proper rotations with w > 0
    w = math.sqrt(max(0.0, 1 + M[0, 0] + M[1, 1] + M[2, 2]) / 4)
    qx = math.copysign(math.sqrt(max(0.0, 1 + M[0, 0] - M[1, 1] - M[2, 2]) / 4), M[2, 1] - M[1, 2])
    qy = math.copysign(math.sqrt(max(0.0, 1 - M[0, 0] + M[1, 1] - M[2, 2]) / 4), M[0, 2] - M[2, 0])
    qz = math.copysign(math.sqrt(max(0.0, 1 - M[0, 0] - M[1, 1] + M[2, 2]) / 4), M[1, 0] - M[0, 1])
    q_nwu = np.array([w, qx, qy, qz])
    c = math.sqrt(0.5)
    return frames.quat_mul(np.array([c, 0.0, 0.0, c]), q_nwu)
