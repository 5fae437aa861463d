"""Rough pose estimator (paper 2.2, Fig. 5): attitude filter, high-pass double integration,
baro complementary filter, continuous Euler angles, trajectory resampling, ``margnet rough``."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import butter, lfilter

from _real_synth import marg_from_truth, truth
from margnet.cli import main
from margnet.core.config import from_dict
from margnet.core.errors import ConfigError
from margnet.core.frames import (
    quat_angle,
    quat_from_euler,
    quat_from_rotvec,
    quat_mul,
    quat_normalize,
    quat_to_euler,
)
from margnet.core.records import MargRecord
from margnet.io.trajectory import read_trajectories, write_trajectories
from margnet.trajectories.rough import (
    RoughConfig,
    compare_positions,
    complementary,
    continuous_euler,
    highpass2,
    hp_integrate,
    initial_attitude,
    mahony_attitude,
    rough_estimate,
    to_trajectory,
    yaw_offset,
)


@pytest.fixture(scope="module")
def motion():
    tr = truth(duration_s=40.0, rate_hz=500.0, pos_amp=(0.3, 0.3, 0.1), ang_amp_deg=(20.0, 15.0, 60.0), seed=0)
    return tr, marg_from_truth(tr, noise=1.0, seed=2)


def test_mahony_matches_ahrs_peer(motion):
    """IMU-only, no gating / prefilter: the same PI complementary filter as ahrs.filters.Mahony."""
    from ahrs.filters import Mahony

    tr, m = motion
    n = 2500
    sub = MargRecord(t_s=m.t_s[:n], acc_mps2=m.acc_mps2[:n], gyr_rads=m.gyr_rads[:n], mag_uT=None, rate_hz=500.0)
    q0 = tr["quat_wxyz"][0]
    cfg = RoughConfig(kp=0.5, ki=0.05, acc_lpf_hz=0.0, acc_gate=(0.0, 1e9), spin_rate_limit_dps=1e6)
    ours = mahony_attitude(sub, cfg, q0=q0)
    # ours integrates the mean rate over each step; hand ahrs (rate at the step's end) the same means
    g_mid = np.vstack([sub.gyr_rads[:1], 0.5 * (sub.gyr_rads[1:] + sub.gyr_rads[:-1])])
    peer = Mahony(gyr=g_mid, acc=sub.acc_mps2, frequency=500.0, k_P=0.5, k_I=0.05, q0=q0).Q
    assert np.rad2deg(quat_angle(ours, peer)).max() < 0.02
    # and it is a filter, not the identity: without feedback the estimates differ
    drift = mahony_attitude(sub, RoughConfig(kp=1e-9, acc_gate=(0.0, 1e9)), q0=quat_from_euler([0.3, 0, 0]))
    assert np.rad2deg(quat_angle(drift, peer)).max() > 10


def test_attitude_within_a_few_degrees(motion):
    tr, m = motion
    res = rough_estimate(m)
    err = np.rad2deg(quat_angle(res.quat_wxyz, tr["quat_wxyz"]))
    # Betaflight gains (kp 0.25): linear acceleration leaks into tilt; measured max ~3.2 deg, mean ~0.9 deg
    assert err.max() < 5.0 and err.mean() < 1.5
    assert res.meta["used_mag"] and res.meta["gyro_bias_rads"] is not None


def test_xy_chain_is_the_double_highpass_of_the_truth(motion):
    """With a perfect attitude the X/Y/Z estimate is exactly HP(HP(p)) of the true position."""
    tr, _ = motion
    m = marg_from_truth(tr)  # noise-free
    m.baro_m = None
    res = rough_estimate(m, RoughConfig(kp=1e-9, gyro_calib=False))
    ref = highpass2(tr["pos_m"], 500.0, 0.03)
    for k in range(3):
        # residual: 500 Hz attitude integration of finite-difference truth rates over 40 s
        assert np.corrcoef(res.pos_m[:, k], ref[:, k])[0, 1] > 0.999
        assert np.sqrt(np.mean((res.pos_m[:, k] - ref[:, k]) ** 2)) < 0.03 * ref[:, k].std()
    # the filtered truth still correlates with the truth (phase lead of the 0.03 Hz high-passes)
    assert min(np.corrcoef(ref[:, k], tr["pos_m"][:, k])[0, 1] for k in range(3)) > 0.85


def test_double_integration_closed_form():
    """Constant input b: the high-passed double integral settles at b / (2 pi fc)^2 (it would grow as b t^2 / 2)."""
    fs, fc, b = 100.0, 0.03, 0.05
    x = np.full(int(400 * fs), b)
    p = hp_integrate(hp_integrate(x, fs, fc), fs, fc)
    w = 2 * np.pi * fc
    assert p[-1] == pytest.approx(b / w**2, rel=2e-3)
    assert np.max(p) < 1.05 * b / w**2
    # one stage: the integral of a constant is a ramp; the high-pass leaves the constant b / w
    assert hp_integrate(x, fs, fc)[-1] == pytest.approx(b / w, rel=2e-3)


def test_highpass_removes_accelerometer_bias_drift():
    """A bias appearing mid-log (not absorbed by the attitude, kp ~ 0) gives a bounded position error."""
    fs, T, b = 100.0, 200.0, 0.05
    n = int(T * fs)
    t = np.arange(n) / fs
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    acc[t > 20, 0] += b  # bias drift step at 20 s
    m = MargRecord(t_s=t, acc_mps2=acc, gyr_rads=np.zeros((n, 3)), mag_uT=None, rate_hz=fs)
    cfg = RoughConfig(kp=1e-9)
    with_hp = rough_estimate(m, cfg).pos_m[:, 0]
    no_hp = rough_estimate(m, RoughConfig(kp=1e-9, hp_hz=1e-5)).pos_m[:, 0]
    bound = b / (2 * np.pi * cfg.hp_hz) ** 2
    assert np.abs(with_hp).max() < 1.05 * bound
    assert abs(with_hp[-1] - with_hp[int(100 * fs)]) < 0.05 * bound  # not growing any more
    assert abs(no_hp[-1]) > 0.9 * b * 180**2 / 2 > 50 * bound  # the b t^2 / 2 drift


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.2, 20.0))
def test_complementary_pair_sums_to_identity(seed, fc):
    x = np.random.default_rng(seed).standard_normal(500).cumsum()
    np.testing.assert_allclose(complementary(x, x, 100.0, min(fc, 45.0)), x, atol=1e-9 * (1 + np.abs(x).max()))


def test_z_complementary_with_barometer(motion):
    tr, _ = motion
    m = marg_from_truth(tr, noise=1.0, baro_noise_m=0.3, seed=7)
    res = rough_estimate(m)
    assert res.meta["z_mode"] == "baro-complementary"
    err = res.pos_m[:, 2] - tr["pos_m"][:, 2]
    # white baro noise through the 2 Hz low-pass: 0.3 * sqrt(pi * 2 / 500) = 0.034 m
    assert np.sqrt(np.mean(err**2)) < 0.05
    m.baro_m = None
    assert rough_estimate(m).meta["z_mode"] == "highpass"


def test_initial_attitude_triad(motion):
    tr, m = motion
    q = initial_attitude(m.acc_mps2[0], m.mag_uT[0])
    assert np.rad2deg(quat_angle(q, tr["quat_wxyz"][0])) < 1.0
    q6 = initial_attitude([0.0, 9.81 * np.sin(0.2), 9.81 * np.cos(0.2)])
    np.testing.assert_allclose(quat_to_euler(q6), [0.2, 0.0, 0.0], atol=1e-12)


def test_continuous_euler_through_loops_and_spins():
    t = np.linspace(0, 1, 2001)
    eul = np.column_stack([0.3 * np.sin(3 * t), 2 * np.pi * t, 4 * np.pi * t])  # a pitch loop and two yaw turns
    q = quat_from_euler(eul)
    e = continuous_euler(q)
    assert np.abs(np.diff(e, axis=0)).max() < 0.05
    assert np.rad2deg(quat_angle(quat_from_euler(e), q)).max() < 1e-4


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_continuous_euler_property(seed):
    rng = np.random.default_rng(seed)
    rv = np.cumsum(0.03 * rng.standard_normal((400, 3)), axis=0)  # smooth random body rates
    q = np.empty((400, 4))
    q[0] = quat_normalize(rng.standard_normal(4))
    for i in range(1, 400):
        q[i] = quat_mul(q[i - 1], quat_from_rotvec(rv[i] * 0.05))
    e = continuous_euler(q)
    assert np.rad2deg(quat_angle(quat_from_euler(e), q)).max() < 1e-4
    # continuity wherever the rotation is away from gimbal lock
    ok = np.abs(np.cos(quat_to_euler(q)[:, 1])) > 0.2
    step = np.abs(np.diff(e, axis=0)).max(axis=1)
    assert step[ok[1:] & ok[:-1]].max() < 0.5


def test_trajectory_resampled_to_1khz_with_consistent_derivatives(tmp_path):
    fs = 2000.0 / 7.0  # BROAD's 285.7 Hz
    tr = truth(duration_s=12.0, rate_hz=fs, seed=4)
    res = rough_estimate(marg_from_truth(tr, noise=1.0))
    cfg = RoughConfig()
    traj = to_trajectory(res, cfg, name="t")
    assert traj.rate_hz == 1000.0 and traj.n == int(np.floor(res.t_s[-1] * 1000)) + 1
    np.testing.assert_allclose(np.diff(traj.t_s), 1e-3, atol=1e-12)
    # qd_d and qdd_d integrate back to q_d and qd_d (trapezoid, 1 ms steps)
    from scipy.integrate import cumulative_trapezoid

    q_int = traj.q_d[0] + cumulative_trapezoid(traj.qd_d, traj.t_s, axis=0, initial=0)
    np.testing.assert_allclose(q_int, traj.q_d, atol=1e-4 * (1 + np.abs(traj.q_d).max()))
    qd_int = traj.qd_d[0] + cumulative_trapezoid(traj.qdd_d, traj.t_s, axis=0, initial=0)
    np.testing.assert_allclose(qd_int, traj.qd_d, atol=1e-4 * (1 + np.abs(traj.qd_d).max()))
    assert np.abs(traj.qdd_d).max() < 2 * np.abs(np.gradient(np.gradient(traj.q_d, 1e-3, axis=0), 1e-3,
                                                             axis=0)).max() + 1
    # without smoothing the spline passes through the estimate at the log's samples
    raw = to_trajectory(res, RoughConfig(smooth_hz=0.0))
    k = np.searchsorted(raw.t_s, res.t_s[:-1:37])
    ok = np.isclose(raw.t_s[np.minimum(k, raw.n - 1)], res.t_s[:-1:37], atol=1e-12)
    np.testing.assert_allclose(raw.q_d[k[ok], :3], res.pos_m[:-1:37][ok], atol=1e-9)
    write_trajectories(tmp_path / "t.h5", [traj], config={"x": 1})
    back = read_trajectories(tmp_path / "t.h5")[0]
    np.testing.assert_array_equal(back.qdd_d, traj.qdd_d)
    assert back.meta["z_mode"] == "baro-complementary"


def test_config_validation():
    with pytest.raises(ConfigError, match="hp_hz must be positive"):
        from_dict(RoughConfig, {"hp_hz": -1.0})
    with pytest.raises(ConfigError, match="acc_gate"):
        from_dict(RoughConfig, {"acc_gate": [1.2, 1.1]})
    assert from_dict(RoughConfig, {"acc_gate": [0.8, 1.2]}).acc_gate == (0.8, 1.2)


def _h5_log(path, m):
    with h5py.File(path, "w") as f:
        f["ts"], f["acc"], f["gyr"], f["mag"] = m.t_s, m.acc_mps2, m.gyr_rads, m.mag_uT
    return path


def test_cli_rough_end_to_end(tmp_path, capsys, motion):
    _, m = motion
    log = _h5_log(tmp_path / "flight.h5", m)
    cfg = tmp_path / "r.toml"
    cfg.write_text("[rough]\nkp = 0.2\n")
    assert main(["rough", str(log), "--out", str(tmp_path / "a.h5"), "--config", str(cfg),
                 "--json", str(tmp_path / "s.json")]) == 0
    assert main(["rough", str(log), "--out", str(tmp_path / "b.h5"), "--config", str(cfg)]) == 0
    assert (tmp_path / "a.h5").read_bytes() == (tmp_path / "b.h5").read_bytes()  # deterministic
    out = capsys.readouterr().out
    assert "flight: 20000 samples at 500.0 Hz -> 39999 at 1000 Hz" in out and "z: highpass" in out
    (tr,) = read_trajectories(tmp_path / "a.h5")
    assert tr.name == "flight" and tr.rate_hz == 1000.0 and tr.meta["rough_config"]["kp"] == 0.2
    with h5py.File(tmp_path / "a.h5") as f:
        assert f.attrs["source"] == str(log) and "rough" in f.attrs["config"]
    bad = tmp_path / "bad.h5"
    with h5py.File(bad, "w") as f:
        f["ts"], f["acc"], f["gyr"] = m.t_s, m.acc_mps2 / 9.81, m.gyr_rads
    assert main(["rough", str(bad), "--out", str(tmp_path / "c.h5")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.h5: acc: median |acc|" in err and "g given as m/s^2" in err
    assert not (tmp_path / "c.h5").exists()


def test_rough_on_broad_translation_trial(broad_dir):
    """Real data: BROAD trial 10 (slow translations, no barometer -> Z by the high-pass chain)."""
    from margnet.io.broad import read_broad

    trial = read_broad(broad_dir / "10_undisturbed_slow_translation_A.mat")
    res = rough_estimate(trial.marg)
    assert res.meta["z_mode"] == "highpass"
    ok = np.all(np.isfinite(trial.opt_quat), axis=1)
    # align the magnetic-north world of the estimate with the optical ENU frame by the mean yaw offset
    qz = quat_from_euler([0.0, 0.0, yaw_offset(res.quat_wxyz, trial.opt_quat)])
    err = np.rad2deg(quat_angle(quat_mul(qz, res.quat_wxyz[ok]), trial.opt_quat[ok]))
    assert err[trial.movement[ok]].mean() < 2.0
    t = trial.marg.t_s
    z = trial.opt_pos[:, 2].copy()
    fin = np.isfinite(z)
    z = np.interp(t, t[fin], z[fin])
    z -= z[0]
    sel = trial.movement
    zh = highpass2(z, trial.rate_hz, 0.03)
    # measured 0.67 vs opt_pos z and 0.94 vs the same double high-pass of it
    assert np.corrcoef(res.pos_m[sel, 2], z[sel])[0, 1] > 0.5
    assert np.corrcoef(res.pos_m[sel, 2], zh[sel])[0, 1] > 0.85
    b, a = butter(1, 0.03, "high", fs=trial.rate_hz)
    np.testing.assert_allclose(zh, lfilter(b, a, lfilter(b, a, z)))


def test_compare_positions_and_yaw_offset():
    rng = np.random.default_rng(0)
    a = rng.standard_normal((300, 3))
    c = compare_positions(a, a)
    assert c["n"] == 300 and all(v == pytest.approx(1.0) for v in c["r"].values())
    b = a.copy()
    b[:, 1] *= -1
    b[5] = np.nan
    c = compare_positions(a, b + [0.5, 0, 0], mask=np.arange(300) >= 10)
    assert c["n"] == 290 and c["r"]["Y"] == pytest.approx(-1.0) and c["rms_m"]["X"] == pytest.approx(0.5)
    q = quat_from_euler(rng.uniform(-1, 1, (50, 3)))
    q_ref = quat_mul(quat_from_euler([0.0, 0.0, 0.7]), q)
    q_ref[3] = np.nan
    assert yaw_offset(q, q_ref) == pytest.approx(0.7, abs=1e-9)


def test_gyro_calibration_sees_through_motor_vibration():
    # at rest on running motors: 120 Hz vibration of 0.06 rad/s on the gyro and 2 m/s^2 on the accelerometer
    tr = truth(10.0, 1000.0, rest_s=3.0, seed=4)
    m = marg_from_truth(tr)
    t = m.t_s
    bias = np.array([0.01, -0.02, 0.015])
    vib = np.sin(2 * np.pi * 120.0 * t)[:, None]
    gyr = m.gyr_rads + bias + 0.06 * vib * [1.0, 0.7, 0.4]
    acc = m.acc_mps2 + 2.0 * vib * [0.6, 1.0, 0.3]
    rec = MargRecord(t_s=t, acc_mps2=acc, gyr_rads=gyr, mag_uT=m.mag_uT, rate_hz=1000.0)
    res = rough_estimate(rec, RoughConfig())
    np.testing.assert_allclose(res.meta["gyro_bias_rads"], bias, atol=2e-3)
    # |mean f|: the vibration does not bias gravity (mean |f| would be ~0.07 m/s^2 high)
    assert abs(res.meta["gravity_mps2"] - 9.81) < 0.01
    assert rough_estimate(rec, RoughConfig(rest_lpf_hz=0.0)).meta["gyro_bias_rads"] is None  # raw std 0.04 > 0.02
