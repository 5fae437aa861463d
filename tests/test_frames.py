"""Quaternion / frame conventions: property tests and closed forms."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from margnet.core import frames as fr

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
quats = arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-3)
vecs = arrays(np.float64, 3, elements=st.floats(-10, 10, allow_nan=False))
eulers = st.tuples(
    st.floats(-np.pi + 1e-6, np.pi, allow_nan=False),
    st.floats(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, allow_nan=False),
    st.floats(-np.pi + 1e-6, np.pi, allow_nan=False),
).map(np.array)


@given(quats)
def test_matrix_is_rotation(q):
    R = fr.quat_to_matrix(q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)


@given(quats, quats, vecs)
def test_product_composes_rotations(p, q, v):
    lhs = fr.quat_rotate(fr.quat_mul(p, q), v)
    rhs = fr.quat_rotate(p, fr.quat_rotate(q, v))
    np.testing.assert_allclose(lhs, rhs, atol=1e-9)


@given(quats, vecs)
def test_rotate_inverse_and_conjugate(q, v):
    np.testing.assert_allclose(fr.quat_rotate_inv(q, fr.quat_rotate(q, v)), v, atol=1e-9)
    qn = fr.quat_normalize(q)
    np.testing.assert_allclose(fr.quat_rotate(fr.quat_conj(qn), v), fr.quat_rotate_inv(qn, v), atol=1e-9)


@given(quats)
def test_matrix_quat_roundtrip_and_scipy(q):
    qc = fr.quat_canonical(q)
    assert qc[0] >= 0
    # q and -q are one rotation; near w = 0 the sign is numerically arbitrary: compare rotations
    assert fr.quat_angle(fr.matrix_to_quat(fr.quat_to_matrix(q)), qc) < 1e-6
    np.testing.assert_allclose(fr.to_rotation(q).as_matrix(), fr.quat_to_matrix(q), atol=1e-12)
    assert fr.quat_angle(fr.from_rotation(fr.to_rotation(q)), qc) < 1e-6


@given(eulers)
def test_euler_roundtrip_and_zyx_convention(rpy):
    q = fr.quat_from_euler(rpy)
    np.testing.assert_allclose(fr.quat_to_euler(q), rpy, atol=1e-7)
    # intrinsic ZYX = Rz(yaw) Ry(pitch) Rx(roll), same as scipy's "ZYX" with [yaw, pitch, roll]
    R_sp = Rotation.from_euler("ZYX", [rpy[2], rpy[1], rpy[0]]).as_matrix()
    np.testing.assert_allclose(fr.quat_to_matrix(q), R_sp, atol=1e-12)


@given(quats)
def test_euler_ranges(q):
    r, p, y = fr.quat_to_euler(q)
    assert -np.pi <= r <= np.pi and -np.pi / 2 <= p <= np.pi / 2 and -np.pi <= y <= np.pi
    np.testing.assert_allclose(fr.quat_angle(fr.quat_from_euler([r, p, y]), q), 0.0, atol=1e-6)


def test_specific_force_at_rest_reads_plus_g_up():
    q = np.array([1.0, 0, 0, 0])
    f = fr.quat_rotate_inv(q, np.zeros(3) - fr.G_WORLD_MPS2)
    np.testing.assert_allclose(f, [0, 0, fr.GRAVITY_MPS2])
    # rolled 90 deg about x (left side down): body y points down -> reads -g on y? No:
    # roll +90: body y -> world z (up); the up axis reads +g.
    q90 = fr.quat_from_euler([np.pi / 2, 0, 0])
    f = fr.quat_rotate_inv(q90, -fr.G_WORLD_MPS2)
    np.testing.assert_allclose(f, [0, fr.GRAVITY_MPS2, 0], atol=1e-12)


def test_yaw_heading_enu():
    # yaw = +90 deg: body x (forward) points north (+y world ENU)
    q = fr.quat_from_euler([0, 0, np.pi / 2])
    np.testing.assert_allclose(fr.quat_rotate(q, [1, 0, 0]), [0, 1, 0], atol=1e-12)


@settings(max_examples=50)
@given(eulers, arrays(np.float64, 3, elements=st.floats(-3, 3, allow_nan=False)))
def test_body_rates_match_numeric_quaternion_derivative(rpy, rpy_dot):
    dt = 1e-6
    q0 = fr.quat_from_euler(rpy - rpy_dot * dt)
    q1 = fr.quat_from_euler(rpy + rpy_dot * dt)
    # omega_body = 2 * vec(q* (x) dq/dt)
    dq = (q1 - q0) / (2 * dt)
    w_num = 2 * fr.quat_mul(fr.quat_conj(fr.quat_from_euler(rpy)), dq)[1:]
    np.testing.assert_allclose(fr.euler_rates_to_body_rates(rpy, rpy_dot), w_num, atol=1e-5)


def test_frame_conversions():
    # NED north (1,0,0) is ENU (0,1,0); down is -up
    np.testing.assert_allclose(fr.NED_TO_ENU @ [1, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(fr.NED_TO_ENU @ [0, 0, 1], [0, 0, -1])
    # NWU west (0,1,0) is ENU (-1,0,0)
    np.testing.assert_allclose(fr.NWU_TO_ENU @ [0, 1, 0], [-1, 0, 0])
    np.testing.assert_allclose(fr.NWU_TO_ENU @ [1, 0, 0], [0, 1, 0])
    # identity attitude in NED/FRD (nose north, level) is yaw +90 deg in ENU/FLU
    q = fr.convert_world_quat([1, 0, 0, 0], fr.NED_TO_ENU, fr.FRD_TO_FLU)
    np.testing.assert_allclose(fr.quat_angle(q, fr.quat_from_euler([0, 0, np.pi / 2])), 0, atol=1e-9)


def test_rotvec_small_and_large():
    rv = np.array([[0, 0, 0], [1e-10, 0, 0], [0, np.pi / 2, 0]])
    q = fr.quat_from_rotvec(rv)
    ref = fr.from_rotation(Rotation.from_rotvec(rv))
    np.testing.assert_allclose(q, ref, atol=1e-12)


def test_wrap_angle():
    np.testing.assert_allclose(fr.wrap_angle([np.pi, -np.pi, 3 * np.pi, 0.1]), [np.pi, np.pi, np.pi, 0.1])
