"""External (true) acceleration from an attitude estimate (paper eq. 7)."""

from __future__ import annotations

import numpy as np

from margnet.core import frames
from margnet.core.errors import DataError


def external_acceleration(quat_wxyz, acc_mps2) -> np.ndarray:
    """``alpha = R(q) A - g_E`` with ``g_E = [0, 0, GRAVITY_MPS2]`` (world ENU, m/s^2), row-wise.

    ``A`` is the accelerometer's specific force in the body frame (+g on the up axis at
    rest), so at rest with a correct attitude ``alpha = 0``; the result is the external
    acceleration in ENU with gravity removed (the paper's EKFa / GRDa / VQFa).

    Parameters
    ----------
    quat_wxyz : (N,4) body -> ENU quaternions.
    acc_mps2 : (N,3) accelerometer samples (m/s^2). Rows that are non-finite give NaN rows
        (there is no measurement to rotate); every other row is finite.

    Raises
    ------
    DataError
        If the quaternions are non-finite or the shapes do not match.
    """
    q = np.asarray(quat_wxyz, dtype=float)
    a = np.asarray(acc_mps2, dtype=float)
    if q.shape[:-1] != a.shape[:-1] or q.shape[-1] != 4 or a.shape[-1] != 3:
        raise DataError(f"external_acceleration: quaternions {q.shape} and accelerations {a.shape} do not match")
    if not np.all(np.isfinite(q)):
        raise DataError("external_acceleration: quaternions hold non-finite values")
    return frames.quat_rotate(q, a) + frames.G_WORLD_MPS2
