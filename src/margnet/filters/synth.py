"""Small synthetic MARG sequences with exact ground truth (tests, benchmark; not the paper's simulator).

The attitude follows a smooth random body rate (sum of sinusoids), integrated exactly
per sample (``q_{k+1} = q_k (x) exp(w_k dt / 2)``, the gyro reading ``w_k`` held over the
step); the sensors are the exact body-frame gravity, Earth field and external
acceleration plus white noise and an optional constant gyro bias.
"""

from __future__ import annotations

import numpy as np

from margnet.core import frames
from margnet.core.records import MargRecord

#: Earth field used by the synthetic sequences (uT, ENU; ~Central Europe, no declination).
EARTH_FIELD_UT = np.array([0.0, 21.0, -44.0])


def _smooth(rng, n, rate_hz, amp, n_sines=4, f_max=0.5):
    t = np.arange(n) / rate_hz
    out = np.zeros((n, 3))
    for j in range(3):
        for _ in range(n_sines):
            f = rng.uniform(0.02, f_max)
            out[:, j] += amp / n_sines * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    return out


def synthetic_marg(n: int, rate_hz: float = 100.0, seed: int = 0, *, rate_amp_rads: float = 1.5,
                   acc_amp_mps2: float = 0.5, gyr_noise: float = 0.005, acc_noise: float = 0.05,
                   mag_noise: float = 0.3, gyr_bias=(0.0, 0.0, 0.0), field_uT=EARTH_FIELD_UT,
                   q0_wxyz=None, quiet_start_s: float = 0.0) -> tuple[MargRecord, np.ndarray, np.ndarray]:
    """A random rotating/accelerating MARG sequence.

    ``quiet_start_s`` ramps rate and acceleration up from zero over that time (a start at
    rest, so the filters' initialisation from the first sample is exact up to noise).

    Returns
    -------
    (MargRecord, q_true (N,4) body -> ENU, acc_true (N,3) world ENU external acceleration, m/s^2)
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    w = _smooth(rng, n, rate_hz, rate_amp_rads)
    a_ext = _smooth(rng, n, rate_hz, acc_amp_mps2, f_max=1.0)
    if quiet_start_s > 0:
        ramp = np.clip(np.arange(n) / rate_hz / quiet_start_s, 0.0, 1.0)[:, None] ** 2
        w *= ramp
        a_ext *= ramp
    q = np.empty((n, 4))
    q[0] = frames.quat_canonical(frames.quat_from_euler(rng.uniform(-0.5, 0.5, 3)) if q0_wxyz is None
                                 else np.asarray(q0_wxyz, dtype=float))
    steps = frames.quat_from_rotvec(w * dt)
    for k in range(n - 1):
        q[k + 1] = frames.quat_mul(q[k], steps[k])
        q[k + 1] /= np.linalg.norm(q[k + 1])
    q = frames.quat_canonical(q)
    # sample k is read at the start of step k: the attitude q[k] and the rate held until k + 1
    sf = frames.quat_rotate_inv(q, a_ext - frames.G_WORLD_MPS2)
    mag = frames.quat_rotate_inv(q, np.broadcast_to(np.asarray(field_uT, dtype=float), (n, 3)))
    gyr = w + np.asarray(gyr_bias, dtype=float) + gyr_noise * rng.standard_normal((n, 3))
    acc = sf + acc_noise * rng.standard_normal((n, 3))
    mag = mag + mag_noise * rng.standard_normal((n, 3))
    rec = MargRecord(t_s=np.arange(n) * dt, acc_mps2=acc, gyr_rads=gyr, mag_uT=mag, rate_hz=rate_hz,
                     source=f"synthetic(seed={seed})")
    return rec, q, a_ext


def axis_aligned_rotations() -> np.ndarray:
    """The 24 proper rotations that map coordinate axes onto coordinate axes, as (24,3,3) matrices."""
    import itertools

    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            for i, (j, s) in enumerate(zip(perm, signs, strict=True)):
                m[i, j] = s
            if np.linalg.det(m) > 0:
                mats.append(m)
    return np.array(mats)


def static_marg(q_wxyz, n: int, rate_hz: float = 100.0, field_uT=EARTH_FIELD_UT) -> MargRecord:
    """Noise-free readings of a sensor at rest in attitude ``q_wxyz`` (body -> ENU)."""
    q = np.asarray(q_wxyz, dtype=float)
    acc = np.tile(frames.quat_rotate_inv(q, -frames.G_WORLD_MPS2), (n, 1))
    mag = np.tile(frames.quat_rotate_inv(q, np.asarray(field_uT, dtype=float)), (n, 1))
    return MargRecord(t_s=np.arange(n) / rate_hz, acc_mps2=acc, gyr_rads=np.zeros((n, 3)), mag_uT=mag,
                      rate_hz=rate_hz, source="static")
