"""MARG sensor error model (paper eq. 3) with quantisation, saturation and bias random walk.

    Omega = (I + dS_W) M_W (w + w_vib)   + w_bias(t) + mu
    A     = (I + dS_A) M_A (f + a_vib)   + a_0       + nu
    H     = (I + dS_H) M_H (B_si h + b_hi) + h_0     + eps
    baro  = z + drift(t) + eta

``f = R^T (a - g_world)`` is the true specific force (the paper's ``alpha + g``), ``w`` the
true body rate, ``h`` the true body field (Earth + disturbances). Per scenario we draw
scale factors ``dS`` (diagonal, uniform +-scale), misalignment ``M = I + E`` (off-diagonal
uniform +-cross_axis), biases (uniform +-bias), soft iron ``B_si = I + S`` (``S`` symmetric,
uniform +-soft_iron) and hard iron ``b_hi``. The gyro bias then random-walks
(``w_bias(t) = w_bias(0) + sigma_rw W(t)``), as does the barometer drift.

White noise: a one-sided density ``N`` (unit/sqrt(Hz)) sampled at ``fs`` has per-sample
standard deviation ``N sqrt(fs / 2)`` -- the convention of Welch's one-sided PSD, with
which the tests measure it back. The magnetometer and barometer are specified by an
RMS noise per sample (HMC5883L "noise floor 2 mG", BMP180 0.17 m).

Outputs are saturated at the full-scale range and quantised to the LSB (round to
nearest). Defaults follow the paper's Table 1 (MPU6050 at +-2000 deg/s and +-16 g,
16-bit; HMC5883L +-8 G; BMP180 0.17 m). The HMC5883L line of Table 1 is not
self-consistent (12 bits cannot resolve 2 mG over +-8 G); we keep the range (+-8 G) and
the 2 mG resolution and noise floor, which are what shape the signal.

Motor vibration is a *sensor-side* term (the mount shakes the chip; the rigid body's
true acceleration does not contain it): a sinusoid plus a 2nd harmonic at the motor
frequency ``f_vib sqrt(T / g)`` with amplitude ``A_vib T / g``, where ``T = f_z`` is the
specific thrust the accelerometer sees; different amplitude and phase per axis.

Bias ranges are the residuals after a flight controller's start-up calibration (the
MPU6050 datasheet's uncalibrated zero-rate offset is +-20 deg/s and zero-g offset
+-50/80 mg; Betaflight removes those at boot). Configure larger values to model an
uncalibrated sensor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..frames import GRAVITY_MPS2
from ..records import MargRecord, TruthRecord

DEG = np.pi / 180.0


@dataclass
class SensorConfig:
    """Sensor error knobs. Units are in the field names (dps = deg/s, g = 9.81 m/s^2)."""

    ideal: bool = False  # no errors, noise, vibration, quantisation or saturation: sensors = truth
    # gyroscope (MPU6050)
    gyr_noise_dps_rthz: float = 0.005
    gyr_range_dps: float = 2000.0
    gyr_lsb_dps: float = 4000.0 / 65536  # 16-bit over +-2000 deg/s
    gyr_bias_dps: float = 1.0
    gyr_bias_rw_dps_rts: float = 0.002
    gyr_scale: float = 0.03
    gyr_cross_axis: float = 0.02
    gyr_vib_dps: float = 0.5
    # accelerometer (MPU6050)
    acc_noise_ug_rthz: float = 400.0
    acc_range_g: float = 16.0
    acc_lsb_g: float = 32.0 / 65536  # 16-bit over +-16 g
    acc_bias_mps2: float = 0.1
    acc_scale: float = 0.03
    acc_cross_axis: float = 0.02
    acc_vib_mps2: tuple[float, float] = (1.0, 4.0)
    vib_freq_hz: tuple[float, float] = (100.0, 250.0)
    vib_harmonic: float = 0.3
    # magnetometer (HMC5883L)
    mag_noise_uT: float = 0.2  # 2 mG RMS per sample
    mag_range_uT: float = 800.0  # +-8 G
    mag_lsb_uT: float = 0.2  # 2 mG resolution
    mag_bias_uT: float = 1.0
    mag_scale: float = 0.05
    mag_cross_axis: float = 0.02
    soft_iron: float = 0.05
    hard_iron_uT: float = 5.0
    # barometer (BMP180)
    baro_noise_m: float = 0.17
    baro_drift_m_rts: float = 0.02

    def __post_init__(self):
        for name, v in vars(self).items():
            vals = v if isinstance(v, tuple) else (v,)
            if name != "ideal" and any((not np.isfinite(x)) or x < 0 for x in vals):
                raise ConfigError(f"sensors.{name} must be finite and >= 0, got {v}")
        for name in ("gyr_range_dps", "acc_range_g", "mag_range_uT"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"sensors.{name} must be positive")
        for name in ("acc_vib_mps2", "vib_freq_hz"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ConfigError(f"sensors.{name}: low {lo} > high {hi}")
        if max(self.gyr_scale, self.acc_scale, self.mag_scale, self.soft_iron) >= 0.5:
            raise ConfigError("sensors: scale / soft-iron errors must stay below 0.5 (50 %)")

    def noise_sigma(self, rate_hz: float) -> dict[str, float]:
        """Per-sample white-noise standard deviations in SI units at ``rate_hz``."""
        half_bw = np.sqrt(rate_hz / 2.0)
        return {"gyr_rads": self.gyr_noise_dps_rthz * DEG * half_bw,
                "acc_mps2": self.acc_noise_ug_rthz * 1e-6 * GRAVITY_MPS2 * half_bw,
                "mag_uT": self.mag_noise_uT, "baro_m": self.baro_noise_m}


@dataclass
class SensorErrors:
    """Per-scenario draws of the deterministic error terms of eq. 3 (SI units)."""

    gyr_T: np.ndarray  # (3,3) (I + dS) M
    gyr_bias_rads: np.ndarray  # (3,) initial bias
    acc_T: np.ndarray
    acc_bias_mps2: np.ndarray
    mag_T: np.ndarray
    mag_bias_uT: np.ndarray  # h_0
    soft_iron: np.ndarray  # (3,3) B_si
    hard_iron_uT: np.ndarray  # (3,) b_hi
    vib_freq_hz: float
    vib_amp_mps2: float
    vib_axis: np.ndarray  # (3,) per-axis gains
    vib_phase: np.ndarray  # (2, 3) phases of fundamental and harmonic (rad)

    @classmethod
    def ideal(cls) -> SensorErrors:
        eye, z = np.eye(3), np.zeros(3)
        return cls(eye, z, eye.copy(), z.copy(), eye.copy(), z.copy(), eye.copy(), z.copy(), 0.0, 0.0, z.copy(),
                   np.zeros((2, 3)))

    def as_meta(self) -> dict:
        return {k: (np.round(v, 9).tolist() if isinstance(v, np.ndarray) else round(float(v), 9))
                for k, v in vars(self).items()}


def _transfer(rng, scale, cross):
    """``(I + dS) M`` with diagonal scale errors and off-diagonal misalignment / cross-axis terms."""
    dS = np.diag(rng.uniform(-scale, scale, 3))
    M = np.eye(3) + rng.uniform(-cross, cross, (3, 3)) * (1 - np.eye(3))
    return (np.eye(3) + dS) @ M


def draw_errors(cfg: SensorConfig, rng: np.random.Generator) -> SensorErrors:
    """Draw one scenario's sensor errors (identity / zeros when ``cfg.ideal``)."""
    if cfg.ideal:
        return SensorErrors.ideal()
    u = lambda a: rng.uniform(-a, a, 3)  # noqa: E731
    S = rng.uniform(-cfg.soft_iron, cfg.soft_iron, (3, 3))
    return SensorErrors(
        gyr_T=_transfer(rng, cfg.gyr_scale, cfg.gyr_cross_axis), gyr_bias_rads=u(cfg.gyr_bias_dps * DEG),
        acc_T=_transfer(rng, cfg.acc_scale, cfg.acc_cross_axis), acc_bias_mps2=u(cfg.acc_bias_mps2),
        mag_T=_transfer(rng, cfg.mag_scale, cfg.mag_cross_axis), mag_bias_uT=u(cfg.mag_bias_uT),
        soft_iron=np.eye(3) + 0.5 * (S + S.T), hard_iron_uT=u(cfg.hard_iron_uT),
        vib_freq_hz=float(rng.uniform(*cfg.vib_freq_hz)), vib_amp_mps2=float(rng.uniform(*cfg.acc_vib_mps2)),
        vib_axis=rng.uniform(0.3, 1.0, 3), vib_phase=rng.uniform(0, 2 * np.pi, (2, 3)),
    )


