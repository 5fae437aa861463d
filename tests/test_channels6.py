"""Magnetometer-free channels: the 6-axis tokens, their heading, `dataset build --filters ...EKF6...`."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from _real_synth import marg_from_truth, truth
from margnet.cli import main
from margnet.core.errors import DataError
from margnet.core.frames import quat_from_euler, quat_to_euler
from margnet.core.records import MargRecord
from margnet.core.stats import r_xyza
from margnet.dataset import Dataset, DatasetConfig
from margnet.features import channels as ch
from margnet.features.compute import align_heading, record_channels, record_filters
from margnet.sim.simulate import SimConfig, run_simulation


def test_grammar_stays_prefix_free_and_unique():
    toks = list(ch.TOKENS)
    assert all(a == b or not b.startswith(a) for a in toks for b in toks)
    assert len(ch.COLUMN_INDEX) == sum(len(c) for c in ch.TOKENS.values())
    assert set(ch.SIX_AXIS) == {f"{f}6{s}" for f in ("EKF", "GRD", "VQF") for s in "eqa"}
    assert ch.columns("AccGyrVQF6aGRD6qIMUf")[6:13] == ["Vqf6AX", "Vqf6AY", "Vqf6AZ", "Grd6QW", "Grd6QX", "Grd6QY",
                                                       "Grd6QZ"]
    assert ch.dim("AccGyrEKF6eEKF6qEKF6aIMUf") == 3 + 3 + 3 + 4 + 3 + 4
    assert ch.parse("EKF6aEKFa") == ["EKF6a", "EKFa"]
    assert [ch.needs_mag(t) for t in ("Mag", "GRDa", "GRD6a", "Acc", "VQF6q")] == [True, True, False, False, False]
    assert ch.quat_token("VQF6a") == "VQF6q" and ch.filter_of("IMUf") is None
    assert ch.UNITS["EKF6e"] == "rad" and ch.UNITS["GRD6a"] == "m/s2"
    assert list(ch.columns_attr([])) == list(ch.LEGACY) and "VQF6a" in ch.columns_attr(["VQF6a"])


def test_cli_channels_lists_six_axis_columns(capsys):
    assert main(["channels", "AccGyrVQF6a"]) == 0
    assert capsys.readouterr().out.split() == ["AX", "AY", "AZ", "GX", "GY", "GZ", "Vqf6AX", "Vqf6AY", "Vqf6AZ",
                                               "dim", "9"]


def test_align_heading_turns_the_whole_output():
    rpy = np.column_stack([0.1 * np.ones(50), -0.2 * np.ones(50), np.linspace(0, 1, 50)])
    q = quat_from_euler(rpy)
    a = np.tile([1.0, 0.0, 0.2], (50, 1))
    out = align_heading({"VQF6q": q, "VQF6e": rpy.copy(), "VQF6a": a.copy(), "VQFq": q}, yaw_rad=0.5, index=10)
    e = quat_to_euler(out["VQF6q"])
    np.testing.assert_allclose(e[:, :2], rpy[:, :2], atol=1e-12)  # tilt unchanged
    np.testing.assert_allclose(e[10, 2], 0.5, atol=1e-12)
    d = 0.5 - rpy[10, 2]
    np.testing.assert_allclose(out["VQF6a"][:, :2], np.tile([np.cos(d), np.sin(d)], (50, 1)), atol=1e-12)
    np.testing.assert_allclose(out["VQF6e"], e)
    assert out["VQFq"] is q  # 9-axis channels keep their magnetic heading


def test_record_channels_without_magnetometer():
    tr = truth(20.0, 100.0, rest_s=1.0, seed=4)
    m = marg_from_truth(tr, noise=0.5)
    imu = MargRecord(t_s=m.t_s, acc_mps2=m.acc_mps2, gyr_rads=m.gyr_rads, mag_uT=None, rate_hz=100.0)
    out = record_channels(imu, DatasetConfig())  # no tokens: the 6-axis variants of the configured filters
    assert {"EKF6a", "GRD6q", "VQF6e"} <= set(out) and "EKFa" not in out and "Mag" not in out
    assert record_filters(DatasetConfig(filters=["GRD", "VQF6"]), False) == ["GRD6", "VQF6"]
    assert record_filters(DatasetConfig(filters=["GRD", "VQF6"]), True) == ["GRD", "VQF6"]
    # heading: 0 at the first sample by default, or the one given at a sample
    for f in ("EKF6", "GRD6", "VQF6"):
        assert out[f"{f}e"][0, 2] == pytest.approx(0.0, abs=1e-12)
    out = record_channels(imu, DatasetConfig(), tokens=["VQF6a", "VQF6e"], heading_rad=1.0, heading_index=500)
    assert out["VQF6e"][500, 2] == pytest.approx(1.0, abs=1e-12) and set(out) >= {"VQF6a", "t_s"}
    with pytest.raises(DataError, match="missing channel 'mag': GRDa needs a magnetometer"):
        record_channels(imu, DatasetConfig(), tokens=["VQF6a", "GRDa"])
    # with the true attitude, the 6-axis heading is the truth's: world acceleration close to the truth's
    class T:
        acc_mps2, pos_m, vel_mps, quat_wxyz = tr["acc_mps2"], tr["pos_m"], tr["vel_mps"], tr["quat_wxyz"]
    out = record_channels(imu, DatasetConfig(), truth=T(), tokens=["VQF6a"])
    assert np.corrcoef(out["VQF6a"][200:, 0], out["target"][200:, 0])[0, 1] > 0.9


@pytest.fixture(scope="module")
def small_db(tmp_path_factory):
    d = tmp_path_factory.mktemp("db6")
    run_simulation(SimConfig(total_duration_s=24, duration_range_s=(6, 8), min_scenarios=3), seed=0, out=d / "db.h5")
    return d


def test_dataset_build_stores_six_axis_channels_only_when_asked(small_db):
    d = small_db
    assert main(["dataset", "build", str(d / "db.h5"), "--out", str(d / "a.h5"), "--quiet"]) == 0
    assert main(["dataset", "build", str(d / "db.h5"), "--out", str(d / "b.h5"), "--quiet",
                 "--filters", "EKF,GRD,VQF,EKF6,GRD6,VQF6"]) == 0
    a, b = Dataset.open(d / "a.h5"), Dataset.open(d / "b.h5")
    assert not set(ch.SIX_AXIS) & set(a.tokens) and set(ch.SIX_AXIS) <= set(b.tokens)
    with h5py.File(d / "a.h5") as f:
        assert set(json.loads(f.attrs["columns"])) == set(ch.LEGACY)  # the paper's tokens only, as before
    for n in a.names:  # the paper's channels are the same bytes either way
        sa, sb = a.scenario(n), b.scenario(n)
        for k in sa:
            np.testing.assert_array_equal(sa[k], sb[k])
        # 6-axis heading = the truth's at the first sample; tilt as the 9-axis filter's
        assert sb["EKF6e"][0, 2] == pytest.approx(sb["ANGe"][0, 2], abs=1e-9)
        r6, r9 = (r_xyza(sb["target"], sb[k])["A"] for k in ("VQF6a", "VQFa"))
        assert r6 == pytest.approx(r9, abs=0.1)
    X, _, _ = b.arrays("AccGyrVQF6aIMUf", "train")
    assert X.shape[1] == 13 and np.isfinite(X).all()
    assert main(["dataset", "build", str(d / "db.h5"), "--out", str(d / "c.h5"), "--filters", "EKF7"]) == 2
