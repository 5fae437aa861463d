"""Earth magnetic field and the magnetic disturbance generator (world ENU, uT).

Earth field: total intensity ``B``, inclination ``I`` (dip, positive downwards) and
declination ``D`` (east of north) give ``h_E = B [cos I sin D, cos I cos D, -sin I]`` in
ENU. The default is Szeged, Hungary (~48 uT, ~63 deg) with ``D = 0`` so that magnetic
and geographic north coincide (the truth yaw is then the heading a magnetometer sees).

Disturbances (in a configurable share of scenarios), both real effects of indoor and
low-altitude flight:

* **dipoles** near the path (steel structures, cables, magnets): point dipoles placed at
  a random distance ``d`` from a random point of the trajectory, with moments sized so
  the field at the path's closest approach is the drawn peak,
  ``h = (mu0 / 4 pi) (3 r_hat (m . r_hat) - m) / |r|^3`` (``mu0 / 4 pi = 0.1 uT m / (A m^2)``);
* **bursts**: transient uniform fields (e.g. a passing vehicle, current surges) with a
  Hann envelope, random direction, amplitude and duration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from margnet.core.errors import ConfigError

#: mu0 / (4 pi) in uT m / (A m^2)
MU0_4PI_UT = 0.1


@dataclass
class MagneticConfig:
    """Earth field and disturbance knobs (uT, deg, m, s)."""

    total_uT: float = 48.0
    inclination_deg: float = 63.0
    declination_deg: float = 0.0
    disturbed_share: float = 0.3
    dipoles: tuple[int, int] = (1, 3)
    dipole_peak_uT: tuple[float, float] = (5.0, 40.0)
    dipole_distance_m: tuple[float, float] = (0.4, 2.0)
    bursts_per_min: tuple[float, float] = (1.0, 4.0)
    burst_uT: tuple[float, float] = (5.0, 25.0)
    burst_duration_s: tuple[float, float] = (0.3, 3.0)
    # The flight starts where the vehicle was armed: flight controllers refuse to arm in a
    # strongly disturbed field (ArduPilot's pre-arm compass / field-strength checks), and the
    # filters initialise their heading there. Dipole moments are scaled so the disturbance at
    # the start point is at most ``start_clear_uT``, and no burst overlaps the first
    # ``start_clear_s`` (the initial hover).
    start_clear_uT: float = 3.0
    start_clear_s: float = 2.0

    def __post_init__(self):
        if self.total_uT <= 0:
            raise ConfigError(f"magnetic.total_uT must be positive, got {self.total_uT}")
        if not -90 <= self.inclination_deg <= 90:
            raise ConfigError(f"magnetic.inclination_deg must be in [-90, 90], got {self.inclination_deg}")
        if not 0 <= self.disturbed_share <= 1:
            raise ConfigError(f"magnetic.disturbed_share must be in [0, 1], got {self.disturbed_share}")
        for name in ("dipoles", "dipole_peak_uT", "dipole_distance_m", "bursts_per_min", "burst_uT",
                     "burst_duration_s"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ConfigError(f"magnetic.{name}: need 0 <= low <= high, got ({lo}, {hi})")
        if self.start_clear_uT < 0 or self.start_clear_s < 0:
            raise ConfigError("magnetic.start_clear_uT and start_clear_s must be >= 0")
        if self.dipole_distance_m[0] <= 0 or self.burst_duration_s[0] <= 0:
            raise ConfigError("magnetic.dipole_distance_m and burst_duration_s must be positive")


def earth_field_enu(cfg: MagneticConfig | None = None) -> np.ndarray:
    """Undisturbed Earth field in world ENU (uT), shape (3,)."""
    cfg = cfg or MagneticConfig()
    inc, dec = np.radians(cfg.inclination_deg), np.radians(cfg.declination_deg)
    return cfg.total_uT * np.array([np.cos(inc) * np.sin(dec), np.cos(inc) * np.cos(dec), -np.sin(inc)])


def dipole_field(pos, src, moment) -> np.ndarray:
    """Field (uT) at points ``pos`` (N,3) of a point dipole at ``src`` (3,) with ``moment`` (A m^2, 3,)."""
    r = np.asarray(pos, dtype=float) - np.asarray(src, dtype=float)
    d = np.linalg.norm(r, axis=-1, keepdims=True)
    rh = r / d
    m = np.asarray(moment, dtype=float)
    return MU0_4PI_UT * (3 * rh * np.sum(rh * m, axis=-1, keepdims=True) - m) / d**3


@dataclass
class Disturbances:
    """Drawn disturbances of one scenario (empty lists: undisturbed)."""

    dipole_pos_m: np.ndarray  # (K, 3)
    dipole_moment_Am2: np.ndarray  # (K, 3)
    burst_t0_s: np.ndarray  # (B,)
    burst_dur_s: np.ndarray  # (B,)
    burst_uT: np.ndarray  # (B, 3) peak vector, world ENU

    @classmethod
    def none(cls) -> Disturbances:
        z = np.zeros((0, 3))
        return cls(z, z.copy(), np.zeros(0), np.zeros(0), z.copy())

    @property
    def active(self) -> bool:
        return bool(len(self.dipole_pos_m) or len(self.burst_t0_s))

    def as_meta(self) -> dict:
        return {"dipoles": len(self.dipole_pos_m), "bursts": len(self.burst_t0_s),
                "dipole_pos_m": self.dipole_pos_m.round(4).tolist(),
                "dipole_moment_Am2": self.dipole_moment_Am2.round(4).tolist(),
                "burst_t0_s": self.burst_t0_s.round(4).tolist(), "burst_dur_s": self.burst_dur_s.round(4).tolist(),
                "burst_uT": self.burst_uT.round(4).tolist()}


def _unit(rng, n=None):
    v = rng.normal(size=(3,) if n is None else (n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def draw_disturbances(cfg: MagneticConfig, rng: np.random.Generator, t_s, path_m) -> Disturbances:
    """Draw the disturbances of one scenario along the (desired) path ``path_m`` (N,3) at times ``t_s``."""
    if rng.random() >= cfg.disturbed_share:
        return Disturbances.none()
    n_dip = int(rng.integers(cfg.dipoles[0], cfg.dipoles[1] + 1))
    pos, mom = np.zeros((n_dip, 3)), np.zeros((n_dip, 3))
    coarse = path_m[:: max(1, len(path_m) // 20000)]
    for k in range(n_dip):
        src = path_m[int(rng.integers(0, len(path_m)))] + rng.uniform(*cfg.dipole_distance_m) * _unit(rng)
        mdir = _unit(rng)
        # size the moment at the path's true closest approach (the path may come back nearer
        # than the point it was placed from), so the drawn peak is the peak the sensor sees:
        # |h| = 0.1 |m| / d^3 sqrt(1 + 3 cos^2 alpha), alpha = angle(m, r)
        r = coarse - src
        d_all = np.linalg.norm(r, axis=1)
        i = int(np.argmin(d_all))
        d = max(float(d_all[i]), 1e-3)
        cosa = float(np.dot(mdir, r[i] / d))
        peak = rng.uniform(*cfg.dipole_peak_uT)
        pos[k], mom[k] = src, peak * d**3 / (MU0_4PI_UT * np.sqrt(1 + 3 * cosa**2)) * mdir
    start = np.asarray(path_m[:1], dtype=float)
    h0 = float(np.linalg.norm(sum(dipole_field(start, pos[k], mom[k])[0] for k in range(n_dip))))
    if h0 > cfg.start_clear_uT:
        mom *= cfg.start_clear_uT / h0  # keep the arming spot clear (see MagneticConfig)
    dur_total = float(t_s[-1] - t_s[0])
    n_b = int(rng.poisson(rng.uniform(*cfg.bursts_per_min) * dur_total / 60.0))
    bd = rng.uniform(*cfg.burst_duration_s, size=n_b)
    t_first = t_s[0] + min(cfg.start_clear_s, dur_total)
    t0 = rng.uniform(t_first, np.maximum(t_first, t_s[-1] - bd), size=n_b)
    amp = rng.uniform(*cfg.burst_uT, size=n_b)[:, None] * _unit(rng, n_b).reshape(n_b, 3)
    order = np.argsort(t0)
    return Disturbances(pos, mom, t0[order], bd[order], amp[order])


def field_world(t_s, pos_m, dist: Disturbances, cfg: MagneticConfig) -> np.ndarray:
    """Total field (uT, world ENU) at times ``t_s`` and positions ``pos_m``: Earth + disturbances."""
    pos = np.asarray(pos_m, dtype=float)
    h = np.broadcast_to(earth_field_enu(cfg), pos.shape).copy()
    for src, m in zip(dist.dipole_pos_m, dist.dipole_moment_Am2, strict=True):
        h += dipole_field(pos, src, m)
    t = np.asarray(t_s, dtype=float)
    for t0, d, v in zip(dist.burst_t0_s, dist.burst_dur_s, dist.burst_uT, strict=True):
        i0, i1 = np.searchsorted(t, [t0, t0 + d])
        if i1 > i0:
            env = np.sin(np.pi * (t[i0:i1] - t0) / d) ** 2  # Hann window: smooth on and off
            h[i0:i1] += env[:, None] * v
    return h
