"""Maneuver generator: quadcopter limits, derivative consistency, flatness with rotor drag, flips, loops."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from margnet.core.errors import ConfigError
from margnet.core.frames import G_WORLD_MPS2, GRAVITY_MPS2, quat_from_euler, quat_rotate_inv, wrap_angle
from margnet.io.trajectory import read_trajectories, write_trajectories
from margnet.trajectories.maneuvers import KINDS, ManeuverConfig, flat_attitude, generate, resample, septic

G = GRAVITY_MPS2


def _flip_mask(tr, pad_s=0.0, kinds=("flip",)):
    """Samples inside segments of ``kinds`` (plus ``pad_s``)."""
    m = np.zeros(tr.n, bool)
    segs = tr.meta["segments"]
    for i, s in enumerate(segs):
        if s["kind"] in kinds:
            t1 = segs[i + 1]["t0_s"] if i + 1 < len(segs) else tr.duration_s
            m[(tr.t_s >= s["t0_s"] - pad_s) & (tr.t_s <= t1 + pad_s)] = True
    return m


@pytest.mark.parametrize("kind", list(KINDS))
def test_limits_and_consistent_derivatives(kind):
    cfg = ManeuverConfig()
    tr = generate(kind, 40.0, 11, cfg)
    assert tr.n == 40000 and tr.kind == kind and tr.q_d.shape == (40000, 6)
    speed = np.linalg.norm(tr.qd_d[:, :3], axis=1)
    acc = np.linalg.norm(tr.qdd_d[:, :3], axis=1)
    # bounds hold by construction of the splines; the 100 Hz refit may overshoot by a hair
    assert speed.max() <= cfg.max_speed_mps * 1.01
    assert acc.max() <= cfg.max_acc_mps2 * 1.02
    flat = ~_flip_mask(tr, kinds=("flip", "loop"))  # aerobatics dive faster than g on purpose
    assert tr.qdd_d[flat, 2].min() >= -cfg.max_down_acc_mps2 * 1.02
    # derivatives are those of one spline: central differences agree to O(dt^2)
    dt = 1.0 / tr.rate_hz
    fd1 = (tr.q_d[2:] - tr.q_d[:-2]) / (2 * dt)
    fd2 = (tr.qd_d[2:] - tr.qd_d[:-2]) / (2 * dt)
    assert np.abs(fd1 - tr.qd_d[1:-1]).max() < 1e-3
    assert np.abs(fd2 - tr.qdd_d[1:-1]).max() < 2e-2 * max(1.0, np.abs(tr.qdd_d).max())
    # starts from a hover at rest
    assert np.abs(tr.qd_d[0, :3]).max() < 1e-6 and np.abs(tr.qdd_d[0, :3]).max() < 1e-3


def test_seeded_and_class_checked():
    a, b, c = generate("mixed", 20.0, 5), generate("mixed", 20.0, 5), generate("mixed", 20.0, 6)
    np.testing.assert_array_equal(a.q_d, b.q_d)
    assert not np.allclose(a.q_d, c.q_d)
    with pytest.raises(ConfigError, match="unknown scenario class 'barrel'.*valid: hover, random"):
        generate("barrel", 10.0, 1)
    with pytest.raises(ConfigError, match="intensity"):
        ManeuverConfig(intensity=-1.0)
    with pytest.raises(ConfigError, match="max_down_acc"):
        ManeuverConfig(max_down_acc_mps2=12.0)


def test_rotor_drag_in_body_specific_force():
    """Outside flips the body feels thrust along z plus drag -k v_body in x, y (flatness with drag)."""
    tr = generate("random", 40.0, 3)
    k = tr.meta["drag_coeff"]
    q = quat_from_euler(tr.q_d[:, 3:])
    f = quat_rotate_inv(q, tr.qdd_d[:, :3] - G_WORLD_MPS2)
    vb = quat_rotate_inv(q, tr.qd_d[:, :3])
    assert 0.2 <= k <= 0.45
    np.testing.assert_allclose(f[:, :2], -k * vb[:, :2], atol=0.02)
    assert f[:, 2].min() > 0.3 * G  # thrust never vanishes in normal flight
    assert np.abs(vb[:, :2]).max() > 1.0  # the drag term is exercised


def test_flat_attitude_closed_form():
    # hovering (a = 0) with no speed: level; constant horizontal acceleration a_x: pitch = atan(a / g)
    n = 5
    r, p = flat_attitude(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n), 0.3)
    np.testing.assert_allclose([r, p], 0.0, atol=1e-15)
    acc = np.tile([2.0, 0.0, 0.0], (n, 1))
    r, p = flat_attitude(acc, np.zeros((n, 3)), np.zeros(n), 0.0)
    np.testing.assert_allclose(p, np.arctan2(2.0, G))
    # yawed by 90 deg (nose north) east is to the right: right roll (positive about the FLU x axis)
    r, p = flat_attitude(acc, np.zeros((n, 3)), np.full(n, np.pi / 2), 0.0)
    np.testing.assert_allclose(r, np.arctan2(2.0, G), atol=1e-12)
    np.testing.assert_allclose(p, 0.0, atol=1e-12)


def test_flips_turn_2pi_and_recover():
    tr = generate("roll", 30.0, 2)
    flips = [s for s in tr.meta["segments"] if s["kind"] == "flip"]
    assert flips and all(s["axis"] == "roll" and s["recovery_mps2"] > 0 for s in flips)
    roll_turns = (tr.q_d[-1, 3] - tr.q_d[0, 3]) / (2 * np.pi)
    assert abs(roll_turns - round(roll_turns)) < 0.02  # whole turns only
    peak = np.abs(tr.qd_d[:, 3]).max()
    assert 6.0 < peak < 25.0  # ~350-1400 deg/s, a real flip
    # thrust cut: the body specific force drops to ~flip_thrust_g during the rotation
    q = quat_from_euler(tr.q_d[:, 3:])
    f = quat_rotate_inv(q, tr.qdd_d[:, :3] - G_WORLD_MPS2)
    inside = _flip_mask(tr) & (np.abs(tr.qd_d[:, 3]) > 0.8 * peak)
    assert np.abs(f[inside, 2] - 0.15 * G).max() < 0.3
    # after each flip the vertical velocity is back to ~0
    for s in flips:
        i = np.searchsorted(tr.t_s, s["t0_s"])
        j = i + int(s["duration_s"] * tr.rate_hz) - 2
        if j < tr.n:
            assert abs(tr.qd_d[j, 2]) < 0.05


def test_loops_turn_pitch_and_keep_thrust():
    tr = generate("loop", 40.0, 4)
    segs = tr.meta["segments"]
    done = 0
    for i, s in enumerate(segs[:-1]):
        if s["kind"] != "loop" or segs[i + 1]["t0_s"] >= tr.duration_s:
            continue
        # entry and exit are the same level flight, so pitch changes by exactly -2 pi per loop
        i0, i1 = np.searchsorted(tr.t_s, [s["t0_s"], segs[i + 1]["t0_s"]])
        assert tr.q_d[i1, 4] - tr.q_d[i0, 4] == pytest.approx(-2 * np.pi * s["loops"], abs=0.02)
        assert s["centripetal_mps2"] >= 1.3 * G
        done += 1
    assert done >= 1
    q = quat_from_euler(tr.q_d[:, 3:])
    f = quat_rotate_inv(q, tr.qdd_d[:, :3] - G_WORLD_MPS2)
    assert f[:, 2].min() > 0.2 * G  # positive thrust even inverted at the top of the loop


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.5, 1.5, allow_nan=False))
def test_septic_properties(tau):
    s, ds, d2 = septic(np.array([tau]))
    assert 0.0 <= s[0] <= 1.0 and ds[0] >= -1e-12
    if tau <= 0 or tau >= 1:
        assert ds[0] == pytest.approx(0.0, abs=1e-12) and d2[0] == pytest.approx(0.0, abs=1e-9)


@settings(max_examples=6, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.3, 1.5))
def test_random_flight_bounds_any_seed(seed, intensity):
    cfg = ManeuverConfig(intensity=intensity)
    tr = generate("random", 15.0, seed, cfg)
    vmax = min(cfg.max_speed_mps, cfg.max_speed_mps * intensity)
    amax = min(cfg.max_acc_mps2, cfg.max_acc_mps2 * intensity)
    assert np.linalg.norm(tr.qd_d[:, :3], axis=1).max() <= vmax * 1.01
    assert np.linalg.norm(tr.qdd_d[:, :3], axis=1).max() <= amax * 1.02 + 0.05


def test_trajectory_file_roundtrip_and_resample(tmp_path):
    tr = generate("hover", 5.0, 1, name="000_hover")
    p = write_trajectories(tmp_path / "t.h5", [tr], {"k": 1}, source="test")
    back = read_trajectories(p)[0]
    np.testing.assert_array_equal(back.q_d, tr.q_d)
    low = resample(tr, 250.0)
    assert low.rate_hz == 250.0 and low.n == 1250
    np.testing.assert_allclose(low.q_d, tr.q_d[::4][: low.n], atol=1e-9)
    np.testing.assert_allclose(low.qd_d, tr.qd_d[::4][: low.n], atol=1e-5)


def test_tilt_gain_diagnostic_scales_cruise_tilt_and_keeps_aerobatics():
    """tilt_gain < 1 (the paper-replay emulation) scales flat roll/pitch; loops and flips keep their angles."""
    ref = generate("mixed", 60.0, 3, ManeuverConfig())
    half = generate("mixed", 60.0, 3, ManeuverConfig(tilt_gain=0.5))
    level = generate("random", 30.0, 5, ManeuverConfig(tilt_gain=0.0))
    np.testing.assert_array_equal(half.q_d[:, :3], ref.q_d[:, :3])  # the same path, only the attitude differs
    np.testing.assert_allclose(half.q_d[:, 5], ref.q_d[:, 5], atol=1e-9)
    cruise = ~_flip_mask(ref, pad_s=0.6, kinds=("flip", "loop"))
    # after a flip the unwrapped angles carry 2 pi: compare wrapped
    np.testing.assert_allclose(wrap_angle(half.q_d[cruise, 3:5]), 0.5 * wrap_angle(ref.q_d[cruise, 3:5]), atol=2e-3)
    aero = _flip_mask(ref, kinds=("flip", "loop")) & ~_flip_mask(ref, pad_s=-0.6, kinds=("transit", "cruise"))
    assert aero.any()
    np.testing.assert_allclose(np.abs(half.q_d[aero, 3:5]).max(), np.abs(ref.q_d[aero, 3:5]).max(), rtol=0.02)
    assert np.abs(level.q_d[:, 3:5]).max() < 1e-6
    with pytest.raises(ConfigError, match="tilt_gain"):
        ManeuverConfig(tilt_gain=1.5)
