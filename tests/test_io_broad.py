"""BROAD reader: .mat and .hdf5 layouts, NaN handling, one-line errors on bad files."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import scipy.io as sio

from margnet.core import frames
from margnet.core.errors import DataError
from margnet.io.broad import list_broad_trials, read_broad, read_reference_results


def _trial(n=400, rate=285.7142857142857, seed=0):
    rng = np.random.default_rng(seed)
    q = frames.quat_normalize(np.tile([1.0, 0.1, -0.2, 0.3], (n, 1)) + 0.01 * rng.normal(size=(n, 4)))
    d = {
        "imu_gyr": 0.1 * rng.normal(size=(n, 3)),
        "imu_acc": frames.quat_rotate_inv(q, [0, 0, 9.81]) + 0.05 * rng.normal(size=(n, 3)),
        "imu_mag": frames.quat_rotate_inv(q, [0, 20.0, -40.0]),
        "opt_quat": q.copy(),
        "opt_pos": rng.normal(size=(n, 3)),
        "movement": (np.arange(n) > 100).astype(np.uint8),
        "sampling_rate": rate,
        "info": "synthetic trial",
    }
    d["opt_quat"][10:20] = np.nan
    d["opt_pos"][10:20] = np.nan
    return d


def _write_h5(path, d, transpose=False, rate_as_attr=False):
    with h5py.File(path, "w") as f:
        for k, v in d.items():
            if k == "info" or (k == "sampling_rate" and rate_as_attr):
                f.attrs[k] = v
            else:
                a = np.asarray(v)
                f[k] = a.T if (transpose and a.ndim == 2) else a


def test_mat_and_hdf5_layouts_read_the_same(tmp_path):
    d = _trial()
    sio.savemat(tmp_path / "01_test.mat", d)
    _write_h5(tmp_path / "02_test.hdf5", d)
    _write_h5(tmp_path / "03_test.hdf5", d, transpose=True, rate_as_attr=True)
    trials = [read_broad(p) for p in list_broad_trials(tmp_path)]
    assert [t.name for t in trials] == ["01_test", "02_test", "03_test"]
    for t in trials:
        np.testing.assert_array_equal(t.marg.gyr_rads, d["imu_gyr"])
        np.testing.assert_array_equal(t.marg.acc_mps2, d["imu_acc"])
        np.testing.assert_array_equal(t.marg.mag_uT, d["imu_mag"])
        np.testing.assert_array_equal(t.opt_quat, d["opt_quat"])  # NaN rows kept as they are
        assert t.movement.dtype == bool and t.movement.sum() == 299
        assert t.rate_hz == d["sampling_rate"]
        np.testing.assert_allclose(np.diff(t.marg.t_s), 1 / d["sampling_rate"])
        assert t.info == "synthetic trial"
        assert t.marg.source.endswith(t.name + (".mat" if t.name.startswith("01") else ".hdf5"))


def test_shared_broad_trial(broad_dir):
    files = list_broad_trials(broad_dir)
    assert len(files) >= 20 and all(not f.name.startswith("reference_") for f in files)
    t = read_broad(files[0])
    assert t.name == "01_undisturbed_slow_rotation_A"
    assert abs(t.rate_hz - 285.714) < 1e-3 and t.marg.n == t.opt_quat.shape[0] == t.movement.shape[0]
    assert np.isnan(t.opt_quat).any(axis=1).sum() > 0  # the optical reference has gaps
    ref = read_reference_results(broad_dir / "reference_madgwick_per_trial.mat")
    assert ref["param_names"] == ["beta"] and len(ref["params"]["beta"]) == 30
    assert len(ref["trials"]) == 39 and ref["trials"][t.name]["total"].shape == (30,)


@pytest.mark.parametrize("damage, match", [
    (lambda d: d.pop("imu_mag"), "missing 'imu_mag'"),
    (lambda d: d.pop("movement"), "missing 'movement'"),
    (lambda d: d.update(imu_acc=d["imu_acc"][:, :2]), "'imu_acc' has shape"),
    (lambda d: d.update(imu_gyr=d["imu_gyr"][:-5]), "samples"),
    (lambda d: d["imu_gyr"].__setitem__((7, 1), np.nan), "'imu_gyr' holds 1 non-finite samples"),
    (lambda d: d.update(sampling_rate=-1.0), "sampling_rate"),
    (lambda d: d.update(movement=np.full(400, 3)), "only 0 and 1"),
    (lambda d: d.update(opt_quat=2 * d["opt_quat"]), "unit-norm"),
    (lambda d: d.update(imu_acc=d["imu_acc"] / 9.81), "wrong unit"),
])
def test_bad_files_raise_one_line_data_errors(tmp_path, damage, match):
    d = _trial()
    damage(d)
    p = tmp_path / "bad.mat"
    sio.savemat(p, d)
    with pytest.raises(DataError, match=match) as e:
        read_broad(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_corrupt_and_missing_files(tmp_path):
    p = tmp_path / "x.mat"
    p.write_bytes(b"not a mat file at all")
    with pytest.raises(DataError, match="not a readable MATLAB file"):
        read_broad(p)
    h = tmp_path / "x.hdf5"
    h.write_bytes(b"garbage")
    with pytest.raises(DataError, match="HDF5"):
        read_broad(h)
    with pytest.raises(DataError, match="not found"):
        read_broad(tmp_path / "none.mat")
    with pytest.raises(DataError, match="no BROAD trial files"):
        list_broad_trials(tmp_path / "empty") if (tmp_path / "empty").mkdir() is None else None
    with pytest.raises(DataError, match="not a BROAD results file"):
        sio.savemat(tmp_path / "r.mat", {"a": 1})
        read_reference_results(tmp_path / "r.mat")
