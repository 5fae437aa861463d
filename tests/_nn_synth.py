"""A realistic synthetic regression task for building and timing the networks.

The real task (paper §2.8) maps 16 MARG-derived channels (``AccGyrMagGRDeIMUf``) to the
true external acceleration in the world frame. This module imitates that map with the
same channel layout, units and scenario structure, so trainers can be tuned and timed
before (or without) a simulated database: the target ``a`` (world ENU, m/s^2) has to be
recovered from a body-frame specific force rotated by an orientation estimate whose tilt
error is itself driven by ``a`` (as a gradient-descent filter's is), plus noise. The map
is therefore nonlinear, partly predictable from the inputs and never exact (r < 1).

Test and benchmark helper (``from _nn_synth import make_task``); not part of the package.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from margnet.core.frames import G_WORLD_MPS2, GRAVITY_MPS2, euler_rates_to_body_rates, quat_from_euler, quat_rotate_inv

#: Column names of the synthetic inputs, identical to ``channels.columns("AccGyrMagGRDeIMUf")``.
COLUMNS = ("AX", "AY", "AZ", "GX", "GY", "GZ", "MX", "MY", "MZ", "GrdX", "GrdY", "GrdZ",
           "ACCmag", "GYRmag", "ACCma20", "ACCdma20")
SPEC = "AccGyrMagGRDeIMUf"


@dataclass
class SyntheticTask:
    """Inputs ``X`` (N, 16), targets ``Y`` (N, 3, m/s^2), scenario ids ``seg`` and splits."""

    X: np.ndarray
    Y: np.ndarray
    seg: np.ndarray
    splits: dict[str, np.ndarray]  # split -> scenario ids, in split order
    rate_hz: float

    def arrays(self, split: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(X, Y, seg)`` of one split, scenarios in split order (as ``Dataset.arrays``)."""
        ids = self.splits[split]
        L = int(np.count_nonzero(self.seg == ids[0]))
        rows = (ids[:, None] * L + np.arange(L)[None, :]).ravel()
        return self.X[rows], self.Y[rows], self.seg[rows]


def _smooth(rng, shape, cutoff_hz, rate_hz):
    """Zero-phase low-passed white noise with unit standard deviation along axis 1."""
    sos = signal.butter(2, cutoff_hz, fs=rate_hz, output="sos")
    x = signal.sosfiltfilt(sos, rng.standard_normal(shape), axis=1)
    return x / x.std(axis=1, keepdims=True)


def _causal_mean(x, n):
    """Mean of the last ``n`` samples along axis 1; the first sample repeats before the start."""
    pad = np.concatenate([np.repeat(x[:, :1], n - 1, axis=1), x], axis=1)
    c = np.cumsum(pad, axis=1)
    c = np.concatenate([np.zeros_like(c[:, :1]), c], axis=1)
    return (c[:, n:] - c[:, :-n]) / n


def make_task(n_scenarios: int = 500, samples: int = 500, seed: int = 0, rate_hz: float = 100.0,
              fractions: tuple[float, float, float] = (0.70, 0.15, 0.15)) -> SyntheticTask:
    """Build the task: ``n_scenarios`` scenarios of ``samples`` samples at ``rate_hz``.

    The defaults give the paper's sizes: 250 000 samples split 175 000 / 37 500 / 37 500
    by scenario (scenarios shuffled with ``seed``).
    """
    rng = np.random.default_rng(seed)
    S, L, dt = n_scenarios, samples, 1.0 / rate_hz
    # true external acceleration (world ENU), quadcopter-like magnitudes
    acc = _smooth(rng, (S, L, 3), 1.5, rate_hz) * np.array([3.0, 3.0, 1.5])
    # attitude: tilt follows the horizontal acceleration (as a multirotor's does) plus noise
    tilt_noise = _smooth(rng, (S, L, 2), 0.5, rate_hz) * 0.15
    roll = -np.arctan2(acc[..., 1], GRAVITY_MPS2) * 0.8 + tilt_noise[..., 0]
    pitch = np.arctan2(acc[..., 0], GRAVITY_MPS2) * 0.8 + tilt_noise[..., 1]
    yaw_rate = _smooth(rng, (S, L, 1), 0.3, rate_hz)[..., 0] * 0.6
    yaw = rng.uniform(-np.pi, np.pi, (S, 1)) + np.cumsum(yaw_rate, axis=1) * dt
    rpy = np.stack([roll, pitch, yaw], axis=-1)
    q = quat_from_euler(rpy)
    gyr = euler_rates_to_body_rates(rpy, np.gradient(rpy, dt, axis=1))
    gyr += rng.normal(0, 0.01, (S, L, 3)) + rng.normal(0, 0.005, (S, 1, 3))
    f = quat_rotate_inv(q, acc - G_WORLD_MPS2)
    acc_meas = f + rng.normal(0, 0.05, (S, L, 3)) + rng.normal(0, 0.05, (S, 1, 3))
    # Earth field (Szeged-like, world ENU) plus magnetic disturbances in a third of the scenarios
    m_world = np.array([0.0, 22.0, -43.0]) + _smooth(rng, (S, L, 3), 0.2, rate_hz) * (
        8.0 * (rng.uniform(size=(S, 1, 1)) < 1 / 3))
    mag = quat_rotate_inv(q, m_world) + rng.normal(0, 0.3, (S, L, 3))
    # gradient-filter-like estimate: its tilt leans towards the specific force (driven by acc),
    # with a first-order lag, a slow random error, and yaw errors from the disturbances
    b, a = signal.butter(1, 0.4, fs=rate_hz)
    a_body = quat_rotate_inv(q, acc)
    lean = signal.lfilter(b, a, np.stack([a_body[..., 1], -a_body[..., 0]], -1) / GRAVITY_MPS2, axis=1)
    err = np.concatenate([0.6 * lean, np.zeros((S, L, 1))], axis=-1)
    err += _smooth(rng, (S, L, 3), 0.05, rate_hz) * np.array([0.03, 0.03, 0.08])
    est = rpy + err
    est[..., 2] = np.angle(np.exp(1j * est[..., 2]))  # yaw wraps as a filter's output does
    amag = np.linalg.norm(acc_meas, axis=-1)
    gmag = np.linalg.norm(gyr, axis=-1)
    damag = np.diff(amag, axis=1, prepend=amag[:, :1]) / dt
    feats = np.stack([amag, gmag, _causal_mean(amag, 20), _causal_mean(damag, 20)], axis=-1)
    X = np.concatenate([acc_meas, gyr, mag, est, feats], axis=-1).reshape(S * L, 16)
    Y = acc.reshape(S * L, 3)
    seg = np.repeat(np.arange(S), L)
    order = rng.permutation(S)
    n_tr = int(round(fractions[0] * S))
    n_va = int(round(fractions[1] * S))
    splits = {"train": order[:n_tr], "validation": order[n_tr:n_tr + n_va], "test": order[n_tr + n_va:]}
    return SyntheticTask(X=X, Y=Y, seg=seg, splits=splits, rate_hz=rate_hz)
