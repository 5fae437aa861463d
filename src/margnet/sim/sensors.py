"""MARG sensor error model (paper eq. 3) with the error terms of a flying quadcopter's flight controller.

    Omega = (I + dS_W) M_W (w + w_vib) + G_g (f + a_vib) + w_bias(t) + mu
    A     = (I + dS_A) M_A (f + a_vib) + a_0(t)                      + nu
    H     = (I + dS_H) M_H (B_si h + b_hi + b_mot(t)) + h_0          + eps     (held at the mag ODR)
    baro  = z + drift(t) + eta

``f = R^T (a - g_world)`` is the true specific force (the paper's ``alpha + g``), ``w`` the
true body rate, ``h`` the true body field (Earth + environment disturbances). Per scenario we
draw scale factors ``dS`` (diagonal, uniform +-scale), misalignment ``M = I + E`` (off-diagonal
uniform +-cross_axis), biases (uniform +-bias), soft iron ``B_si = I + S`` (``S`` symmetric,
uniform +-soft_iron) and hard iron ``b_hi``.

Terms a flying quadcopter adds to the datasheet model (all sensor-side: the rigid body's
true motion, i.e. the database truth, contains none of them):

* **Bias drift.** ``w_bias(t) = w_bias(0) + k_g dT(t) + sigma_rw W(t)`` and
  ``a_0(t) = a_0 + k_a dT(t)``: the board warms up during a flight (ESCs, regulator, battery),
  ``dT(t) = dT_max (1 - exp(-t / tau))``; MPU6050: ZRO variation +-20 deg/s over -40..85 C
  (<= 0.16 deg/s/C), zero-g change +-35 mg (X, Y) / +-60 mg (Z) over 0..70 C (0.5 / 0.86 mg/C).
* **Gyro g-sensitivity** ``G_g``: entries uniform +-0.1 deg/s/g (MPU6050 "linear acceleration
  sensitivity").
* **Motor vibration** (the mount shakes the chip): per motor, a tone at its rotation
  frequency ``f_vib sqrt(t_i / t_hover)`` (rpm ~ sqrt(thrust)) plus a 2nd harmonic, amplitude
  ~ thrust (imbalance force ~ rpm^2), a small per-motor rpm offset (beating); plus
  **broadband** frame vibration seen through the soft mount's base-excitation transmissibility
  ``(2 z w0 s + w0^2) / (s^2 + 2 z w0 s + w0^2)`` (resonance 60-150 Hz: it amplifies there and
  isolates above); the frame vibrates elastically only above its first bending mode (80-150 Hz,
  below it the frame moves rigidly, which is truth), RMS ~ thrust. Both on the accelerometer and
  (rocking modes) the gyro.
* **Motor-current magnetic interference** ``b_mot``: the ESC / battery leads' field is
  proportional to the currents; each motor ``i`` contributes ``c_i u_i(t)``, ``u_i`` its current
  relative to full throttle, ``u_i = (t_i / t_full)^1.5`` (momentum theory: power ~ thrust^1.5 at
  constant battery voltage), ``t_i`` the motor's thrust from the mixer of an X quad (total
  thrust = ``f_z``, torques from the true body rate: ``J w' + w x J w``), times ``1 + jitter``
  (throttle noise of the rate loop, low-passed white noise). ``sum c_i`` has the drawn
  "compassmot" magnitude at full throttle. The filters cannot tell it from the Earth field.
* **Magnetometer output data rate**: the HMC5883L updates at 75 Hz; a 1 kHz log holds the last
  value (zero-order hold).

White noise: a one-sided density ``N`` (unit/sqrt(Hz)) sampled at ``fs`` has per-sample
standard deviation ``N sqrt(fs / 2)`` -- the convention of Welch's one-sided PSD, with
which the tests measure it back. The magnetometer and barometer are specified by an
RMS noise per sample (HMC5883L "noise floor 2 mG", BMP180 0.17 m).

Outputs are saturated at the full-scale range and quantised to the LSB (round to
nearest). Defaults follow the paper's Table 1 (MPU6050 at +-2000 deg/s and +-16 g,
16-bit; HMC5883L +-8 G; BMP180 0.17 m). The HMC5883L line of Table 1 is not
self-consistent (12 bits cannot resolve 2 mG over +-8 G); we keep the range (+-8 G) and
the 2 mG resolution and noise floor, which are what shape the signal.

Bias ranges are the residuals after a flight controller's start-up calibration (the
MPU6050 datasheet's uncalibrated zero-rate offset is +-20 deg/s and zero-g offset
+-50/80 mg; Betaflight removes those at boot). Configure larger values to model an
uncalibrated sensor. Magnitudes and sources of every term: docs/sim.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.signal import bilinear, butter, lfilter

from margnet.core.errors import ConfigError
from margnet.core.frames import GRAVITY_MPS2
from margnet.core.records import MargRecord, TruthRecord

DEG = np.pi / 180.0

#: (low, high) ranges drawn per scenario
_RANGES = ("acc_vib_mps2", "vib_freq_hz", "acc_vib_broadband_mps2", "gyr_vib_broadband_dps", "frame_mode_hz",
           "mount_freq_hz", "mount_damping", "temp_rise_C", "temp_tau_s", "mag_motor_full_uT", "thrust_to_weight")


@dataclass
class SensorConfig:
    """Sensor error knobs. Units are in the field names (dps = deg/s, g = 9.81 m/s^2, C = deg Celsius)."""

    ideal: bool = False  # no errors, noise, vibration, quantisation or saturation: sensors = truth
    # gyroscope (MPU6050)
    gyr_noise_dps_rthz: float = 0.005
    gyr_range_dps: float = 2000.0
    gyr_lsb_dps: float = 4000.0 / 65536  # 16-bit over +-2000 deg/s
    gyr_bias_dps: float = 1.0
    gyr_bias_rw_dps_rts: float = 0.002
    gyr_scale: float = 0.03
    gyr_cross_axis: float = 0.02
    gyr_vib_dps: float = 0.5  # motor-tone amplitude at hover thrust
    gyr_vib_broadband_dps: tuple[float, float] = (1.0, 4.0)  # broadband RMS at hover thrust
    gyr_g_sens_dps_per_g: float = 0.1  # linear acceleration sensitivity, per entry
    gyr_temp_coeff_dps_per_C: float = 0.05  # bias drift per axis (datasheet: <= 0.16)
    # accelerometer (MPU6050)
    acc_noise_ug_rthz: float = 400.0
    acc_range_g: float = 16.0
    acc_lsb_g: float = 32.0 / 65536  # 16-bit over +-16 g
    acc_bias_mps2: float = 0.1
    acc_scale: float = 0.03
    acc_cross_axis: float = 0.02
    acc_vib_mps2: tuple[float, float] = (1.0, 3.0)  # motor-tone amplitude at hover thrust
    acc_vib_broadband_mps2: tuple[float, float] = (0.5, 2.0)  # broadband RMS at hover thrust
    acc_temp_coeff_mg_per_C: tuple[float, float, float] = (0.5, 0.5, 0.86)  # zero-g drift per axis
    vib_freq_hz: tuple[float, float] = (100.0, 250.0)  # motor rotation frequency at hover
    vib_harmonic: float = 0.3
    vib_motor_spread: float = 0.03  # per-motor rpm offset (relative, uniform +-)
    frame_mode_hz: tuple[float, float] = (80.0, 150.0)  # first elastic mode of the frame
    mount_freq_hz: tuple[float, float] = (60.0, 150.0)  # soft-mount resonance
    mount_damping: tuple[float, float] = (0.15, 0.3)  # its damping ratio
    # board temperature during the flight
    temp_rise_C: tuple[float, float] = (3.0, 15.0)
    temp_tau_s: tuple[float, float] = (60.0, 300.0)
    # magnetometer (HMC5883L)
    mag_noise_uT: float = 0.2  # 2 mG RMS per sample
    mag_range_uT: float = 800.0  # +-8 G
    mag_lsb_uT: float = 0.2  # 2 mG resolution
    mag_bias_uT: float = 1.0
    mag_scale: float = 0.05
    mag_cross_axis: float = 0.02
    mag_odr_hz: float = 75.0  # output data rate (0: a new sample every tick)
    soft_iron: float = 0.05
    hard_iron_uT: float = 5.0
    # motor-current interference ("compassmot") and the airframe that sets the motor currents
    mag_motor_full_uT: tuple[float, float] = (10.0, 50.0)  # |interference| at full throttle
    mag_motor_spread: float = 0.5  # per-motor field direction spread relative to the common one
    mag_motor_jitter: float = 0.1  # RMS relative current fluctuation (rate-loop throttle noise)
    motor_jitter_hz: float = 30.0  # its bandwidth
    thrust_to_weight: tuple[float, float] = (3.0, 5.0)  # full-throttle thrust / weight
    arm_m: float = 0.145  # centre-to-motor distance (290 mm frame)
    inertia_per_mass_m2: tuple[float, float, float] = (0.004, 0.004, 0.007)  # J / m, body x, y, z
    yaw_moment_m: float = 0.015  # rotor drag torque / thrust
    # barometer (BMP180)
    baro_noise_m: float = 0.17
    baro_drift_m_rts: float = 0.02

    def __post_init__(self):
        for name, v in vars(self).items():
            vals = v if isinstance(v, tuple) else (v,)
            if name != "ideal" and any((not np.isfinite(x)) or x < 0 for x in vals):
                raise ConfigError(f"sensors.{name} must be finite and >= 0, got {v}")
        for name in ("gyr_range_dps", "acc_range_g", "mag_range_uT", "arm_m", "yaw_moment_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"sensors.{name} must be positive")
        for name in _RANGES:
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ConfigError(f"sensors.{name}: low {lo} > high {hi}")
        if max(self.gyr_scale, self.acc_scale, self.mag_scale, self.soft_iron) >= 0.5:
            raise ConfigError("sensors: scale / soft-iron errors must stay below 0.5 (50 %)")
        if min(self.frame_mode_hz[0], self.mount_freq_hz[0], self.mount_damping[0], self.temp_tau_s[0]) <= 0:
            raise ConfigError("sensors.frame_mode_hz, mount_freq_hz, mount_damping and temp_tau_s must be positive")
        if self.thrust_to_weight[0] < 1:
            raise ConfigError(f"sensors.thrust_to_weight must be >= 1 (it must hover), got {self.thrust_to_weight}")
        if min(self.inertia_per_mass_m2) <= 0:
            raise ConfigError("sensors.inertia_per_mass_m2 must be positive")

    def noise_sigma(self, rate_hz: float) -> dict[str, float]:
        """Per-sample white-noise standard deviations in SI units at ``rate_hz``."""
        half_bw = np.sqrt(rate_hz / 2.0)
        return {"gyr_rads": self.gyr_noise_dps_rthz * DEG * half_bw,
                "acc_mps2": self.acc_noise_ug_rthz * 1e-6 * GRAVITY_MPS2 * half_bw,
                "mag_uT": self.mag_noise_uT, "baro_m": self.baro_noise_m}

    def white_noise_only(self) -> SensorConfig:
        """A copy with every non-white term off (vibration, drifts, g-sensitivity, motor field, mag ODR).

        What remains is eq. 3 as printed: scale, misalignment, constant biases, iron, white
        noise, quantisation and saturation (used by the noise-density checks).
        """
        z2 = (0.0, 0.0)
        return dataclasses.replace(
            self, gyr_bias_rw_dps_rts=0.0, gyr_vib_dps=0.0, gyr_vib_broadband_dps=z2, gyr_g_sens_dps_per_g=0.0,
            gyr_temp_coeff_dps_per_C=0.0, acc_vib_mps2=z2, acc_vib_broadband_mps2=z2,
            acc_temp_coeff_mg_per_C=(0.0, 0.0, 0.0), mag_odr_hz=0.0, mag_motor_full_uT=z2, mag_motor_jitter=0.0,
            baro_drift_m_rts=0.0)


@dataclass
class SensorErrors:
    """Per-scenario draws of the deterministic error terms (SI units)."""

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
    gyr_gsens: np.ndarray | None = None  # (3,3) rad/s per m/s^2
    gyr_temp_rads_per_C: np.ndarray | None = None  # (3,)
    acc_temp_mps2_per_C: np.ndarray | None = None  # (3,)
    temp_rise_C: float = 0.0
    temp_tau_s: float = 1.0
    vib_motor_offset: np.ndarray | None = None  # (4,) relative rpm offsets
    vib_motor_phase: np.ndarray | None = None  # (4, 2, 3) per-motor phases (rad)
    vib_bb_mps2: float = 0.0  # broadband RMS at hover
    vib_bb_rads: float = 0.0
    frame_mode_hz: float = 100.0
    mount_freq_hz: float = 80.0
    mount_damping: float = 0.2
    motor_field_uT: np.ndarray | None = None  # (4, 3) field of each motor's circuit at full current
    thrust_to_weight: float = 4.0

    @classmethod
    def ideal(cls) -> SensorErrors:
        eye, z = np.eye(3), np.zeros(3)
        return cls(eye, z, eye.copy(), z.copy(), eye.copy(), z.copy(), eye.copy(), z.copy(), 0.0, 0.0, z.copy(),
                   np.zeros((2, 3)))

    def as_meta(self) -> dict:
        return {k: (np.round(v, 9).tolist() if isinstance(v, np.ndarray) else None if v is None
                    else round(float(v), 9)) for k, v in vars(self).items()}


def _transfer(rng, scale, cross):
    """``(I + dS) M`` with diagonal scale errors and off-diagonal misalignment / cross-axis terms."""
    dS = np.diag(rng.uniform(-scale, scale, 3))
    M = np.eye(3) + rng.uniform(-cross, cross, (3, 3)) * (1 - np.eye(3))
    return (np.eye(3) + dS) @ M


def _unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def draw_errors(cfg: SensorConfig, rng: np.random.Generator) -> SensorErrors:
    """Draw one scenario's sensor errors (identity / zeros when ``cfg.ideal``)."""
    if cfg.ideal:
        return SensorErrors.ideal()
    u = lambda a: rng.uniform(-a, a, 3)  # noqa: E731
    S = rng.uniform(-cfg.soft_iron, cfg.soft_iron, (3, 3))
    err = SensorErrors(
        gyr_T=_transfer(rng, cfg.gyr_scale, cfg.gyr_cross_axis), gyr_bias_rads=u(cfg.gyr_bias_dps * DEG),
        acc_T=_transfer(rng, cfg.acc_scale, cfg.acc_cross_axis), acc_bias_mps2=u(cfg.acc_bias_mps2),
        mag_T=_transfer(rng, cfg.mag_scale, cfg.mag_cross_axis), mag_bias_uT=u(cfg.mag_bias_uT),
        soft_iron=np.eye(3) + 0.5 * (S + S.T), hard_iron_uT=u(cfg.hard_iron_uT),
        vib_freq_hz=float(rng.uniform(*cfg.vib_freq_hz)), vib_amp_mps2=float(rng.uniform(*cfg.acc_vib_mps2)),
        vib_axis=rng.uniform(0.3, 1.0, 3), vib_phase=rng.uniform(0, 2 * np.pi, (2, 3)),
    )
    # the flight-controller terms are drawn after the eq. 3 ones, so those keep their values
    g = cfg.gyr_g_sens_dps_per_g * DEG / GRAVITY_MPS2
    err.gyr_gsens = rng.uniform(-g, g, (3, 3))
    err.gyr_temp_rads_per_C = u(cfg.gyr_temp_coeff_dps_per_C * DEG)
    err.acc_temp_mps2_per_C = rng.uniform(-1, 1, 3) * np.asarray(cfg.acc_temp_coeff_mg_per_C) * 1e-3 * GRAVITY_MPS2
    err.temp_rise_C = float(rng.uniform(*cfg.temp_rise_C))
    err.temp_tau_s = float(rng.uniform(*cfg.temp_tau_s))
    err.vib_motor_offset = rng.uniform(-cfg.vib_motor_spread, cfg.vib_motor_spread, 4)
    err.vib_motor_phase = rng.uniform(0, 2 * np.pi, (4, 2, 3))
    err.vib_bb_mps2 = float(rng.uniform(*cfg.acc_vib_broadband_mps2))
    err.vib_bb_rads = float(rng.uniform(*cfg.gyr_vib_broadband_dps)) * DEG
    err.frame_mode_hz = float(rng.uniform(*cfg.frame_mode_hz))
    err.mount_freq_hz = float(rng.uniform(*cfg.mount_freq_hz))
    err.mount_damping = float(rng.uniform(*cfg.mount_damping))
    # one common direction (the battery leads carry the sum) plus a per-motor part (ESC / phase wires)
    common = _unit(rng, 1)[0]
    c = common + cfg.mag_motor_spread * _unit(rng, 4)
    full = float(rng.uniform(*cfg.mag_motor_full_uT))
    err.motor_field_uT = c * (full / max(np.linalg.norm(c.sum(0)), 1e-12))
    err.thrust_to_weight = float(rng.uniform(*cfg.thrust_to_weight))
    return err


