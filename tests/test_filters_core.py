"""Orientation filters: frame conventions, closed forms, batch == streaming, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from margnet.core import frames
from margnet.core.config import from_dict
from margnet.core.errors import ConfigError, DataError
from margnet.core.records import MargRecord
from margnet.filters import (
    FILTERS,
    EKFConfig,
    FilterConfig,
    GRDConfig,
    VQFConfig,
    euler_continuous,
    external_acceleration,
    make_filter,
    run_filter,
)
from margnet.filters.common import quat_from_acc_mag
from margnet.filters.ekf import _meas_jac, run_ekf
from margnet.filters.grd import run_grd
from margnet.filters.synth import EARTH_FIELD_UT, axis_aligned_rotations, static_marg, synthetic_marg

NINE = ("EKF", "GRD", "VQF")


def deg_err(q, q_true):
    return np.degrees(frames.quat_angle(q, q_true))


# --- frame conventions --------------------------------------------------------------------


@pytest.mark.parametrize("name", NINE)
def test_24_axis_aligned_static_orientations_recovered(name):
    """A sensor at rest in each of the 24 axis-aligned attitudes: recovered to < 0.1 deg."""
    for R in axis_aligned_rotations():
        q = frames.matrix_to_quat(R)
        rec = run_filter(name, static_marg(q, 300))
        assert deg_err(rec.quat_wxyz[-1], q) < 0.1, (name, R)


@pytest.mark.parametrize("name", ("EKF", "GRD"))
def test_24_orientations_from_a_wrong_start_converge(name):
    """Started 25 deg off, EKF and GRD still settle on the right ENU attitude (< 0.1 deg)."""
    off = frames.quat_from_rotvec(np.radians([15.0, -10.0, 17.0]))
    assert 24 < deg_err(off, [1.0, 0, 0, 0]) < 26
    # gains of a quickly converging filter (the tuned defaults trust the gyro for long stretches);
    # GRD's normalised step chatters by ~beta*dt around the optimum: beta = 0.1 -> ~0.06 deg at 100 Hz
    cfg = FilterConfig(grd=GRDConfig(beta=0.1), ekf=EKFConfig(gyro_noise=0.01, acc_noise=0.05, mag_noise=0.1,
                                                              init_quat_std=0.3))
    for R in axis_aligned_rotations():
        q = frames.matrix_to_quat(R)
        rec = run_filter(name, static_marg(q, 3000), cfg, q0_wxyz=frames.quat_mul(off, q))
        assert deg_err(rec.quat_wxyz[-1], q) < 0.1, (name, R)


@pytest.mark.parametrize("name", NINE)
@pytest.mark.parametrize("yaw_deg", [0.0, 37.0, 90.0, 180.0, -120.0])
def test_heading_follows_magnetic_north_in_enu(name, yaw_deg):
    """Level sensor with its x axis at ``yaw`` from east (CCW): Euler yaw = yaw; x north -> yaw = 90 deg."""
    q = frames.quat_from_euler([0.0, 0.0, math.radians(yaw_deg)])
    rec = run_filter(name, static_marg(q, 300))
    yaw = math.degrees(rec.euler_rad[-1, 2])
    assert abs((yaw - yaw_deg + 180) % 360 - 180) < 0.1
    # body x axis in the world: (cos yaw, sin yaw, 0), i.e. north (0, 1, 0) at yaw = 90 deg
    np.testing.assert_allclose(frames.quat_rotate(rec.quat_wxyz[-1], [1.0, 0, 0]),
                               [math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg)), 0], atol=2e-3)


@pytest.mark.parametrize("name", NINE)
def test_heading_is_magnetic_not_geographic(name):
    """With a 10 deg declination (field rotated east of north) the heading is relative to the field."""
    decl = math.radians(10.0)
    field = frames.quat_rotate(frames.quat_from_euler([0, 0, -decl]), EARTH_FIELD_UT)  # north -> 10 deg east
    q = frames.quat_from_euler([0.2, -0.1, 0.5])
    rec = run_filter(name, static_marg(q, 300, field_uT=field))
    expect = frames.quat_mul(frames.quat_from_euler([0, 0, decl]), q)
    assert deg_err(rec.quat_wxyz[-1], expect) < 0.1


@settings(max_examples=25, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-1.5, 1.5), st.floats(-np.pi, np.pi))
def test_triad_initial_attitude_is_exact(roll, pitch, yaw):
    q = frames.quat_from_euler([roll, pitch, yaw])
    acc = frames.quat_rotate_inv(q, [0, 0, 9.81])
    mag = frames.quat_rotate_inv(q, EARTH_FIELD_UT)
    assert deg_err(quat_from_acc_mag(acc, mag), q) < 1e-5  # arccos resolution near 0 is ~2e-6 deg


def test_outputs_follow_the_record_contract():
    rec_in, q_true, a_true = synthetic_marg(2000, 100.0, seed=3)
    for name in FILTERS:
        rec = run_filter(name, rec_in)
        assert rec.name == name
        assert rec.quat_wxyz.shape == (2000, 4) and np.all(rec.quat_wxyz[:, 0] >= 0)
        np.testing.assert_allclose(np.linalg.norm(rec.quat_wxyz, axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(rec.euler_rad, frames.quat_to_euler(rec.quat_wxyz))
        assert np.all(np.isfinite(rec.acc_ext_mps2))


def test_tracking_accuracy_on_a_synthetic_sequence():
    """9-axis filters track a moving sensor within a few degrees; eq. (7) then recovers the acceleration."""
    rec_in, q_true, a_true = synthetic_marg(6000, 100.0, seed=1)
    limits = {"EKF": 2.0, "GRD": 3.0, "VQF": 2.0}
    for name, lim in limits.items():
        rec = run_filter(name, rec_in)
        rms = math.sqrt(np.mean(deg_err(rec.quat_wxyz, q_true) ** 2))
        assert rms < lim, (name, rms)
        # 1 deg of tilt error is 0.17 m/s^2 of leaked gravity: the external acceleration follows suit
        assert np.sqrt(np.mean((rec.acc_ext_mps2 - a_true) ** 2)) < 0.3
    # without a magnetometer the heading drifts but the inclination stays accurate
    for name in ("EKF6", "GRD6", "VQF6"):
        rec = run_filter(name, rec_in)
        up_est = frames.quat_rotate_inv(rec.quat_wxyz, [0, 0, 1.0])
        up_true = frames.quat_rotate_inv(q_true, [0, 0, 1.0])
        tilt = np.degrees(np.arccos(np.clip(np.sum(up_est * up_true, axis=1), -1, 1)))
        assert np.sqrt(np.mean(tilt**2)) < 3.0, name


# --- closed forms -------------------------------------------------------------------------


def test_grd_with_zero_gain_is_gyro_integration():
    """beta = 0: a constant rate about a fixed axis gives the exact rotation (first-order steps, renormalised)."""
    n, rate = 1000, 200.0
    w = np.array([0.3, -0.2, 0.5])
    rec = MargRecord(t_s=np.arange(n) / rate, acc_mps2=np.tile([0, 0, 9.81], (n, 1)), gyr_rads=np.tile(w, (n, 1)),
                     mag_uT=None, rate_hz=rate)
    q = run_filter("GRD6", rec, GRDConfig(beta=0.0), q0_wxyz=[1, 0, 0, 0]).quat_wxyz
    exact = frames.quat_from_rotvec(np.outer(np.arange(1, n + 1) / rate, w))
    # first-order integration error per step ~ |w dt|^3 / 24: far below 1e-3 deg over the run
    assert deg_err(q, exact).max() < 1e-3


def test_ekf_measurement_jacobian_matches_finite_differences(rng):
    h = np.empty(3)
    H = np.empty((3, 4))
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        d = rng.normal(size=3)
        _meas_jac(q, *d, h, H)
        np.testing.assert_allclose(h, frames.quat_rotate_inv(q, d), atol=1e-12)
        num = np.empty((3, 4))
        for k in range(4):
            e = np.zeros(4)
            e[k] = 1e-6
            hp, hm, Hs = np.empty(3), np.empty(3), np.empty((3, 4))
            _meas_jac(q + e, *d, hp, Hs)
            _meas_jac(q - e, *d, hm, Hs)
            num[:, k] = (hp - hm) / 2e-6
        np.testing.assert_allclose(H, num, atol=1e-7)


def _ekf_reference(gyr, acc, mag, rate, cfg, q0, hE):
    """Direct numpy transcription of eqs. (4)-(5): 7 states, joint 6-row update, one matrix inverse."""
    dt = 1.0 / rate
    x = np.r_[q0, 0, 0, 0].astype(float)
    P = cfg.initial_cov()
    out = []
    R = np.diag([cfg.acc_noise**2] * 3 + [cfg.mag_noise**2] * 3)

    def xi(q):
        w, a, b, c = q
        return np.array([[-a, -b, -c], [w, -c, b], [c, w, -a], [-b, a, w]])

    for k in range(len(gyr)):
        q, b = x[:4], x[4:]
        v = gyr[k] - b
        Om = np.array([[0, -v[0], -v[1], -v[2]], [v[0], 0, v[2], -v[1]], [v[1], -v[2], 0, v[0]],
                       [v[2], v[1], -v[0], 0]])
        F = np.eye(7)
        F[:4, :4] += dt / 2 * Om
        F[:4, 4:] = -dt / 2 * xi(q)
        Q = np.zeros((7, 7))
        Q[:4, :4] = (dt / 2) ** 2 * cfg.gyro_noise**2 * xi(q) @ xi(q).T
        Q[4:, 4:] = cfg.bias_noise**2 * dt * np.eye(3)
        x = np.r_[q + dt / 2 * xi(q) @ v, b]
        x[:4] /= np.linalg.norm(x[:4])
        P = F @ P @ F.T + Q
        H = np.zeros((6, 7))
        hq = np.empty(3)
        Ha = np.empty((3, 4))
        Hm = np.empty((3, 4))
        _meas_jac(x[:4], 0.0, 0.0, 1.0, hq, Ha)
        ha = hq.copy()
        _meas_jac(x[:4], *hE, hq, Hm)
        H[:3, :4], H[3:, :4] = Ha, Hm
        z = np.r_[acc[k] / np.linalg.norm(acc[k]), mag[k] / np.linalg.norm(mag[k])]
        G = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        x = x + G @ (z - np.r_[ha, hq])
        P = (np.eye(7) - G @ H) @ P
        x[:4] /= np.linalg.norm(x[:4])
        out.append(x[:4] * np.sign(x[0]))
    return np.array(out)


def test_ekf_equals_direct_joint_update_of_eq5():
    """The two sequential 3-row updates equal the joint 6-row update of eq. (5) (same linearisation)."""
    rec, q_true, _ = synthetic_marg(400, 100.0, seed=7, gyr_bias=(0.02, -0.01, 0.005))
    cfg = EKFConfig(gyro_noise=0.02, bias_noise=1e-3, acc_noise=0.1, mag_noise=0.2)
    q0 = frames.quat_mul(frames.quat_from_rotvec([0.1, -0.05, 0.2]), q_true[0])
    hE = np.array([0.0, 21.0, -44.0]) / np.linalg.norm([0.0, 21.0, -44.0])
    ours = run_ekf(rec.gyr_rads, rec.acc_mps2, rec.mag_uT, 100.0, EKFConfig(**{**cfg.__dict__, "mag_ref": tuple(hE)}),
                   q0_wxyz=q0)
    ref = _ekf_reference(rec.gyr_rads, rec.acc_mps2, rec.mag_uT, 100.0, cfg, q0, hE)
    np.testing.assert_allclose(ours, ref, atol=1e-10)


def test_ekf_estimates_a_constant_gyro_bias():
    bias = np.array([0.03, -0.02, 0.01])
    rec, _, _ = synthetic_marg(12000, 100.0, seed=2, gyr_bias=bias, acc_amp_mps2=0.1)
    _, b = run_ekf(rec.gyr_rads, rec.acc_mps2, rec.mag_uT, 100.0, EKFConfig(bias_noise=1e-3), return_bias=True)
    np.testing.assert_allclose(b[-2000:].mean(axis=0), bias, atol=3e-3)


def test_external_acceleration_closed_form():
    q = frames.quat_from_euler([[0.3, -0.4, 1.2], [0.0, 0.0, 0.0]])
    a_world = np.array([[1.0, -2.0, 0.5], [0.0, 0.0, 0.0]])
    sf = frames.quat_rotate_inv(q, a_world - frames.G_WORLD_MPS2)
    np.testing.assert_allclose(external_acceleration(q, sf), a_world, atol=1e-12)
    # free fall reads zero specific force: the external acceleration is gravity itself
    np.testing.assert_allclose(external_acceleration(q[:1], np.zeros((1, 3))), [[0, 0, -frames.GRAVITY_MPS2]])
    with pytest.raises(DataError):
        external_acceleration(np.full((1, 4), np.nan), sf[:1])
    with pytest.raises(DataError):
        external_acceleration(q, sf[:1])


def test_euler_continuous_unwraps_yaw():
    yaw = np.linspace(0, 4 * np.pi, 400)
    e = frames.quat_to_euler(frames.quat_from_euler(np.c_[np.zeros((400, 2)), yaw]))
    assert np.abs(np.diff(e[:, 2])).max() > 6  # the wrapped angle jumps
    np.testing.assert_allclose(euler_continuous(e)[:, 2], yaw, atol=1e-9)


# --- batch == streaming ---------------------------------------------------------------------


def _with_bad_samples(rec: MargRecord) -> MargRecord:
    g, a, m = rec.gyr_rads.copy(), rec.acc_mps2.copy(), rec.mag_uT.copy()
    g[50] = np.nan
    g[51] = [np.inf, 0, 0]
    a[60] = np.nan
    a[61:64] = 0.0
    m[70] = [0, np.inf, 0]
    m[71:75] = 0.0
    g[80:90] = 0.0  # exactly zero gyro is a valid reading (ahrs would skip it; we do not)
    return MargRecord(t_s=rec.t_s, acc_mps2=a, gyr_rads=g, mag_uT=m, rate_hz=rec.rate_hz)


@pytest.mark.parametrize("name", FILTERS)
def test_batch_and_streaming_are_identical(name):
    rec, _, _ = synthetic_marg(600, 100.0, seed=5)
    rec = _with_bad_samples(rec)
    batch = run_filter(name, rec).quat_wxyz
    f = make_filter(name, rec.rate_hz)
    stream = np.array([f.update(rec.gyr_rads[i], rec.acc_mps2[i], rec.mag_uT[i]) for i in range(rec.n)])
    np.testing.assert_array_equal(stream, batch)


@pytest.mark.parametrize("name", ("EKF", "GRD", "EKF6", "GRD6"))
def test_streaming_with_initial_attitude_and_late_first_sample(name):
    """Leading unusable samples: identity until the first usable one, in both APIs; a given q0 is honoured."""
    rec, q_true, _ = synthetic_marg(300, 100.0, seed=9)
    a = rec.acc_mps2.copy()
    a[:5] = np.nan
    rec2 = MargRecord(t_s=rec.t_s, acc_mps2=a, gyr_rads=rec.gyr_rads, mag_uT=rec.mag_uT, rate_hz=100.0)
    with pytest.warns(UserWarning, match="5 leading samples"):
        batch = run_filter(name, rec2).quat_wxyz
    np.testing.assert_array_equal(batch[:5], np.tile([1.0, 0, 0, 0], (5, 1)))
    f = make_filter(name, 100.0)
    stream = np.array([f.update(rec.gyr_rads[i], a[i], rec.mag_uT[i]) for i in range(rec.n)])
    np.testing.assert_array_equal(stream, batch)
    q0 = q_true[0]
    b2 = run_filter(name, rec2, q0_wxyz=q0).quat_wxyz
    f = make_filter(name, 100.0, q0_wxyz=q0)
    s2 = np.array([f.update(rec.gyr_rads[i], a[i], rec.mag_uT[i]) for i in range(rec.n)])
    np.testing.assert_array_equal(s2, b2)
    assert deg_err(b2[0], q_true[0]) < 1.0


# --- bad input --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", FILTERS)
def test_bad_samples_never_give_nan_quaternions(name):
    rec, q_true, _ = synthetic_marg(4000, 100.0, seed=11)
    bad = _with_bad_samples(rec)
    out = run_filter(name, bad)
    assert np.all(np.isfinite(out.quat_wxyz)) and np.all(np.isfinite(out.euler_rad))
    # the skipped corrections and the lost rotation of the held gyro samples (~10 deg) are
    # recovered: the tilt by every filter, the heading by the 9-axis ones
    good = run_filter(name, rec).quat_wxyz
    up = [frames.quat_rotate_inv(q, [0, 0, 1.0]) for q in (out.quat_wxyz[-500:], good[-500:])]
    tilt = np.degrees(np.arccos(np.clip(np.sum(up[0] * up[1], axis=1), -1, 1)))
    assert tilt.max() < 1.0
    if not name.endswith("6"):
        peak = deg_err(out.quat_wxyz[90:200], good[90:200]).max()
        end = deg_err(out.quat_wxyz[-500:], good[-500:]).max()
        assert peak > 3 and end < min(1.5, peak / 4), (peak, end)
    # eq. (7) has no measurement to rotate where the accelerometer itself is NaN
    assert np.isnan(out.acc_ext_mps2[60]).all() and np.isfinite(np.delete(out.acc_ext_mps2, 60, axis=0)).all()


@pytest.mark.parametrize("name", FILTERS)
def test_wholly_invalid_inputs_raise(name):
    n = 50
    t = np.arange(n) / 100.0
    ok = np.tile([0.0, 0.0, 9.81], (n, 1))
    mag = np.tile(EARTH_FIELD_UT, (n, 1))
    with pytest.raises(DataError, match="accelerometer"):
        run_filter(name, MargRecord(t, np.zeros((n, 3)), np.zeros((n, 3)), mag, 100.0))
    with pytest.raises(DataError, match="gyroscope"):
        run_filter(name, MargRecord(t, ok, np.full((n, 3), np.nan), mag, 100.0))
    with pytest.raises(DataError, match="time"):
        run_filter(name, MargRecord(t[::-1], ok, np.zeros((n, 3)), mag, 100.0))
    with pytest.raises(DataError, match="shape"):
        run_filter(name, MargRecord(t, ok[:, :2], np.zeros((n, 3)), mag, 100.0))
    with pytest.raises(DataError, match="rate"):
        run_filter(name, MargRecord(t, ok, np.zeros((n, 3)), mag, float("nan")))
    if not name.endswith("6"):
        with pytest.raises(DataError, match="magnetometer"):
            run_filter(name, MargRecord(t, ok, np.zeros((n, 3)), None, 100.0))
        with pytest.raises(DataError, match="magnetometer"):
            run_filter(name, MargRecord(t, ok, np.zeros((n, 3)), np.full((n, 3), np.nan), 100.0))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -1.0])
def test_non_finite_or_negative_gains_raise_config_errors(bad):
    with pytest.raises(ConfigError, match="grd.beta"):
        GRDConfig(beta=bad)
    for key in ("gyro_noise", "acc_noise", "mag_noise", "bias_noise"):
        with pytest.raises(ConfigError, match=f"ekf.{key}"):
            EKFConfig(**{key: bad})
    with pytest.raises(ConfigError, match="vqf.tau_acc_s"):
        VQFConfig(tau_acc_s=bad)
    with pytest.raises(ConfigError):
        from_dict(FilterConfig, {"grd": {"beta": bad}})
    with pytest.raises(ConfigError, match="rate_hz"):
        make_filter("GRD", bad)


def test_config_errors_name_the_problem():
    with pytest.raises(ConfigError, match="unknown filter"):
        run_filter("KALMAN", static_marg([1, 0, 0, 0], 10))
    with pytest.raises(ConfigError, match="GRDConfig"):
        run_filter("GRD", static_marg([1, 0, 0, 0], 10), EKFConfig())
    with pytest.raises(ConfigError, match="mag_ref"):
        EKFConfig(mag_ref=(0.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(FilterConfig, {"grd": {"gain": 0.1}})
    with pytest.raises(ConfigError, match="initial quaternion"):
        run_filter("EKF", static_marg([1, 0, 0, 0], 10), q0_wxyz=[0, 0, 0, 0])
    fc = from_dict(FilterConfig, {"grd": {"beta": 0.2}, "ekf": {"acc_noise": 0.3, "mag_ref": [0, 1, -2]}})
    assert fc.grd.beta == 0.2 and fc.ekf.acc_noise == 0.3 and fc.ekf.mag_ref == (0.0, 1.0, -2.0)


def test_grd_matches_its_own_numpy_transcription_of_madgwick():
    """The numba kernel equals Madgwick's report equations written with numpy (NWU world, then +90 deg)."""
    rec, _, _ = synthetic_marg(300, 100.0, seed=4)
    beta, dt = 0.1, 0.01
    q_enu0 = quat_from_acc_mag(rec.acc_mps2[0], rec.mag_uT[0])
    rz = np.array([math.sqrt(0.5), 0, 0, math.sqrt(0.5)])
    q = frames.quat_mul(frames.quat_conj(rz), q_enu0)
    ref = []
    for g, a, m in zip(rec.gyr_rads, rec.acc_mps2, rec.mag_uT, strict=True):
        a = a / np.linalg.norm(a)
        m = m / np.linalg.norm(m)
        h = frames.quat_rotate(q, m)
        b = np.array([math.hypot(h[0], h[1]), 0.0, h[2]])
        f = np.r_[frames.quat_rotate_inv(q, [0, 0, 1.0]) - a, frames.quat_rotate_inv(q, b) - m]
        w, x, y, z = q
        bx, bz = b[0], b[2]
        J = np.array([
            [-2 * y, 2 * z, -2 * w, 2 * x], [2 * x, 2 * w, 2 * z, 2 * y], [0, -4 * x, -4 * y, 0],
            [-2 * bz * y, 2 * bz * z, -4 * bx * y - 2 * bz * w, -4 * bx * z + 2 * bz * x],
            [-2 * bx * z + 2 * bz * x, 2 * bx * y + 2 * bz * w, 2 * bx * x + 2 * bz * z, -2 * bx * w + 2 * bz * y],
            [2 * bx * y, 2 * bx * z - 4 * bz * x, 2 * bx * w - 4 * bz * y, 2 * bx * x]])
        s = J.T @ f
        qd = 0.5 * frames.quat_mul(q, np.r_[0.0, g]) - (beta * s / np.linalg.norm(s) if np.linalg.norm(s) > 1e-12
                                                          else 0.0)
        q = q + qd * dt
        q /= np.linalg.norm(q)
        ref.append(frames.quat_canonical(frames.quat_mul(rz, q)))
    ours = run_grd(rec.gyr_rads, rec.acc_mps2, rec.mag_uT, 100.0, GRDConfig(beta=beta))
    np.testing.assert_allclose(ours, np.array(ref), atol=1e-12)
