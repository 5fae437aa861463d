"""Typed records passed from one pipeline stage to the next.

Frames and units follow :mod:`margnet.core.frames`: world ENU, body FLU, quaternions
``[w, x, y, z]`` body-to-world, angles in rad, SI units everywhere (the unit is in
each field name). Arrays are float64, one row per sample, uniformly sampled at
``rate_hz`` unless a record says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Trajectory:
    """Desired motion of the test bench (maneuvers / rough -> sim).

    ``q_d`` holds the six joint coordinates of the bench:
    ``[x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad]`` (world ENU position of the MARG
    unit, ZYX Euler angles of its body frame, *unwrapped*: a flip is roll going
    0 -> 2 pi continuously). ``qd_d`` and ``qdd_d`` are its first and second time
    derivatives, consistent with ``q_d`` (feed-forward for the bench controllers).
    """

    name: str
    kind: str
    rate_hz: float
    t_s: np.ndarray  # (N,)
    q_d: np.ndarray  # (N, 6)
    qd_d: np.ndarray  # (N, 6)
    qdd_d: np.ndarray  # (N, 6)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.n / self.rate_hz)


@dataclass
class TruthRecord:
    """True state of the MARG unit produced by the test bench (sim, 1 kHz)."""

    t_s: np.ndarray  # (N,)
    pos_m: np.ndarray  # (N, 3) world ENU
    vel_mps: np.ndarray  # (N, 3) world ENU
    acc_mps2: np.ndarray  # (N, 3) world ENU, true (external) acceleration, gravity excluded
    quat_wxyz: np.ndarray  # (N, 4) body -> world
    gyr_rads: np.ndarray  # (N, 3) body FLU angular rate
    sf_mps2: np.ndarray  # (N, 3) body specific force R^T (a - g_world)
    mag_uT: np.ndarray  # (N, 3) body magnetic field (Earth field + disturbances), noise-free
    joints: np.ndarray  # (N, 6) bench joint coordinates [x, y, z, roll, pitch, yaw]
    rate_hz: float


@dataclass
class MargRecord:
    """MARG sensor readings in the sensor (body FLU) frame.

    ``mag_uT`` may be None (IMU-only platforms); ``baro_m`` is barometric altitude
    (m, relative), None when absent.
    """

    t_s: np.ndarray  # (N,)
    acc_mps2: np.ndarray  # (N, 3) specific force, +g on the up axis at rest
    gyr_rads: np.ndarray  # (N, 3)
    mag_uT: np.ndarray | None  # (N, 3)
    rate_hz: float
    baro_m: np.ndarray | None = None  # (N,)
    source: str = ""

    @property
    def n(self) -> int:
        return int(self.t_s.shape[0])


@dataclass
class OrientationRecord:
    """Output of an orientation filter (filters -> features / dataset / evaluate)."""

    name: str  # "EKF", "GRD", "VQF", ...
    quat_wxyz: np.ndarray  # (N, 4) body -> world ENU, w >= 0
    euler_rad: np.ndarray  # (N, 3) [roll, pitch, yaw], ranges of frames.quat_to_euler
    acc_ext_mps2: np.ndarray  # (N, 3) world ENU external acceleration R(q) A - g_E (eq. 7)


@dataclass
class Scenario:
    """One database scenario: ground truth plus noisy sensors at the raw rate."""

    name: str
    kind: str
    truth: TruthRecord
    marg: MargRecord
    meta: dict[str, Any] = field(default_factory=dict)
