"""Orientation filters (paper 2.6): EKF, GRD (Madgwick), VQF, and external acceleration (eq. 7).

API (docs/ARCHITECTURE.md)::

    run_filter(name, marg, cfg=None, *, q0_wxyz=None) -> OrientationRecord
        name in FILTERS = ("EKF", "GRD", "VQF", "EKF6", "GRD6", "VQF6")
    run_filter_arrays(name, *, gyr, acc, mag=None, rate_hz, **gains) -> (N,4) quat_wxyz
        numpy in (rad/s, m/s^2, uT), numpy out; mag=None runs the 6-axis variant
    external_acceleration(quat_wxyz, acc_mps2) -> (N,3)
    EKFFilter / GRDFilter / VQFFilter(rate_hz, cfg, use_mag).update(gyr, acc, mag) -> quat_wxyz
    EKFConfig, GRDConfig, VQFConfig, FilterConfig(ekf, grd, vqf)

Outputs: ``quat_wxyz`` body -> ENU with ``w >= 0``; ``euler_rad`` = ``frames.quat_to_euler``
(ZYX ``[roll, pitch, yaw]``, yaw *wrapped* to (-pi, pi], a pure per-sample function of the
quaternion; :func:`euler_continuous` unwraps roll and yaw along time when a consumer needs
continuity); ``acc_ext_mps2`` = eq. (7) in ENU. The 6-axis variants have no magnetic
heading: EKF6 / GRD6 start at yaw 0, VQF6 has VQF's arbitrary heading.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from margnet.core import frames
from margnet.core.config import from_dict
from margnet.core.errors import ConfigError
from margnet.core.records import MargRecord, OrientationRecord
from margnet.filters.common import check_marg, first_init_index
from margnet.filters.ekf import EKFConfig, EKFFilter, run_ekf
from margnet.filters.external import external_acceleration
from margnet.filters.grd import GRDConfig, GRDFilter, run_grd
from margnet.filters.vqf_filter import VQFConfig, VQFFilter, run_vqf

FILTERS = ("EKF", "GRD", "VQF", "EKF6", "GRD6", "VQF6")

__all__ = [
    "FILTERS", "EKFConfig", "EKFFilter", "FilterConfig", "GRDConfig", "GRDFilter", "VQFConfig", "VQFFilter",
    "euler_continuous", "external_acceleration", "make_filter", "run_ekf", "run_filter", "run_filter_arrays",
    "run_grd", "run_vqf",
]


@dataclass
class FilterConfig:
    """Settings of all three filters (one TOML/JSON table each: ``[ekf]``, ``[grd]``, ``[vqf]``)."""

    ekf: EKFConfig = field(default_factory=EKFConfig)
    grd: GRDConfig = field(default_factory=GRDConfig)
    vqf: VQFConfig = field(default_factory=VQFConfig)


def _split(name: str) -> tuple[str, bool]:
    if name not in FILTERS:
        raise ConfigError(f"unknown filter {name!r} (valid: {', '.join(FILTERS)})")
    return name.rstrip("6"), not name.endswith("6")


def _pick_cfg(base: str, cfg):
    """The filter's own config from ``cfg`` (None, FilterConfig, or that filter's config)."""
    kinds = {"EKF": EKFConfig, "GRD": GRDConfig, "VQF": VQFConfig}
    if cfg is None:
        return kinds[base]()
    if isinstance(cfg, FilterConfig):
        return getattr(cfg, base.lower())
    if isinstance(cfg, kinds[base]):
        return cfg
    raise ConfigError(f"{base} needs a {kinds[base].__name__} or FilterConfig, got {type(cfg).__name__}")


def run_filter(name: str, marg: MargRecord, cfg=None, *, q0_wxyz=None) -> OrientationRecord:
    """Run one filter over a whole record (numba batch loop; VQF through its C++ core).

    Parameters
    ----------
    name : str
        One of :data:`FILTERS`.
    marg : MargRecord
        Uniformly sampled body-frame readings; ``dt = 1 / marg.rate_hz``.
    cfg : FilterConfig or the filter's own config, optional
    q0_wxyz : array_like, optional
        Initial attitude (EKF / GRD only); default: from the first usable acc/mag sample.

    Returns
    -------
    OrientationRecord
        ``name`` as given; ``acc_ext_mps2`` rows are NaN exactly where the accelerometer
        sample itself is non-finite.

    Raises
    ------
    DataError
        Bad shapes / time base, a 9-axis filter without magnetometer, or no usable sample.
    ConfigError
        Unknown filter, wrong config type, non-finite gains.
    """
    base, use_mag = _split(name)
    c = _pick_cfg(base, cfg)
    gyr, acc, mag = check_marg(marg, use_mag, name)
    if base == "VQF":
        if q0_wxyz is not None:
            raise ConfigError("VQF has no initial-attitude option")
        q = run_vqf(gyr, acc, mag, marg.rate_hz, c)
    else:
        k = 0 if q0_wxyz is not None else first_init_index(acc, mag)
        if k > 0:
            warnings.warn(f"{name}: {k} leading samples before the first usable acc/mag sample output the "
                          f"identity attitude", stacklevel=2)
        run = run_ekf if base == "EKF" else run_grd
        q = run(gyr, acc, mag, marg.rate_hz, c, q0_wxyz=q0_wxyz)
    ok = np.all(np.isfinite(acc), axis=1)
    acc_ext = np.full(acc.shape, np.nan)
    acc_ext[ok] = external_acceleration(q[ok], acc[ok])
    return OrientationRecord(name=name, quat_wxyz=q, euler_rad=frames.quat_to_euler(q), acc_ext_mps2=acc_ext)


def run_filter_arrays(name: str, *, gyr, acc, mag=None, rate_hz: float, **gains) -> np.ndarray:
    """Orientation of plain numpy sensor arrays (the form ``vqf.offlineVQF`` and ``ahrs`` take).

    Parameters
    ----------
    name : str
        ``"EKF"``, ``"GRD"`` or ``"VQF"`` (``"EKF6"`` etc. also accepted, with ``mag=None``).
    gyr : (N, 3) array_like
        Gyroscope, rad/s, body FLU.
    acc : (N, 3) array_like
        Accelerometer (specific force), m/s^2, body FLU (+9.81 on the up axis at rest).
    mag : (N, 3) array_like, optional
        Magnetometer, uT, body FLU; None runs the 6-axis variant (no magnetic heading).
    rate_hz : float
        Sampling rate, Hz (samples are uniformly spaced).
    **gains
        Keys of the filter's config (:class:`GRDConfig` ``beta``, :class:`EKFConfig`
        ``acc_noise``, :class:`VQFConfig` ``tau_acc_s``, ...); defaults otherwise.

    Returns
    -------
    np.ndarray
        (N, 4) quaternions ``[w, x, y, z]`` body -> world ENU, unit norm, ``w >= 0``;
        the same as ``run_filter(name, marg, cfg).quat_wxyz``.

    Raises
    ------
    ConfigError
        Unknown filter name or gain, bad gain value, bad rate.
    DataError
        Arrays of the wrong shape or non-finite everywhere.
    """
    six = name.endswith("6")
    base = name[:-1] if six else name
    if base not in ("EKF", "GRD", "VQF") or (six and name not in FILTERS):
        raise ConfigError(f"unknown filter {name!r} (valid: EKF, GRD, VQF; mag=None gives the 6-axis variant)")
    if six and mag is not None:
        raise ConfigError(f"{name} is the 6-axis variant: pass mag=None or use {base!r}")
    try:
        rate = float(rate_hz)
    except (TypeError, ValueError):
        raise ConfigError(f"rate_hz must be a number, got {rate_hz!r}") from None
    if not (np.isfinite(rate) and rate > 0):
        raise ConfigError(f"rate_hz must be positive and finite, got {rate_hz!r}")
    kinds = {"EKF": EKFConfig, "GRD": GRDConfig, "VQF": VQFConfig}
    cfg = from_dict(kinds[base], gains, f"{base} gains")
    acc = np.asarray(acc, dtype=np.float64)
    marg = MargRecord(t_s=np.arange(acc.shape[0] if acc.ndim else 0) / rate, acc_mps2=acc,
                      gyr_rads=np.asarray(gyr, dtype=np.float64),
                      mag_uT=None if mag is None else np.asarray(mag, dtype=np.float64), rate_hz=rate,
                      source="arrays")
    return run_filter(base if mag is not None else base + "6", marg, cfg).quat_wxyz


def make_filter(name: str, rate_hz: float, cfg=None, q0_wxyz=None):
    """Streaming object for ``name`` (same step as :func:`run_filter`): ``.update(gyr, acc, mag)``."""
    base, use_mag = _split(name)
    c = _pick_cfg(base, cfg)
    if base == "VQF":
        if q0_wxyz is not None:
            raise ConfigError("VQF has no initial-attitude option")
        return VQFFilter(rate_hz, c, use_mag=use_mag)
    cls = EKFFilter if base == "EKF" else GRDFilter
    return cls(rate_hz, c, use_mag=use_mag, q0_wxyz=q0_wxyz)


def euler_continuous(euler_rad) -> np.ndarray:
    """Euler angles (N,3) with roll and yaw unwrapped along time (pitch is already continuous)."""
    e = np.array(euler_rad, dtype=float, copy=True)
    e[:, 0] = np.unwrap(e[:, 0])
    e[:, 2] = np.unwrap(e[:, 2])
    return e
