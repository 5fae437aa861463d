"""Causal bias handling: stillness detector, hover calibration, ZUPT, barometer (closed forms)."""

from __future__ import annotations

import numpy as np
import pytest

from margnet.core.errors import ConfigError, DataError
from margnet.core.frames import GRAVITY_MPS2, quat_from_euler, quat_rotate
from margnet.features.bias import (
    BaroConfig,
    BiasConfig,
    baro_fuse_z,
    baro_kalman_z,
    bias_correct,
    lowpass,
    still_mask,
)

RATE = 100.0


def _record(still_s: float, moving_s: float, rng, yaw_rate=0.8):
    """A vehicle still for ``still_s``, then yawing and accelerating; body-frame sensors, world truth."""
    n0, n1 = int(still_s * RATE), int(moving_s * RATE)
    t = np.arange(n0 + n1) / RATE
    tm = np.clip(t - still_s, 0, None)
    yaw = yaw_rate * tm
    rpy = np.stack([0.05 * np.sin(tm), 0.05 * np.cos(tm) - 0.05, yaw], axis=1)
    q = quat_from_euler(rpy)
    acc_true = np.zeros((len(t), 3))
    acc_true[n0:] = np.stack([np.sin(2 * tm), np.cos(tm) - 1, 0.5 * np.sin(3 * tm)], axis=1)[n0:]
    from margnet.core.frames import quat_rotate_inv

    f_body = quat_rotate_inv(q, acc_true + np.array([0.0, 0.0, GRAVITY_MPS2]))
    gyr = np.zeros((len(t), 3))
    gyr[n0:, 2] = yaw_rate
    f_body += 0.01 * rng.normal(size=f_body.shape)
    gyr += 0.002 * rng.normal(size=gyr.shape)
    return t, q, acc_true, f_body, gyr, n0


def test_still_mask_sees_rest_and_motion():
    rng = np.random.default_rng(0)
    _, _, _, f, g, n0 = _record(3.0, 5.0, rng)
    st = still_mask(f, g, RATE)
    assert st[: n0].mean() > 0.98          # at rest (bar the detector's first samples)
    assert not st[n0 + 100:].any()          # yawing at 0.8 rad/s is never still
    with pytest.raises(DataError, match="gyr_rads"):
        still_mask(f, g[:-1], RATE)


@pytest.mark.parametrize("frame", ["world", "body"])
def test_start_calibration_removes_a_constant_bias_exactly(frame):
    rng = np.random.default_rng(1)
    _, q, a_true, f, g, n0 = _record(3.0, 10.0, rng)
    b = np.array([0.05, -0.08, 0.3])
    # a world-fixed bias, or a sensor-fixed one that rotates with the vehicle
    bias_w = np.broadcast_to(b, a_true.shape) if frame == "world" else quat_rotate(q, np.broadcast_to(b, a_true.shape))
    est = a_true + bias_w
    out, bias, info = bias_correct(est, q, f, g, RATE, BiasConfig(mode="start", frame=frame))
    assert info["calibrated"] and info["calibration_s"] == pytest.approx(3.0, abs=0.05)
    k0 = round(info["calibration_s"] * RATE)
    np.testing.assert_allclose(out[k0:], a_true[k0:], atol=1e-9)   # causal: applied from the run's end
    np.testing.assert_array_equal(out[:k0], est[:k0])                 # nothing known before it ends
    np.testing.assert_allclose(bias[k0:], bias_w[k0:], atol=1e-9)


def test_no_initial_rest_means_no_correction():
    rng = np.random.default_rng(2)
    _, q, a_true, f, g, _ = _record(0.0, 8.0, rng)
    est = a_true + 0.2
    for mode in ("start", "zupt"):
        out, bias, info = bias_correct(est, q, f, g, RATE, BiasConfig(mode=mode))
        assert not info["calibrated"]
        np.testing.assert_array_equal(out, est)
        assert not bias.any()


def test_zupt_tracks_a_bias_that_changes_between_rests():
    from margnet.core.frames import quat_rotate_inv

    rng = np.random.default_rng(3)
    _, q1, a1, f1, g1, _ = _record(3.0, 4.0, rng)
    m = int(5.0 * RATE)  # then a second rest of 5 s at the last attitude
    q = np.vstack([q1, np.broadcast_to(q1[-1], (m, 4))])
    a_true = np.vstack([a1, np.zeros((m, 3))])
    f = np.vstack([f1, quat_rotate_inv(q[-m:], np.broadcast_to([0.0, 0.0, GRAVITY_MPS2], (m, 3)))])
    g = np.vstack([g1, np.zeros((m, 3))])
    drift = np.where(np.arange(len(a_true)) < len(a1), 0.1, 0.4)  # the bias jumps during the flight
    est = a_true + drift[:, None] * np.array([0.0, 0.0, 1.0])
    start, _, _ = bias_correct(est, q, f, g, RATE, BiasConfig(mode="start", frame="world"))
    zupt, _, _ = bias_correct(est, q, f, g, RATE, BiasConfig(mode="zupt", frame="world", tau_bias_s=0.5))
    end = slice(len(a_true) - 50, None)
    np.testing.assert_allclose(start[end, 2], 0.3, atol=1e-9)     # the start calibration is stale
    np.testing.assert_allclose(zupt[end, 2], 0.0, atol=0.01)      # re-learned at the second rest
    np.testing.assert_allclose(zupt[len(a1) - 10:len(a1), 2], a_true[len(a1) - 10:len(a1), 2], atol=1e-9)