def quantize(x, lsb: float, full_scale: float) -> np.ndarray:
    """Saturate at +-``full_scale`` then round to the nearest multiple of ``lsb`` (both in x's unit)."""
    y = np.clip(x, -full_scale, full_scale)
    if lsb > 0:
        y = np.round(y / lsb) * lsb
    return y


def motor_thrusts(sf_mps2, gyr_rads, rate_hz: float, cfg: SensorConfig) -> np.ndarray:
    """Specific thrust of each motor of an X quad (m/s^2, (N, 4)) that flies the true motion.

    Total thrust = the specific force along body z; body torques per unit mass
    ``J/m w' + w x (J/m) w`` from the true rate (``w'`` by central differences). Motors
    (front-left, front-right, rear-right, rear-left) at ``(+-d, +-d)``, ``d = arm / sqrt 2``,
    spinning CW, CCW, CW, CCW; a motor's thrust is clipped at zero (it cannot pull).
    """
    T = np.clip(sf_mps2[:, 2], 0.0, None)
    J = np.asarray(cfg.inertia_per_mass_m2)
    w = gyr_rads
    wd = np.gradient(w, 1.0 / rate_hz, axis=0) if w.shape[0] > 1 else np.zeros_like(w)
    tau = J * wd + np.cross(w, J * w)
    d = cfg.arm_m / np.sqrt(2.0)
    x = np.array([d, d, -d, -d])
    y = np.array([d, -d, -d, d])
    spin = np.array([-1.0, 1.0, -1.0, 1.0])  # yaw torque sign of each rotor's drag (CW rotor: -z)
    A = np.vstack([np.ones(4), y, -x, cfg.yaw_moment_m * spin])  # [T, tau_x, tau_y, tau_z] = A t
    t = np.column_stack([T, tau]) @ np.linalg.inv(A).T
    return np.clip(t, 0.0, None)


