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

from margnet.core.errors import DataError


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
    (m, relative), None when absent. ``meta``: what the reader did to the data, e.g.
    ``meta["plausibility"]`` (:mod:`margnet.io.limits`: the spike mode and the samples masked).
    """

    t_s: np.ndarray  # (N,)
    acc_mps2: np.ndarray  # (N, 3) specific force, +g on the up axis at rest
    gyr_rads: np.ndarray  # (N, 3)
    mag_uT: np.ndarray | None  # (N, 3)
    rate_hz: float
    baro_m: np.ndarray | None = None  # (N,)
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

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


@dataclass
class DatasetSource:
    """Where a :class:`ChannelTable` came from; stored with a trained model as ``meta["dataset"]``.

    Attributes
    ----------
    path : dataset file (None for tables built from arrays or records)
    sha256 : hex SHA-256 of the dataset file's bytes
    source_db_sha256 : SHA-256 of the database the dataset was built from
    rate_hz : NN sampling rate, Hz
    config : the dataset's build config (``DatasetConfig`` as a dict), so ``estimate`` and
        ``validate`` recompute the same channels without the dataset file
    samples : samples per split of the whole dataset (``train``, ``validation``, ``test``)
    """

    path: str | None = None
    sha256: str | None = None
    source_db_sha256: str | None = None
    rate_hz: float | None = None
    config: dict[str, Any] | None = None
    samples: dict[str, int] = field(default_factory=dict)

    def to_meta(self) -> dict[str, Any]:
        """The JSON-ready ``dataset`` entry of a model file."""
        return {"path": self.path, "sha256": self.sha256, "source_db_sha256": self.source_db_sha256,
                "samples": dict(self.samples), "rate_hz": self.rate_hz, "config": self.config}


@dataclass
class ChannelTable:
    """Network inputs and targets of one split, as handed to the network (dataset -> nn).

    Unpacks as ``X, Y, seg = table``, so it goes wherever an ``(X, Y, seg)`` tuple does.

    Attributes
    ----------
    X : (N, d) raw inputs, one column per entry of ``columns``
    Y : (N, 3) target: true external acceleration, m/s^2, world ENU (gravity excluded)
    seg : (N,) int scenario index (position in ``scenarios``); samples in time order inside
        a scenario, scenarios in split order
    columns : column names (``margnet.features.channels.columns(spec)``)
    units : unit of each column (``"m/s2"``, ``"rad/s"``, ``"uT"``, ``"rad"``, ``"1"``, ...)
    spec : channel spec of the columns (e.g. ``"AccGyrMagGRDeIMUf"``), None if unknown
    rate_hz : sampling rate of the rows, Hz (None if unknown)
    split : split name (``"train"``, ``"validation"``, ``"test"``, ``"all"``, or ``""``)
    scenarios : scenario names, in ``seg`` order
    source : provenance (dataset file, hashes, rate, build config), None if unknown
    """

    X: np.ndarray
    Y: np.ndarray
    seg: np.ndarray
    columns: list[str]
    units: list[str]
    spec: str | None = None
    rate_hz: float | None = None
    split: str = ""
    scenarios: list[str] = field(default_factory=list)
    source: DatasetSource | None = None

    def __post_init__(self):
        xs, ys, ss = np.shape(self.X), np.shape(self.Y), np.shape(self.seg)
        if len(xs) != 2 or len(ys) != 2 or ys[0] != xs[0] or ss != xs[:1]:
            raise DataError(f"channel table: X {xs}, Y {ys}, seg {ss} do not describe (N, d), (N, 3), (N,)")
        if len(self.columns) != xs[1] or len(self.units) != xs[1]:
            raise DataError(f"channel table: {len(self.columns)} columns / {len(self.units)} units "
                            f"for {xs[1]} inputs")

    @property
    def n(self) -> int:
        return int(self.X.shape[0])

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(X, Y, seg)``."""
        return self.X, self.Y, self.seg

    def __iter__(self):
        return iter((self.X, self.Y, self.seg))


@dataclass
class EstimateRecord:
    """A trained model's estimate on one record (real -> user): what ``margnet estimate`` writes.

    Attributes
    ----------
    t_s : (M,) s from the first NN-rate sample
    acc_mps2 : (M, 3) external acceleration, world ENU, gravity removed (the network output)
    vel_mps : (M, 3) velocity, world ENU, by double integration over windows
    pos_m : (M, 3) position, world ENU
    quat_wxyz : (M, 4) orientation body -> world ENU of the filter named in ``meta["attitude"]``
    window : (M,) integration window of each sample (-1 at rest)
    rest : (M,) bool, zero-velocity samples
    meta : JSON-ready description (model, spec, rate, config, resets, ...)
    """

    t_s: np.ndarray
    acc_mps2: np.ndarray
    vel_mps: np.ndarray
    pos_m: np.ndarray
    quat_wxyz: np.ndarray
    window: np.ndarray
    rest: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict (arrays not copied)."""
        return {"t_s": self.t_s, "acc_mps2": self.acc_mps2, "vel_mps": self.vel_mps, "pos_m": self.pos_m,
                "quat_wxyz": self.quat_wxyz, "window": self.window, "rest": self.rest, "meta": self.meta}
