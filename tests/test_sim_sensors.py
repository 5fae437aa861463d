"""Sensor model (eq. 3) and magnetic field: noise-off equality, noise densities, quantisation, disturbances."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.signal import welch

from margnet.core.errors import ConfigError
from margnet.core.frames import GRAVITY_MPS2, quat_to_matrix
from margnet.core.records import Trajectory, TruthRecord
from margnet.sim.magnetic import MagneticConfig, dipole_field, draw_disturbances, earth_field_enu, field_world
from margnet.sim.sensors import SensorConfig, SensorErrors, draw_errors, measure, quantize
from margnet.sim.simulate import SimConfig, Task, simulate_scenario

RATE = 1000.0
IDEAL = SimConfig(sensors=SensorConfig(ideal=True), magnetic=MagneticConfig(disturbed_share=0.0)).resolved()
IDEAL = dataclasses.replace(IDEAL, bench=dataclasses.replace(IDEAL.bench, model_error=0.0))


def _traj(q0, rate_vec, n=4000, kind="test"):
    t = np.arange(n) / RATE
    q0, v = np.asarray(q0, float), np.asarray(rate_vec, float)
    return Trajectory(name="000_test", kind=kind, rate_hz=RATE, t_s=t, q_d=q0 + t[:, None] * v,
                      qd_d=np.tile(v, (n, 1)), qdd_d=np.zeros((n, 6)))


def _rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def test_noise_off_constant_velocity_equals_analytic():
    """Level flight at constant velocity: f = (0, 0, g), w = 0, h = Rz(-yaw) h_E, exactly."""
    yaw = 0.4
    tr = _traj([1.0, 2.0, 3.0, 0.0, 0.0, yaw], [2.0, -1.0, 0.5, 0.0, 0.0, 0.0])
    sc = simulate_scenario(Task(0, "000_test", "test", tr.duration_s, 1, tr), IDEAL)
    n = tr.n
    f_an = np.tile([0.0, 0.0, GRAVITY_MPS2], (n, 1))
    c, s = np.cos(yaw), np.sin(yaw)
    h_an = np.tile(np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ earth_field_enu(IDEAL.magnetic), (n, 1))
    assert _rel(sc.marg.acc_mps2, f_an) <= 1e-9
    assert np.abs(sc.marg.gyr_rads).max() <= 1e-9
    assert _rel(sc.marg.mag_uT, h_an) <= 1e-9
    np.testing.assert_allclose(sc.truth.pos_m, tr.q_d[:, :3], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sc.marg.baro_m, tr.q_d[:, 2], rtol=1e-12)


@pytest.mark.parametrize("axis", ["roll", "yaw"])
def test_noise_off_pure_rotation_equals_analytic(axis):
    """Constant-rate rotation about body x (roll) or world z (yaw) at 2 rad/s."""
    w = 2.0
    rates = [0, 0, 0, w, 0, 0] if axis == "roll" else [0, 0, 0, 0, 0, w]
    tr = _traj([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], rates)
    sc = simulate_scenario(Task(0, "000_test", "test", tr.duration_s, 2, tr), IDEAL)
    a = w * tr.t_s
    c, s = np.cos(a), np.sin(a)
    hE = earth_field_enu(IDEAL.magnetic)
    if axis == "roll":  # R = Rx(a): f = Rx^T g_up, h = Rx^T h_E
        gyr = np.column_stack([np.full(tr.n, w), 0 * a, 0 * a])
        f = GRAVITY_MPS2 * np.column_stack([0 * a, s, c])
        h = np.column_stack([np.full(tr.n, hE[0]), c * hE[1] + s * hE[2], -s * hE[1] + c * hE[2]])
    else:  # R = Rz(a)
        gyr = np.column_stack([0 * a, 0 * a, np.full(tr.n, w)])
        f = np.tile([0.0, 0.0, GRAVITY_MPS2], (tr.n, 1))
        h = np.column_stack([c * hE[0] + s * hE[1], -s * hE[0] + c * hE[1], np.full(tr.n, hE[2])])
    assert _rel(sc.marg.gyr_rads, gyr) <= 1e-9
    assert _rel(sc.marg.acc_mps2, f) <= 1e-9
    assert _rel(sc.marg.mag_uT, h) <= 1e-9


def _static_truth(n=60000, rate=RATE):
    t = np.arange(n) / rate
    hE = earth_field_enu()
    z = np.zeros((n, 3))
    return TruthRecord(t_s=t, pos_m=z.copy(), vel_mps=z.copy(), acc_mps2=z.copy(),
                       quat_wxyz=np.tile([1.0, 0, 0, 0], (n, 1)), gyr_rads=z.copy(),
                       sf_mps2=np.tile([0, 0, GRAVITY_MPS2], (n, 1)), mag_uT=np.tile(hE, (n, 1)),
                       joints=np.zeros((n, 6)), rate_hz=rate)


def test_noise_density_matches_configuration():
    """Welch one-sided PSD of the measured noise (incl. quantisation) is within 10 % of the configured density."""
    cfg = SensorConfig().white_noise_only()
    truth = _static_truth()
    err = draw_errors(cfg, np.random.default_rng(3))
    m = measure(truth, cfg, err, 7)
    sig = cfg.noise_sigma(RATE)
    want = {"gyr_rads": cfg.gyr_noise_dps_rthz * np.pi / 180, "acc_mps2": cfg.acc_noise_ug_rthz * 1e-6 * GRAVITY_MPS2,
            "mag_uT": sig["mag_uT"] / np.sqrt(RATE / 2), "baro_m": sig["baro_m"] / np.sqrt(RATE / 2)}
    got = {}
    for key in want:
        x = np.atleast_2d(getattr(m, key).T).T
        x = x - x.mean(0)  # removes the (constant) bias, scale and misalignment terms of a static sensor
        _, p = welch(x, fs=RATE, nperseg=4096, axis=0)
        got[key] = np.sqrt(p[5:-5].mean(0))  # skip DC and the Nyquist edge
        np.testing.assert_allclose(got[key], want[key], rtol=0.10, err_msg=key)


def test_deterministic_part_of_eq3_and_ideal_switch():
    cfg = dataclasses.replace(SensorConfig().white_noise_only(), gyr_noise_dps_rthz=0, acc_noise_ug_rthz=0,
                              mag_noise_uT=0, baro_noise_m=0, gyr_lsb_dps=0, acc_lsb_g=0, mag_lsb_uT=0)
    truth = _static_truth(n=100)
    truth.gyr_rads[:] = [0.1, -0.2, 0.3]
    err = draw_errors(cfg, np.random.default_rng(1))
    m = measure(truth, cfg, err, 1)
    np.testing.assert_allclose(m.gyr_rads, truth.gyr_rads @ err.gyr_T.T + err.gyr_bias_rads, rtol=1e-14)
    np.testing.assert_allclose(m.acc_mps2, truth.sf_mps2 @ err.acc_T.T + err.acc_bias_mps2, rtol=1e-14)
    np.testing.assert_allclose(m.mag_uT, (truth.mag_uT @ err.soft_iron.T + err.hard_iron_uT) @ err.mag_T.T
                               + err.mag_bias_uT, rtol=1e-14)
    np.testing.assert_allclose(err.soft_iron, err.soft_iron.T)
    assert np.abs(np.diag(err.acc_T) - 1).max() <= 0.03 * 1.03 and np.abs(err.acc_bias_mps2).max() <= 0.1
    ideal = measure(truth, SensorConfig(ideal=True), SensorErrors.ideal(), 1)
    np.testing.assert_array_equal(ideal.acc_mps2, truth.sf_mps2)


def test_quantisation_saturation_and_random_walk():
    x = np.array([-1e9, -0.26, -0.24, 0.0, 0.26, 1e9])
    np.testing.assert_array_equal(quantize(x, 0.5, 2.0), [-2.0, -0.5, -0.0, 0.0, 0.5, 2.0])
    cfg = SensorConfig()
    truth = _static_truth(n=2000)
    truth.gyr_rads[:, 0] = np.radians(3000.0)  # beyond +-2000 deg/s
    m = measure(truth, cfg, draw_errors(cfg, np.random.default_rng(0)), 0)
    assert np.degrees(m.gyr_rads[:, 0]).max() == pytest.approx(2000.0)
    lsb = np.radians(cfg.gyr_lsb_dps)
    np.testing.assert_allclose(m.gyr_rads / lsb, np.round(m.gyr_rads / lsb), atol=1e-6)
    # bias random walk: increments over a lag L have variance sigma_rw^2 L dt
    rw = SensorConfig(gyr_noise_dps_rthz=0, gyr_lsb_dps=0, gyr_vib_dps=0, gyr_bias_rw_dps_rts=0.5)
    m = measure(_static_truth(n=200000), rw, SensorErrors.ideal(), 5)
    lag = 1000
    d = m.gyr_rads[lag:] - m.gyr_rads[:-lag]
    assert np.degrees(d.std()) == pytest.approx(0.5 * np.sqrt(lag / RATE), rel=0.1)


def test_vibration_is_sensor_side_at_the_motor_frequency():
    cfg = dataclasses.replace(SensorConfig().white_noise_only(), acc_noise_ug_rthz=0.0, acc_vib_mps2=(2.0, 2.0),
                              vib_freq_hz=(180.0, 180.0), vib_harmonic=0.0, vib_motor_spread=0.0)
    truth = _static_truth(n=20000)
    err = draw_errors(cfg, np.random.default_rng(2))
    m = measure(truth, cfg, err, 2)
    f, p = welch(m.acc_mps2[:, 2] - m.acc_mps2[:, 2].mean(), fs=RATE, nperseg=2000)
    assert f[np.argmax(p)] == pytest.approx(180.0, abs=1.0)
    assert np.abs(truth.acc_mps2).max() == 0.0  # the rigid body does not vibrate


def test_earth_field_and_dipoles_closed_form():
    h = earth_field_enu(MagneticConfig())
    assert np.linalg.norm(h) == pytest.approx(48.0)
    assert np.degrees(np.arctan2(-h[2], np.hypot(h[0], h[1]))) == pytest.approx(63.0)
    assert h[0] == pytest.approx(0.0) and h[1] > 0  # north, dipping down
    m = np.array([0.0, 0.0, 10.0])
    on_axis = dipole_field(np.array([[0.0, 0.0, 2.0]]), np.zeros(3), m)[0]
    np.testing.assert_allclose(on_axis, [0, 0, 0.1 * 2 * 10 / 8])
    equator = dipole_field(np.array([[2.0, 0.0, 0.0]]), np.zeros(3), m)[0]
    np.testing.assert_allclose(equator, [0, 0, -0.1 * 10 / 8])


def test_disturbances_peak_and_share():
    cfg = MagneticConfig(disturbed_share=1.0, bursts_per_min=(0.0, 0.0), dipoles=(1, 1), start_clear_uT=1e9)
    t = np.arange(5000) / RATE
    path = np.column_stack([t, 0 * t, 0 * t])
    for seed in range(5):
        d = draw_disturbances(cfg, np.random.default_rng(seed), t, path)
        assert d.active and len(d.dipole_pos_m) == 1
        peak = np.linalg.norm(field_world(t, path, d, cfg) - earth_field_enu(cfg), axis=1).max()
        # the drawn peak is the field at the closest approach; elsewhere the distance is larger, so
        # |h| <= 0.2 |m| / d^3 = 2 peak / sqrt(1 + 3 cos^2 alpha) <= 2 peak
        assert cfg.dipole_peak_uT[0] * 0.99 <= peak <= cfg.dipole_peak_uT[1] * 2.0
    none = MagneticConfig(disturbed_share=0.0)
    assert not draw_disturbances(none, np.random.default_rng(0), t, path).active
    bursts = MagneticConfig(disturbed_share=1.0, dipoles=(0, 0), bursts_per_min=(600.0, 600.0))
    d = draw_disturbances(bursts, np.random.default_rng(1), t, path)
    h = field_world(t, path, d, bursts) - earth_field_enu(bursts)
    assert len(d.burst_t0_s) > 10 and np.linalg.norm(h, axis=1).max() > 5.0
    assert np.abs(h[0]).max() < 25.0  # Hann envelopes start from zero


def test_arming_spot_is_clear_of_disturbances():
    cfg = MagneticConfig(disturbed_share=1.0, dipoles=(3, 3), dipole_peak_uT=(40.0, 40.0),
                         bursts_per_min=(120.0, 120.0))
    t = np.arange(20000) / RATE
    path = np.column_stack([np.sin(0.3 * t), 0.2 * t, 0 * t])
    scaled = 0
    for seed in range(20):
        d = draw_disturbances(cfg, np.random.default_rng(seed), t, path)
        h = field_world(t, path, d, cfg) - earth_field_enu(cfg)
        assert np.linalg.norm(h[0]) <= cfg.start_clear_uT + 1e-9
        assert np.all(d.burst_t0_s >= cfg.start_clear_s)
        assert np.linalg.norm(h, axis=1).max() > 5.0  # still disturbed along the path
        dip = sum(dipole_field(path[:1], p, m)[0] for p, m in zip(d.dipole_pos_m, d.dipole_moment_Am2, strict=True))
        scaled += np.isclose(np.linalg.norm(dip), cfg.start_clear_uT)
    assert scaled > 0  # the rule did act on some draws


def test_bad_sensor_and_magnetic_configs():
    with pytest.raises(ConfigError, match="gyr_noise_dps_rthz"):
        SensorConfig(gyr_noise_dps_rthz=-1.0)
    with pytest.raises(ConfigError, match="vib_freq_hz"):
        SensorConfig(vib_freq_hz=(300.0, 100.0))
    with pytest.raises(ConfigError, match="disturbed_share"):
        MagneticConfig(disturbed_share=2.0)
    with pytest.raises(ConfigError, match="inclination"):
        MagneticConfig(inclination_deg=120.0)


def test_truth_coherent_with_bench_state():
    sc = simulate_scenario(Task(0, "000_random", "random", 6.0, 9), SimConfig().resolved())
    R = quat_to_matrix(sc.truth.quat_wxyz)
    f = np.einsum("nji,nj->ni", R, sc.truth.acc_mps2 - np.array([0, 0, -GRAVITY_MPS2]))
    np.testing.assert_allclose(f, sc.truth.sf_mps2, atol=1e-10)
    np.testing.assert_allclose(np.gradient(sc.truth.pos_m, axis=0) * RATE, sc.truth.vel_mps, atol=2e-3)
    np.testing.assert_allclose(np.gradient(sc.truth.vel_mps, axis=0)[1:-1] * RATE, sc.truth.acc_mps2[1:-1], atol=0.05)
    assert sc.meta["tracking_rms"]["max_pos_m"] < 1e-4


# --- flight-controller terms --------------------------------------------------------------------------------------

def _quiet(**kw):
    """Only the terms under test: white-noise-only config without noise or quantisation, plus ``kw``."""
    base = dataclasses.replace(SensorConfig().white_noise_only(), gyr_noise_dps_rthz=0, acc_noise_ug_rthz=0,
                               mag_noise_uT=0, baro_noise_m=0, gyr_lsb_dps=0, acc_lsb_g=0, mag_lsb_uT=0)
    return dataclasses.replace(base, **kw)


def test_motor_thrusts_solve_the_x_quad_mixer():
    from margnet.sim.sensors import motor_thrusts

    cfg = SensorConfig()
    n = 2000
    t = np.arange(n) / RATE
    sf = np.zeros((n, 3))
    sf[:, 2] = GRAVITY_MPS2 * (1.0 + 0.2 * np.sin(2 * np.pi * t))
    w = np.column_stack([0.3 * np.sin(3 * t), 0.2 * np.cos(2 * t), 0.1 * t])  # slow: no motor saturates
    tm = motor_thrusts(sf, w, RATE, cfg)
    np.testing.assert_allclose(tm.sum(1), sf[:, 2], rtol=1e-12)
    J = np.asarray(cfg.inertia_per_mass_m2)
    wd = np.gradient(w, 1 / RATE, axis=0)
    tau = J * wd + np.cross(w, J * w)
    d = cfg.arm_m / np.sqrt(2)
    np.testing.assert_allclose(d * (tm[:, 0] - tm[:, 1] - tm[:, 2] + tm[:, 3]), tau[:, 0], atol=1e-10)
    np.testing.assert_allclose(-d * (tm[:, 0] + tm[:, 1] - tm[:, 2] - tm[:, 3]), tau[:, 1], atol=1e-10)
    np.testing.assert_allclose(cfg.yaw_moment_m * (-tm[:, 0] + tm[:, 1] - tm[:, 2] + tm[:, 3]), tau[:, 2], atol=1e-10)
    hover = motor_thrusts(_static_truth(n=10).sf_mps2, np.zeros((10, 3)), RATE, cfg)
    np.testing.assert_allclose(hover, GRAVITY_MPS2 / 4)
    # a violent roll acceleration at low thrust drives one side to zero (motors cannot pull)
    w_flip = np.column_stack([300.0 * t, 0 * t, 0 * t])  # 300 rad/s^2 roll acceleration
    low = motor_thrusts(np.tile([0, 0, 0.15 * GRAVITY_MPS2], (n, 1)), w_flip, RATE, cfg)
    assert low.min() == 0.0 and np.all(low >= 0)


def test_motor_interference_closed_form_at_hover_and_full_throttle():
    cfg = _quiet(mag_motor_full_uT=(30.0, 30.0), mag_motor_jitter=0.0, mag_odr_hz=0.0)
    truth = _static_truth(n=500)
    err = draw_errors(cfg, np.random.default_rng(4))
    assert np.linalg.norm(err.motor_field_uT.sum(0)) == pytest.approx(30.0)
    m = measure(truth, cfg, err, 1)
    board = (truth.mag_uT @ err.soft_iron.T + err.hard_iron_uT) @ err.mag_T.T + err.mag_bias_uT
    want = err.thrust_to_weight ** -1.5 * err.motor_field_uT.sum(0) @ err.mag_T.T  # u_i = (1 / TW)^1.5 at hover
    np.testing.assert_allclose(m.mag_uT - board, np.tile(want, (500, 1)), atol=1e-9)
    full = _static_truth(n=500)
    full.sf_mps2[:, 2] = err.thrust_to_weight * GRAVITY_MPS2
    m_full = measure(full, cfg, err, 1)
    np.testing.assert_allclose(np.linalg.norm((m_full.mag_uT - board) @ np.linalg.inv(err.mag_T).T, axis=1), 30.0)
    # with jitter the interference fluctuates around the same mean, with the configured relative RMS
    jit = dataclasses.replace(cfg, mag_motor_jitter=0.2)
    m_j = measure(_static_truth(n=20000), jit, err, 2)
    dev = (m_j.mag_uT - board[0]) @ np.linalg.inv(err.mag_T).T
    np.testing.assert_allclose(dev.mean(0), want @ np.linalg.inv(err.mag_T).T, atol=0.1 * np.linalg.norm(want))
    assert 0.05 < np.linalg.norm(dev - dev.mean(0), axis=1).mean() / np.linalg.norm(want) < 0.3


def test_magnetometer_output_data_rate_hold():
    cfg = _quiet(mag_noise_uT=0.2, mag_odr_hz=75.0)
    m = measure(_static_truth(n=4000), cfg, draw_errors(cfg, np.random.default_rng(0)), 3)
    changes = np.count_nonzero(np.any(np.diff(m.mag_uT, axis=0) != 0, axis=1))
    assert changes == pytest.approx(4.0 * 75, abs=2)  # one new value per 13.3 ms
    runs = np.diff(np.flatnonzero(np.any(np.diff(m.mag_uT, axis=0) != 0, axis=1)))
    assert set(runs.tolist()) <= {13, 14}


def test_temperature_drift_and_g_sensitivity_closed_form():
    cfg = _quiet(temp_rise_C=(10.0, 10.0), temp_tau_s=(2.0, 2.0), gyr_temp_coeff_dps_per_C=0.1,
                 acc_temp_coeff_mg_per_C=(0.5, 0.5, 0.86), gyr_g_sens_dps_per_g=0.1)
    truth = _static_truth(n=10000)
    truth.sf_mps2[:, 0] = np.linspace(-20, 20, 10000)  # varying specific force on the static bench
    err = draw_errors(cfg, np.random.default_rng(6))
    m = measure(truth, cfg, err, 1)
    dT = 10.0 * (1 - np.exp(-truth.t_s / 2.0))[:, None]
    np.testing.assert_allclose(m.gyr_rads, err.gyr_bias_rads + dT * err.gyr_temp_rads_per_C
                               + truth.sf_mps2 @ err.gyr_gsens.T, atol=1e-12)
    np.testing.assert_allclose(m.acc_mps2, truth.sf_mps2 @ err.acc_T.T + err.acc_bias_mps2
                               + dT * err.acc_temp_mps2_per_C, atol=1e-12)
    g_sens = np.degrees(np.abs(err.gyr_gsens).max()) * GRAVITY_MPS2
    assert 0.0 < g_sens <= 0.1
    assert np.abs(err.acc_temp_mps2_per_C[:2]).max() <= 0.5e-3 * GRAVITY_MPS2


def test_mount_transmissibility_closed_form():
    from scipy.signal import freqz

    from margnet.sim.sensors import mount_filter

    for f0, z in ((60.0, 0.1), (110.0, 0.3)):
        b, a = mount_filter(RATE, f0, z)
        _, h = freqz(b, a, worN=[0.0, f0], fs=RATE)
        assert abs(h[0]) == pytest.approx(1.0, abs=1e-9)  # rigid at DC
        # base-excitation transmissibility at resonance: sqrt(1 + (2z)^2) / (2z) (pre-warped: exact at f0)
        assert abs(h[1]) == pytest.approx(np.sqrt(1 + 4 * z * z) / (2 * z), rel=1e-6)
    with pytest.raises(ConfigError, match="mount_freq_hz"):
        mount_filter(RATE, 600.0, 0.2)


def test_broadband_vibration_rms_scales_with_thrust_and_stays_above_the_frame_mode():
    cfg = _quiet(acc_vib_broadband_mps2=(3.0, 3.0), frame_mode_hz=(120.0, 120.0))
    err = draw_errors(cfg, np.random.default_rng(8))
    rms = []
    for k in (1.0, 2.0):
        truth = _static_truth(n=60000)
        truth.sf_mps2[:, 2] *= k
        m = measure(truth, cfg, err, 5)
        e = m.acc_mps2 - (truth.sf_mps2 @ err.acc_T.T + err.acc_bias_mps2)
        rms.append(e @ np.linalg.inv(err.acc_T).T)
        assert np.abs(truth.acc_mps2).max() == 0.0  # sensor-side only
    r1 = np.sqrt(np.mean(rms[0] ** 2, axis=0))
    np.testing.assert_allclose(r1, 3.0, rtol=0.05)
    np.testing.assert_allclose(np.sqrt(np.mean(rms[1] ** 2, axis=0)), 2 * r1, rtol=1e-9)
    f, p = welch(rms[0], fs=RATE, nperseg=4096, axis=0)
    assert p[f < 20].sum() / p.sum() < 0.01  # below the frame mode the frame is rigid: no relative vibration
