"""Trajectory file round trip and validation."""

from __future__ import annotations

import numpy as np
import pytest

from margnet.core.errors import DataError
from margnet.core.records import Trajectory
from margnet.io.trajectory import read_trajectories, write_trajectories


def _traj(n=50, name="a"):
    t = np.arange(n) / 100.0
    q = np.column_stack([np.sin(t), t, t**2, 0 * t, 0.1 * t, t]).astype(float)
    return Trajectory(name=name, kind="test", rate_hz=100.0, t_s=t, q_d=q, qd_d=np.gradient(q, axis=0) * 100,
                      qdd_d=np.zeros_like(q), meta={"k": 1})


def test_roundtrip_and_deterministic(tmp_path):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    write_trajectories(a, [_traj(), _traj(name="b")], {"x": 1})
    write_trajectories(b, [_traj(), _traj(name="b")], {"x": 1})
    assert a.read_bytes() == b.read_bytes()
    out = read_trajectories(a)
    assert [t.name for t in out] == ["a", "b"]
    np.testing.assert_array_equal(out[0].q_d, _traj().q_d)
    assert out[0].meta == {"k": 1}


def test_rejects_bad(tmp_path):
    tr = _traj()
    tr.q_d[3, 2] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        write_trajectories(tmp_path / "x.h5", [tr])
    assert not (tmp_path / "x.h5").exists()
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(DataError, match="junk.h5"):
        read_trajectories(tmp_path / "junk.h5")
