"""6-DOF bench: M and V against the Lagrangian by finite differences, exact tracking, PID behaviour."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from margnet.core.errors import ConfigError
from margnet.core.frames import GRAVITY_MPS2
from margnet.sim.bench import BenchConfig, BenchParams, LinkConfig, mass_matrix, run_bench
from margnet.trajectories.maneuvers import generate

P = BenchParams.from_config(BenchConfig())


def _rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _links(q):
    """Independent forward kinematics (chain order q = [x, y, z, yaw, pitch, roll]): CoM and rotation per link."""
    p = np.array(q[:3])
    Rs = [np.eye(3)] * 3
    R = _rot("z", q[3])
    Rs.append(R)
    R = R @ _rot("y", q[4])
    Rs.append(R)
    R = R @ _rot("x", q[5])
    Rs.append(R)
    base = [np.array([q[0], 0, 0]), np.array([q[0], q[1], 0]), p]
    coms = base + [p + Rs[i] @ P.com[i] for i in (3, 4, 5)]
    return coms, Rs


def _energy(q, qd, eps=1e-6):
    """Kinetic energy from link velocities by central differences along qd; potential energy of the lifted links."""
    c1, R1 = _links(q + eps * qd)
    c0, R0 = _links(q - eps * qd)
    T = 0.0
    for i in range(6):
        v = (c1[i] - c0[i]) / (2 * eps)
        W = (R1[i] - R0[i]) / (2 * eps) @ _links(q)[1][i].T  # skew(omega) = Rdot R^T
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        Iw = _links(q)[1][i] @ P.inertia[i] @ _links(q)[1][i].T
        T += 0.5 * P.mass[i] * v @ v + 0.5 * w @ Iw @ w
    c, _ = _links(q)
    U = sum(P.mass[i] * GRAVITY_MPS2 * c[i][2] for i in range(2, 6))  # x, y carriages ride on rails
    return T, U


angles = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=15, deadline=None)
@given(st.tuples(angles, angles, angles), st.tuples(*[st.floats(-2, 2)] * 6))
def test_mass_matrix_is_the_kinetic_energy_hessian(ang, qd):
    q = np.array([0.3, -0.2, 1.0, *ang])
    M = mass_matrix(q, P.mass, P.com, P.inertia)
    np.testing.assert_allclose(M, M.T, atol=1e-15)
    assert np.linalg.eigvalsh(M).min() > 0
    # T is quadratic in qd: T(qd) = 1/2 qd^T M qd for any qd
    qd = np.array(qd)
    T, _ = _energy(q, qd)
    assert T == pytest.approx(0.5 * qd @ M @ qd, rel=1e-6, abs=1e-9)


@settings(max_examples=10, deadline=None)
@given(st.tuples(angles, angles, angles), st.tuples(*[st.floats(-3, 3)] * 6))
def test_bias_term_is_euler_lagrange(ang, qd):
    """V = Mdot qd - dT/dq + dU/dq, every term by central differences of independently computed energies."""
    q = np.array([0.1, 0.2, -0.4, *ang])
    qd = np.array(qd)
    _, V = mass_matrix(q, P.mass, P.com, P.inertia, qd_chain=qd)
    h = 1e-5
    Mdot = (mass_matrix(q + h * qd, P.mass, P.com, P.inertia) - mass_matrix(q - h * qd, P.mass, P.com, P.inertia)) \
        / (2 * h)
    dT = np.zeros(6)
    dU = np.zeros(6)
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        Mp, Mm = mass_matrix(q + e, P.mass, P.com, P.inertia), mass_matrix(q - e, P.mass, P.com, P.inertia)
        dT[j] = 0.5 * qd @ (Mp - Mm) @ qd / (2 * h)
        dU[j] = (_energy(q + e, qd)[1] - _energy(q - e, qd)[1]) / (2 * h)
    np.testing.assert_allclose(V, Mdot @ qd - dT + dU, rtol=1e-5, atol=1e-6)


def test_gravity_load_on_z_and_gimbal():
    _, V = mass_matrix(np.zeros(6), P.mass, P.com, P.inertia, qd_chain=np.zeros(6))
    # the z joint lifts the z carriage and the three gimbal links; x, y carry no weight
    assert V[2] == pytest.approx(GRAVITY_MPS2 * P.mass[2:].sum())
    assert V[0] == V[1] == 0.0
    # pitch CoM offset 3 mm forward on the pitch link: gravity torque about the pitch axis
    assert abs(V[4]) > 1e-4


def _const_motion(n=3000, rate=1000.0, vel=(1.5, -0.5, 0.8, 0.0, 0.0, 0.7), q0=(0.0, 0.0, 0.0, 0.0, 0.0, 0.2)):
    t = np.arange(n) / rate
    vel, q0 = np.array(vel), np.array(q0)
    return t, q0 + t[:, None] * vel, np.tile(vel, (n, 1)), np.zeros((n, 6))


def test_exact_model_tracks_constant_velocity_exactly():
    t, q, qd, qdd = _const_motion()
    r = run_bench(t, q, qd, qdd, BenchConfig(model_error=0.0))
    np.testing.assert_allclose(r.q, q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.qd, qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.qdd, 0.0, atol=1e-10)


def test_tracking_small_on_real_maneuvers_and_bumpless_start():
    tr = generate("mixed", 20.0, 8)
    r = run_bench(tr.t_s, tr.q_d, tr.qd_d, tr.qdd_d)
    assert r.tracking_rms["max_pos_m"] < 1e-4 and r.tracking_rms["max_ang_rad"] < 1e-3
    np.testing.assert_allclose(r.qdd[0], tr.qdd_d[0], atol=1e-9)  # integrators preset: no start-up kick
    # eq. 2 literally (PID + V, derivative on the measurement, no feed-forward): larger but bounded lag
    r2 = run_bench(tr.t_s, tr.q_d, tr.qd_d, tr.qdd_d, BenchConfig(control="pid"))
    assert r.tracking_rms["max_pos_m"] < r2.tracking_rms["max_pos_m"] < 0.05
    assert r2.tracking_rms["max_ang_rad"] < 0.05
    # a worse model leaves more for the PID: tracking error grows with model_error
    r3 = run_bench(tr.t_s, tr.q_d, tr.qd_d, tr.qdd_d, BenchConfig(model_error=0.3))
    assert r3.tracking_rms["max_pos_m"] > r.tracking_rms["max_pos_m"]


def test_substeps_converge():
    tr = generate("roll", 8.0, 1)
    a = run_bench(tr.t_s, tr.q_d, tr.qd_d, tr.qdd_d, BenchConfig(substeps=1))
    b = run_bench(tr.t_s, tr.q_d, tr.qd_d, tr.qdd_d, BenchConfig(substeps=4))
    np.testing.assert_allclose(a.q, b.q, atol=1e-6)
    np.testing.assert_allclose(a.qdd, b.qdd, atol=1e-2)


def test_bad_bench_configs():
    with pytest.raises(ConfigError, match="unknown joint 'w'"):
        BenchConfig(links={"w": LinkConfig(1.0)})
    with pytest.raises(ConfigError, match="mass must be > 0"):
        BenchConfig(links={"roll": LinkConfig(-1.0)})
    with pytest.raises(ConfigError, match="model_error"):
        BenchConfig(model_error=1.5)
    with pytest.raises(ConfigError, match="6 non-negative"):
        BenchConfig(static_friction=(1.0, 2.0))
    t, q, qd, qdd = _const_motion(n=400)
    with pytest.raises(ConfigError, match="diverged"):
        run_bench(t, q, qd, qdd, BenchConfig(bandwidth_rads=(1e5,) * 6))
