"""VQF (Laidig & Seel, Information Fusion 2023) through the ``vqf`` package, 9D and 6D.

``vqf.VQF`` outputs ``quat9D`` as body -> ENU (x east, y north, z up) -- our convention --
and ``quat6D`` with an arbitrary (drifting) heading. The causal filter is used by default
(the same filter as the streaming class, sample for sample); ``offline=True`` switches to
``vqf.offlineVQF`` (acausal smoothing, batch only).

Invalid samples follow :mod:`.common`: non-finite gyro samples are fed as zero rate,
non-finite accelerometer/magnetometer samples as ``[0, 0, 0]``, which VQF itself skips
(it ignores all-zero acc and mag samples), so no NaN enters the C++ core.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from margnet.core.errors import ConfigError
from margnet.filters.common import check_gain, sample_period_s


@dataclass
class VQFConfig:
    """VQF settings (the package's defaults; see ``vqf.VQF`` for their meaning).

    Attributes
    ----------
    tau_acc_s : float
        Accelerometer low-pass time constant (s).
    tau_mag_s : float
        Magnetometer update time constant (s).
    motion_bias_est, rest_bias_est, mag_dist_rejection : bool
        VQF's gyro-bias estimation in motion / at rest and magnetic disturbance rejection.
    offline : bool
        Use ``vqf.offlineVQF`` (acausal) in the batch API.
    """

    tau_acc_s: float = 3.0
    tau_mag_s: float = 9.0
    motion_bias_est: bool = True
    rest_bias_est: bool = True
    mag_dist_rejection: bool = True
    offline: bool = False

    def __post_init__(self):
        self.tau_acc_s = check_gain("vqf.tau_acc_s", self.tau_acc_s, positive=True)
        self.tau_mag_s = check_gain("vqf.tau_mag_s", self.tau_mag_s, positive=True)
        for k in ("motion_bias_est", "rest_bias_est", "mag_dist_rejection", "offline"):
            if not isinstance(getattr(self, k), bool):
                raise ConfigError(f"vqf.{k} must be true/false, got {getattr(self, k)!r}")

    def params(self) -> dict:
        """Keyword arguments for ``vqf.VQF`` / ``vqf.offlineVQF``."""
        return dict(tauAcc=self.tau_acc_s, tauMag=self.tau_mag_s, motionBiasEstEnabled=self.motion_bias_est,
                    restBiasEstEnabled=self.rest_bias_est, magDistRejectionEnabled=self.mag_dist_rejection)


def _sanitise(a: np.ndarray) -> np.ndarray:
    """C-contiguous float64 copy with non-finite rows replaced by zeros."""
    a = np.array(a, dtype=np.float64, order="C", copy=True)
    a[~np.all(np.isfinite(a), axis=1)] = 0.0
    return a


def _canonical(q: np.ndarray) -> np.ndarray:
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def run_vqf(gyr, acc, mag, rate_hz: float, cfg: VQFConfig | None = None) -> np.ndarray:
    """Batch VQF over arrays (N,3); ``mag=None`` gives the 6D quaternion. Returns (N,4), ``w >= 0``."""
    import vqf

    cfg = cfg or VQFConfig()
    ts = sample_period_s(rate_hz)
    g, a = _sanitise(gyr), _sanitise(acc)
    m = None if mag is None else _sanitise(mag)
    if cfg.offline:
        out = vqf.offlineVQF(g, a, m, ts, cfg.params())
    else:
        out = vqf.VQF(ts, **cfg.params()).updateBatch(g, a, m)
    return _canonical(out["quat6D"] if m is None else out["quat9D"])


class VQFFilter:
    """Streaming VQF: ``update(gyr, acc, mag) -> quat_wxyz`` (9D body -> ENU, or 6D when ``use_mag=False``)."""

    def __init__(self, rate_hz: float, cfg: VQFConfig | None = None, use_mag: bool = True):
        import vqf

        self.cfg = cfg or VQFConfig()
        if self.cfg.offline:
            raise ConfigError("vqf.offline is acausal and has no streaming form; use the batch API")
        self.use_mag = bool(use_mag)
        self._f = vqf.VQF(sample_period_s(rate_hz), **self.cfg.params())

    @property
    def quat_wxyz(self) -> np.ndarray:
        """Current attitude (``w >= 0``)."""
        return _canonical(self._f.getQuat9D() if self.use_mag else self._f.getQuat6D())

    def update(self, gyr, acc, mag=None) -> np.ndarray:
        """Process one sample (rad/s, m/s^2, uT) and return the attitude (4,)."""
        g = _sanitise(np.reshape(gyr, (1, 3)))[0]
        a = _sanitise(np.reshape(acc, (1, 3)))[0]
        if self.use_mag and mag is not None:
            self._f.update(g, a, _sanitise(np.reshape(mag, (1, 3)))[0])
        else:
            self._f.update(g, a)
        return self.quat_wxyz
