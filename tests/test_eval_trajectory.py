"""ATE / RPE as evo defines them (closed forms, scipy peer) and TUM trajectory files."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from margnet.core.errors import DataError
from margnet.core.frames import from_rotation, quat_from_euler, quat_mul
from margnet.metrics import trajectory as tj


def _lissajous(n=500, rate=100.0):
    t = np.arange(n) / rate
    pos = np.stack([3 * np.sin(0.5 * t), 2 * np.sin(0.8 * t + 1), 0.5 * t], axis=1)
    return t, pos


def test_statistics_match_evo_definitions():
    e = np.array([1.0, 2.0, 2.0, 5.0])
    s = tj.error_statistics(e)
    assert s == pytest.approx({"rmse": np.sqrt(34 / 4), "mean": 2.5, "median": 2.0, "std": np.std(e), "min": 1.0,
                               "max": 5.0, "sse": 34.0})


def test_ape_constant_offset():
    _, ref = _lissajous()
    d = np.array([0.3, -0.4, 1.2])
    est = ref + d
    none = tj.ape(ref, est)
    np.testing.assert_allclose(none.error, np.linalg.norm(d))
    assert none.stats["rmse"] == pytest.approx(1.3)
    assert tj.ape(ref, est, align="se3").stats["max"] < 1e-9
    assert tj.ape(ref, est, align="origin").stats["max"] < 1e-12


@settings(max_examples=30, deadline=None)
@given(rv=st.lists(st.floats(-3, 3), min_size=3, max_size=3), t=st.lists(st.floats(-50, 50), min_size=3, max_size=3),
       scale=st.floats(0.2, 5.0))
def test_umeyama_recovers_similarity(rv, t, scale):
    _, x = _lissajous(200)
    R = Rotation.from_rotvec(rv).as_matrix()
    y = scale * x @ R.T + np.array(t)
    Ra, ta, c = tj.umeyama_alignment(x, y, with_scale=True)
    np.testing.assert_allclose(Ra, R, atol=1e-8)
    np.testing.assert_allclose(ta, t, atol=1e-6)
    assert c == pytest.approx(scale, rel=1e-9)
    assert tj.ape(y, x, align="sim3").stats["max"] < 1e-6
    # rigid alignment cannot undo the scale
    if abs(scale - 1) > 0.1:
        assert tj.ape(y, x, align="se3").stats["rmse"] > 1e-3


def test_umeyama_rotation_matches_scipy_wahba(rng):
    x = rng.normal(size=(100, 3))
    y = x @ Rotation.from_rotvec([0.2, -0.5, 1.0]).as_matrix().T + 5 + rng.normal(size=(100, 3)) * 0.1
    R, t, _ = tj.umeyama_alignment(x, y)
    # scipy solves the same Wahba problem on the centred points
    peer, _ = Rotation.align_vectors(y - y.mean(0), x - x.mean(0))
    np.testing.assert_allclose(R, peer.as_matrix(), atol=1e-9)
    np.testing.assert_allclose(t, y.mean(0) - R @ x.mean(0), atol=1e-12)


def test_umeyama_degenerate_raises():
    x = np.outer(np.arange(10.0), [1.0, 2.0, 3.0])
    with pytest.raises(DataError, match="degenerate"):
        tj.umeyama_alignment(x, x)


def test_origin_alignment_uses_orientation():
    # estimate = reference seen from a frame rotated 90 deg about z: origin alignment with the
    # orientations undoes it (evo: T_ref,0 T_est,0^-1), a translation-only shift cannot
    _, ref = _lissajous()
    Rz = Rotation.from_euler("z", 90, degrees=True)
    q_ref = np.tile([1.0, 0, 0, 0], (len(ref), 1))
    q_est = np.tile(from_rotation(Rz.inv()), (len(ref), 1))
    est = ref @ Rz.inv().as_matrix().T
    assert tj.ape(ref, est, align="origin", quat_ref=q_ref, quat_est=q_est).stats["max"] < 1e-9
    assert tj.ape(ref, est, align="origin").stats["max"] > 1.0


def test_rpe_pairs_like_evo():
    np.testing.assert_array_equal(tj.rpe_pairs(11, 5), [[0, 5], [5, 10]])
    np.testing.assert_array_equal(tj.rpe_pairs(12, 5), [[0, 5], [5, 10]])
    assert tj.rpe_pairs(101, 10).shape == (10, 2)
    assert tj.rpe_pairs(101, 10, all_pairs=True).shape == (91, 2)
    with pytest.raises(DataError, match="no pairs"):
        tj.rpe_pairs(5, 5)


def test_rpe_translation_of_linear_drift_with_rotation():
    # reference yawing at 0.5 rad/s; estimate with identical orientation and a linear position drift:
    # the relative error translation is R_j^T (drift over the pair), norm = |v| delta dt
    t, ref = _lissajous()
    rpy = np.stack([np.zeros_like(t), 0.1 * np.ones_like(t), 0.5 * t], axis=1)
    q = quat_from_euler(rpy)
    v = np.array([0.2, 0.1, -0.2])
    est = ref + t[:, None] * v
    res = tj.rpe(ref, est, delta=20, quat_ref=q, quat_est=q)
    np.testing.assert_allclose(res.error, np.linalg.norm(v) * 20 / 100.0, rtol=1e-10)
    assert res.unit == "m" and res.pairs.shape == (24, 2)
    # without orientations the same value (identity poses)
    np.testing.assert_allclose(tj.rte(ref, est, delta=20).error, np.linalg.norm(v) * 0.2, rtol=1e-10)
    # an SE(3) transform of the whole estimate does not change RPE
    Rg = Rotation.from_rotvec([0.3, 0.2, -1.0])
    est2 = est @ Rg.as_matrix().T + 7.0
    q2 = quat_mul(np.tile(from_rotation(Rg), (len(q), 1)), q)
    np.testing.assert_allclose(tj.rpe(ref, est2, delta=20, quat_ref=q, quat_est=q2).error, res.error, rtol=1e-9)


def test_rpe_rotation_angle():
    t, ref = _lissajous()
    q_ref = quat_from_euler(np.stack([0 * t, 0 * t, 0.3 * t], 1))
    q_est = quat_from_euler(np.stack([0 * t, 0 * t, 0.35 * t], 1))  # yaw drifts at 0.05 rad/s
    res = tj.rpe(ref, ref, delta=10, quat_ref=q_ref, quat_est=q_est, relation="rotation_deg", all_pairs=True)
    np.testing.assert_allclose(res.error, np.degrees(0.05 * 0.1), rtol=1e-6)
    assert res.unit == "deg"


def test_ape_bad_input():
    _, ref = _lissajous(10)
    with pytest.raises(DataError, match="same number"):
        tj.ape(ref, ref[:5])
    bad = ref.copy()
    bad[3, 1] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        tj.ape(ref, bad)
    with pytest.raises(DataError, match="unknown alignment"):
        tj.ape(ref, ref, align="sim2")


def test_tum_roundtrip_and_scalar_last(tmp_path, rng):
    t, pos = _lissajous(50)
    q = from_rotation(Rotation.random(50, random_state=1))
    path = tj.write_tum(tmp_path / "traj.tum", t + 1e9, pos, q)
    lines = path.read_text().splitlines()
    assert lines[0] == tj.TUM_HEADER and len(lines) == 51
    first = [float(v) for v in lines[1].split()]
    assert len(first) == 8
    # scalar last on disk: qx qy qz qw, i.e. scipy's as_quat() order
    np.testing.assert_allclose(first[4:], Rotation.random(50, random_state=1).as_quat()[0], atol=1e-15)
    np.testing.assert_allclose(first[4:], [q[0, 1], q[0, 2], q[0, 3], q[0, 0]], atol=1e-15)
    t2, p2, q2 = tj.read_tum(path)
    np.testing.assert_array_equal(t2, t + 1e9)
    np.testing.assert_array_equal(p2, pos)
    np.testing.assert_allclose(q2, q, atol=1e-15)


def test_tum_identity_when_position_only(tmp_path):
    path = tj.write_tum(tmp_path / "p.txt", [0.0, 0.01], [[1.0, 2.0, 3.0], [1.5, 2.0, 3.0]])
    assert path.read_text().splitlines()[1] == "0.0 1.0 2.0 3.0 0.0 0.0 0.0 1.0"


@pytest.mark.parametrize(
    "content, msg",
    [
        ("0 1 2 3 0 0 0 1\n0.1 1 2 3 0 0 1\n", "line 2: expected 8"),
        ("# c\n0 1 2 3 0 0 0 1\n0 1 2 3 0 0 0 1\n", "line 3: time is not strictly"),
        ("0 1 2 x 0 0 0 1\n", "line 1: not a number"),
        ("0 1 2 3 0 0 0 2\n", "quaternion norm"),
        ("0 1 2 nan 0 0 0 1\n", "non-finite"),
        ("# only a comment\n", "holds no poses"),
    ],
)
def test_tum_bad_files(tmp_path, content, msg):
    p = tmp_path / "bad.tum"
    p.write_text(content)
    with pytest.raises(DataError, match=msg) as ei:
        tj.read_tum(p)
    assert "bad.tum" in str(ei.value)


def test_tum_missing_file_and_bad_write(tmp_path):
    with pytest.raises(DataError, match="cannot read"):
        tj.read_tum(tmp_path / "nope.tum")
    with pytest.raises(DataError, match="strictly increasing"):
        tj.write_tum(tmp_path / "w.tum", [0.0, 0.0], np.zeros((2, 3)))
    assert not (tmp_path / "w.tum").exists()