def _unit_lowpass_noise(rng, n: int, m: int, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """(n, m) white noise low-passed by a 2nd-order Butterworth, scaled to unit standard deviation."""
    b, a = butter(2, min(cutoff_hz / (rate_hz / 2), 0.99))
    y = lfilter(b, a, rng.normal(size=(n, m)), axis=0)
    return y / _noise_gain(b, a, rate_hz, cutoff_hz)


def _noise_gain(b, a, rate_hz: float, f_hz: float) -> float:
    """Output standard deviation of the filter ``b/a`` for unit white input (impulse-response energy)."""
    n = int(min(max(200 * rate_hz / max(f_hz, 1e-3), 1000), 200000))
    imp = np.zeros(n)
    imp[0] = 1.0
    return float(np.sqrt(np.sum(lfilter(b, a, imp) ** 2)))


def mount_filter(rate_hz: float, f0_hz: float, zeta: float):
    """Discrete base-excitation transmissibility of a soft mount, ``(2 z w0 s + w0^2) / (s^2 + 2 z w0 s + w0^2)``.

    Bilinear transform pre-warped at the resonance ``f0_hz`` (must be below Nyquist).
    """
    if not 0 < f0_hz < rate_hz / 2:
        raise ConfigError(f"sensors.mount_freq_hz {f0_hz} must be between 0 and the Nyquist frequency {rate_hz / 2}")
    w0 = 2 * np.pi * f0_hz
    fs_w = w0 / np.tan(w0 / (2 * rate_hz))  # pre-warping: the analog and digital resonances coincide
    return bilinear([2 * zeta * w0, w0**2], [1.0, 2 * zeta * w0, w0**2], fs=fs_w / 2)


def _broadband(rng, n: int, rate_hz: float, err: SensorErrors) -> np.ndarray:
    """(n, 3) frame vibration through the soft mount, unit RMS per axis (scale by amplitude and thrust).

    The frame's elastic vibration (relative to its rigid-body motion, which is the truth) only
    exists above its first bending mode: white noise high-passed there (2nd-order Butterworth),
    then shaped by the mount's transmissibility.
    """
    bh, ah = butter(2, min(err.frame_mode_hz / (rate_hz / 2), 0.99), btype="highpass")
    bm, am = mount_filter(rate_hz, err.mount_freq_hz, err.mount_damping)
    b, a = np.convolve(bh, bm), np.convolve(ah, am)
    y = lfilter(b, a, rng.normal(size=(n, 3)), axis=0)
    return y / _noise_gain(b, a, rate_hz, err.mount_freq_hz * err.mount_damping)


def _tones(t_motor, err: SensorErrors, rate_hz: float, harmonic: float) -> np.ndarray:
    """Per-motor rotation tones, (N, 3), amplitude 1 at hover thrust on the axis of gain 1.

    Motor ``i`` turns at ``f_vib (1 + offset_i) sqrt(t_i / t_hover)`` and shakes the mount with
    an amplitude ~ ``t_i / t_hover``; each motor carries 1/2 so four random-phase motors have
    the RMS of one unit tone (the single-tone amplitude of the configuration).
    """
    rel = t_motor / (GRAVITY_MPS2 / 4.0)  # thrust relative to hover, per motor
    out = np.zeros((t_motor.shape[0], 3))
    offs = err.vib_motor_offset if err.vib_motor_offset is not None else np.zeros(4)
    ph = err.vib_motor_phase if err.vib_motor_phase is not None else np.zeros((4, 2, 3))
    for i in range(4):
        phase = 2 * np.pi * np.cumsum(err.vib_freq_hz * (1 + offs[i]) * np.sqrt(rel[:, i])) / rate_hz
        # sin(p + a) and sin(2p + a) per axis from one sin / cos of p (angle addition, double angle)
        s1, c1 = np.sin(phase)[:, None], np.cos(phase)[:, None]
        s2, c2 = 2 * s1 * c1, 1 - 2 * s1 * s1
        w = s1 * np.cos(ph[i, 0]) + c1 * np.sin(ph[i, 0]) + harmonic * (s2 * np.cos(ph[i, 1]) + c2 * np.sin(ph[i, 1]))
        out += 0.5 * rel[:, i:i + 1] * w
    return out * err.vib_axis


def _hold(x, rate_hz: float, odr_hz: float) -> np.ndarray:
    """Zero-order hold of ``x`` (N, ...) sampled at ``odr_hz``: each tick repeats the last output sample."""
    if odr_hz <= 0 or odr_hz >= rate_hz:
        return x
    i = np.arange(x.shape[0])
    src = np.ceil(np.floor(i * odr_hz / rate_hz) * rate_hz / odr_hz - 1e-9).astype(np.int64)
    return x[np.minimum(src, i)]


def measure(truth: TruthRecord, cfg: SensorConfig, err: SensorErrors, seed) -> MargRecord:
    """Noisy MARG readings of one scenario from its ground truth (eq. 3 plus the flight terms).

    ``seed`` (int or ``numpy.random.SeedSequence``) feeds independent streams (gyro,
    accelerometer, magnetometer, barometer, accelerometer / gyro broadband vibration, motor
    current jitter), so changing one sensor's knobs does not reshuffle the others' noise.
    """
    n, rate = truth.t_s.shape[0], truth.rate_hz
    if cfg.ideal:
        return MargRecord(t_s=truth.t_s.copy(), acc_mps2=truth.sf_mps2.copy(), gyr_rads=truth.gyr_rads.copy(),
                          mag_uT=truth.mag_uT.copy(), rate_hz=rate, baro_m=truth.pos_m[:, 2].copy())
    sig = cfg.noise_sigma(rate)
    dt = 1.0 / rate
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    r_g, r_a, r_m, r_b, r_va, r_vg, r_mot = (np.random.default_rng(s) for s in ss.spawn(7))
    t_mot = motor_thrusts(truth.sf_mps2, truth.gyr_rads, rate, cfg)
    thrust = t_mot.sum(axis=1, keepdims=True) / GRAVITY_MPS2  # vibration envelope ~ thrust / weight
    tones = _tones(t_mot, err, rate, cfg.vib_harmonic)
    a_vib = tones * err.vib_amp_mps2
    w_vib = tones * (cfg.gyr_vib_dps * DEG)
    if err.vib_bb_mps2 > 0:
        a_vib = a_vib + thrust * _broadband(r_va, n, rate, err) * err.vib_bb_mps2
    if err.vib_bb_rads > 0:
        w_vib = w_vib + thrust * _broadband(r_vg, n, rate, err) * err.vib_bb_rads
    temp = err.temp_rise_C * (1.0 - np.exp(-(truth.t_s - truth.t_s[0]) / err.temp_tau_s))[:, None]
    bias_w = err.gyr_bias_rads + np.cumsum(r_g.normal(size=(n, 3)), axis=0) * (cfg.gyr_bias_rw_dps_rts * DEG
                                                                                 * np.sqrt(dt))
    if err.gyr_temp_rads_per_C is not None:
        bias_w = bias_w + temp * err.gyr_temp_rads_per_C
    f_chip = truth.sf_mps2 + a_vib  # what the proof masses feel
    gyr = (truth.gyr_rads + w_vib) @ err.gyr_T.T + bias_w + sig["gyr_rads"] * r_g.normal(size=(n, 3))
    if err.gyr_gsens is not None:
        gyr = gyr + f_chip @ err.gyr_gsens.T
    acc = f_chip @ err.acc_T.T + err.acc_bias_mps2 + sig["acc_mps2"] * r_a.normal(size=(n, 3))
    if err.acc_temp_mps2_per_C is not None:
        acc = acc + temp * err.acc_temp_mps2_per_C
    h_board = truth.mag_uT @ err.soft_iron.T + err.hard_iron_uT
    if err.motor_field_uT is not None and np.any(err.motor_field_uT):
        u = np.clip(t_mot / (err.thrust_to_weight * GRAVITY_MPS2 / 4.0), 0.0, 1.0) ** 1.5
        if cfg.mag_motor_jitter > 0:
            u = u * (1.0 + cfg.mag_motor_jitter * _unit_lowpass_noise(r_mot, n, 4, rate, cfg.motor_jitter_hz))
        h_board = h_board + u @ err.motor_field_uT
    mag = h_board @ err.mag_T.T + err.mag_bias_uT + sig["mag_uT"] * r_m.normal(size=(n, 3))
    mag = _hold(mag, rate, cfg.mag_odr_hz)
    drift = np.cumsum(r_b.normal(size=n)) * (cfg.baro_drift_m_rts * np.sqrt(dt))
    baro = truth.pos_m[:, 2] + drift + sig["baro_m"] * r_b.normal(size=n)
    gyr = quantize(gyr, cfg.gyr_lsb_dps * DEG, cfg.gyr_range_dps * DEG)
    acc = quantize(acc, cfg.acc_lsb_g * GRAVITY_MPS2, cfg.acc_range_g * GRAVITY_MPS2)
    mag = quantize(mag, cfg.mag_lsb_uT, cfg.mag_range_uT)
    return MargRecord(t_s=truth.t_s.copy(), acc_mps2=acc, gyr_rads=gyr, mag_uT=mag, rate_hz=rate, baro_m=baro)