def test_baro_fusion_learns_a_vertical_bias():
    rng = np.random.default_rng(4)
    t = np.arange(int(60 * RATE)) / RATE
    a_z = 0.8 * np.sin(0.7 * t)
    z = -0.8 / 0.49 * np.sin(0.7 * t) + 0.8 / 0.7 * t  # double integral of a_z from z=0, v=0
    est = a_z + 0.25
    out, bias = baro_fuse_z(est, z + 0.05 * rng.normal(size=t.size) + 12.0, RATE)
    assert bias[-1000:].mean() == pytest.approx(0.25, abs=0.03)
    assert np.abs(out[-1000:] - a_z[-1000:]).mean() < 0.05
    assert bias[0] == 0.0 or abs(bias[0]) < 0.25  # causal start: no bias known yet
    with pytest.raises(DataError, match="altitudes"):
        baro_fuse_z(est, z[:-1], RATE)


@pytest.mark.parametrize("output", ["bias", "effective"])
def test_baro_fusion_is_exact_for_consistent_constant_acceleration(output):
    # a_z = c and the altitude z0 + c t^2 / 2: the filter's prediction is exact, every innovation is
    # zero, so the bias stays 0 and the output is the input, in both modes
    t = np.arange(2000) / RATE
    c = 0.7
    out, corr = baro_fuse_z(np.full(t.size, c), 3.0 + 0.5 * c * t**2, RATE, BaroConfig(output=output))
    np.testing.assert_allclose(out, c, rtol=0, atol=1e-8)
    np.testing.assert_allclose(corr, 0.0, rtol=0, atol=1e-8)


def test_effective_acceleration_integrates_to_the_filter_velocity():
    rng = np.random.default_rng(6)
    t = np.arange(int(30 * RATE)) / RATE
    a_z = 0.8 * np.sin(0.7 * t) + 0.3 + 0.05 * rng.normal(size=t.size)
    baro = -0.8 / 0.49 * np.sin(0.7 * t) + 0.8 / 0.7 * t + 0.05 * rng.normal(size=t.size)
    cfg = BaroConfig(output="effective", lp_tau_s=0.0)
    x = baro_kalman_z(a_z, baro, RATE, cfg)
    out, corr = baro_fuse_z(a_z, baro, RATE, cfg)
    # unfiltered, the effective acceleration is the filter's velocity increment per step (telescoping sum)
    np.testing.assert_allclose(np.cumsum(out[1:]) / RATE, x[1:, 1] - x[0, 1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(out + corr, a_z, rtol=0, atol=1e-12)
    # with the low-pass: input + LP(effective - input), the low-pass started at the first sample
    lp = baro_fuse_z(a_z, baro, RATE, BaroConfig(output="effective", lp_tau_s=1.0))[0]
    np.testing.assert_allclose(lp, a_z + lowpass(out - a_z, 1.0, RATE), rtol=0, atol=1e-12)


def test_effective_acceleration_removes_a_vertical_bias_from_position():
    rng = np.random.default_rng(7)
    t = np.arange(int(60 * RATE)) / RATE
    a_true = 0.8 * np.sin(0.7 * t)
    z = -0.8 / 0.49 * np.sin(0.7 * t) + 0.8 / 0.7 * t
    est = a_true + 0.25  # a constant bias: 12.5 m of position error after 10 s
    out, _ = baro_fuse_z(est, z + 0.05 * rng.normal(size=t.size), RATE,
                         BaroConfig(output="effective", q_bias=1e-4, lp_tau_s=1.0))
    e = out[-1000:] - a_true[-1000:]  # the last 10 s, integrated twice from the true state
    drift = np.cumsum(np.cumsum(e) / RATE) / RATE
    assert abs(e.mean()) < 0.03 and np.abs(drift).max() < 0.5


def test_configs_are_checked():
    with pytest.raises(ConfigError, match="mode"):
        BiasConfig(mode="always")
    with pytest.raises(ConfigError, match="tau_s"):
        BiasConfig(tau_s=0.0)
    with pytest.raises(ConfigError, match="sigma_baro_m"):
        BaroConfig(sigma_baro_m=float("nan"))
    with pytest.raises(ConfigError, match="output"):
        BaroConfig(output="both")
    with pytest.raises(ConfigError, match="lp_tau_s"):
        BaroConfig(lp_tau_s=-1.0)


def test_correct_channels_uses_the_filter_attitude_and_baro():
    from margnet.features.bias import correct_channels

    rng = np.random.default_rng(5)
    _, q, a_true, f, g, _ = _record(3.0, 20.0, rng)
    est = a_true + np.array([0.0, 0.0, 0.3])
    chans = {"Acc": f, "Gyr": g, "GRDq": q, "GRDa": est}
    direct, _, _ = bias_correct(est, q, f, g, RATE, BiasConfig())
    np.testing.assert_array_equal(correct_channels(chans, "GRDa", RATE, BiasConfig(), BaroConfig()), direct)
    # a barometer that reads the true altitude (here: constant, the truth has no net climb) adds Z fusion
    chans["Baro"] = np.full((len(est), 1), 5.0)
    fused = correct_channels(chans, "GRDa", RATE, BiasConfig(mode="off"), BaroConfig())
    assert np.abs(fused[-200:, 2] - a_true[-200:, 2]).mean() < np.abs(est[-200:, 2] - a_true[-200:, 2]).mean()
    with pytest.raises(DataError, match="'EKFq' is missing"):
        correct_channels(chans, "EKFa", RATE)
    with pytest.raises(ConfigError, match="acceleration token"):
        correct_channels(chans, "GRDq", RATE)