def quantize(x, lsb: float, full_scale: float) -> np.ndarray:
    """Saturate at +-``full_scale`` then round to the nearest multiple of ``lsb`` (both in x's unit)."""
    y = np.clip(x, -full_scale, full_scale)
    if lsb > 0:
        y = np.round(y / lsb) * lsb
    return y


def _vibration(sf_z, err: SensorErrors, rate_hz: float, harmonic: float) -> np.ndarray:
    """Unit-amplitude-at-hover vibration waveform per axis, (N, 3); scale by the amplitude."""
    thrust = np.clip(sf_z / GRAVITY_MPS2, 0.0, None)
    freq = err.vib_freq_hz * np.sqrt(thrust)
    phase = 2 * np.pi * np.cumsum(freq) / rate_hz
    env = thrust[:, None] * err.vib_axis
    w = np.sin(phase[:, None] + err.vib_phase[0]) + harmonic * np.sin(2 * phase[:, None] + err.vib_phase[1])
    return env * w


def measure(truth: TruthRecord, cfg: SensorConfig, err: SensorErrors, seed) -> MargRecord:
    """Noisy MARG readings of one scenario from its ground truth (eq. 3).

    ``seed`` (int or ``numpy.random.SeedSequence``) feeds four independent streams
    (gyro, accelerometer, magnetometer, barometer), so changing one sensor's knobs does
    not reshuffle the others' noise.
    """
    n, rate = truth.t_s.shape[0], truth.rate_hz
    if cfg.ideal:
        return MargRecord(t_s=truth.t_s.copy(), acc_mps2=truth.sf_mps2.copy(), gyr_rads=truth.gyr_rads.copy(),
                          mag_uT=truth.mag_uT.copy(), rate_hz=rate, baro_m=truth.pos_m[:, 2].copy())
    sig = cfg.noise_sigma(rate)
    dt = 1.0 / rate
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    r_g, r_a, r_m, r_b = (np.random.default_rng(s) for s in ss.spawn(4))
    vib = _vibration(truth.sf_mps2[:, 2], err, rate, cfg.vib_harmonic)
    bias_w = err.gyr_bias_rads + np.cumsum(r_g.normal(size=(n, 3)), axis=0) * (cfg.gyr_bias_rw_dps_rts * DEG
                                                                                 * np.sqrt(dt))
    gyr = (truth.gyr_rads + vib * (cfg.gyr_vib_dps * DEG)) @ err.gyr_T.T + bias_w + sig["gyr_rads"] * r_g.normal(
        size=(n, 3))
    acc = (truth.sf_mps2 + vib * err.vib_amp_mps2) @ err.acc_T.T + err.acc_bias_mps2 + sig["acc_mps2"] * \
        r_a.normal(size=(n, 3))
    mag = (truth.mag_uT @ err.soft_iron.T + err.hard_iron_uT) @ err.mag_T.T + err.mag_bias_uT + sig["mag_uT"] * \
        r_m.normal(size=(n, 3))
    drift = np.cumsum(r_b.normal(size=n)) * (cfg.baro_drift_m_rts * np.sqrt(dt))
    baro = truth.pos_m[:, 2] + drift + sig["baro_m"] * r_b.normal(size=n)
    gyr = quantize(gyr, cfg.gyr_lsb_dps * DEG, cfg.gyr_range_dps * DEG)
    acc = quantize(acc, cfg.acc_lsb_g * GRAVITY_MPS2, cfg.acc_range_g * GRAVITY_MPS2)
    mag = quantize(mag, cfg.mag_lsb_uT, cfg.mag_range_uT)
    return MargRecord(t_s=truth.t_s.copy(), acc_mps2=acc, gyr_rads=gyr, mag_uT=mag, rate_hz=rate, baro_m=baro)
