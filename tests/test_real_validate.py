"""BROAD dataset (leave-trials-out) and `margnet validate broad` on cropped BROAD trials with a tiny model."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from _real_synth import crop_broad
from margnet.cli import main
from margnet.core.errors import ConfigError
from margnet.dataset import Dataset
from margnet.io.broad import read_broad
from margnet.metrics.correlation import r_xyza
from margnet.nn import Estimator
from margnet.real.broadset import BroadDatasetConfig, broad_scenario, build_broad_dataset
from margnet.real.optical import band_limit
from margnet.real.validate import ValidateConfig, validate_broad, window_errors, window_starts

TRIALS = ("10_undisturbed_slow_translation_A", "11_undisturbed_slow_translation_B",
          "15_undisturbed_fast_translation_A", "06_undisturbed_fast_rotation_A")


@pytest.fixture(scope="module")
def cropped(tmp_path_factory, broad_dir):
    """Four BROAD trials cut to 35 s around the start of their movement phase (.hdf5 layout)."""
    d = tmp_path_factory.mktemp("broad")
    for t in TRIALS:
        crop_broad(broad_dir / f"{t}.mat", d / f"{t}.hdf5", pre_s=4.0, dur_s=35.0)
    return d


@pytest.fixture(scope="module")
def trained(cropped, tmp_path_factory):
    """A BROAD dataset holding out trial 15 (test) and 11 (validation), and a tiny model trained by `margnet train`."""
    d = tmp_path_factory.mktemp("model")
    ds = d / "broad.h5"
    assert main(["validate", "broad-dataset", "--data", str(cropped), "--out", str(ds), "--test", "15",
                 "--validation", "11", "--json", str(d / "ds.json")]) == 0
    model = d / "m.safetensors"
    assert main(["train", str(ds), "--arch", "cfnn1", "--hidden", "4", "--inputs", "AccGyrMagGRDa", "--max-epochs",
                 "3", "--out", str(model), "--quiet"]) == 0
    return ds, model


def test_broad_dataset_splits_by_trial(trained, cropped, tmp_path):
    ds_path, _ = trained
    ds = Dataset.open(ds_path)
    assert ds.rate_hz == 100.0 and ds.attrs["decimation"] == 0
    with h5py.File(ds_path) as f:
        trial_of = {n: f["scenarios"][n].attrs["trial"] for n in f["scenarios"]}
        ts = json.loads(f.attrs["trial_splits"])
    assert ts["test"] == [TRIALS[2]] and ts["validation"] == [TRIALS[1]]
    assert sorted(ts["train"]) == sorted([TRIALS[0], TRIALS[3]])
    for split, names in ds.splits.items():
        assert {trial_of[n] for n in names} == set(ts[split])  # leave-trials-out: no trial in two splits
    X, Y, seg = ds.arrays("AccGyrMagGRDeIMUfANGq", "all")
    assert np.all(np.isfinite(X)) and np.all(np.isfinite(Y))
    # segments are the valid-truth runs: the truth of a segment equals the whole trial's truth there
    sc = broad_scenario(read_broad(cropped / f"{TRIALS[2]}.hdf5"))
    ok = sc["valid"] & sc["quat_valid"]
    test = np.concatenate([ds.scenario(n)["target"] for n in ds.splits["test"]])
    np.testing.assert_array_equal(test, sc["target"][ok][: test.shape[0]])
    assert test.shape[0] <= ok.sum()
    # same inputs + seed: same bytes
    again = tmp_path / "again.h5"
    cfg = BroadDatasetConfig(test_trials=["15"], validation_trials=["11"])
    build_broad_dataset(cropped, again, cfg)
    assert again.read_bytes() == ds_path.read_bytes()


def test_broad_dataset_config_errors(cropped, tmp_path):
    with pytest.raises(ConfigError, match="no BROAD trial '99'"):
        build_broad_dataset(cropped, tmp_path / "x.h5", BroadDatasetConfig(test_trials=["99"]))
    with pytest.raises(ConfigError, match="the train split holds no trial"):
        build_broad_dataset(cropped, tmp_path / "x.h5", BroadDatasetConfig(
            trials=["10", "11"], test_trials=["10"], validation_trials=["11"]))
    # a seeded split of whole trials when none is named
    s = build_broad_dataset(cropped, tmp_path / "y.h5", BroadDatasetConfig(), seed=3)
    assert sorted(sum(s["trials"].values(), [])) == sorted(TRIALS)


def test_window_errors_closed_form():
    # constant acceleration from the true state: trapezoid double integration is exact
    t = np.arange(2000) / 100.0
    a = np.tile([0.5, -0.2, 0.1], (2000, 1))
    v = a * t[:, None]
    p = 0.5 * a * t[:, None] ** 2
    valid = np.ones(2000, dtype=bool)
    valid[700] = False
    starts = window_starts(valid, np.ones(2000, dtype=bool), [500, 1000], 100)
    assert 200 not in starts and 700 not in starts and 600 in starts  # 200 + 500 and the start 700 are invalid
    assert starts.max() < 1000
    err = window_errors(t, a, p, v, starts, [500, 1000])
    assert err.shape == (starts.size, 2, 3) and err.max() < 1e-9
    err = window_errors(t, a + [0.1, 0, 0], p, v, starts, [500, 1000])
    np.testing.assert_allclose(err[:, :, 0], np.broadcast_to([0.05 * 25, 0.05 * 100], (starts.size, 2)), rtol=1e-9)


def test_validate_broad_contract(trained, cropped, tmp_path, capsys):
    _, model = trained
    out = tmp_path / "v.json"
    assert main(["validate", "broad", str(model), "--data", str(cropped), "--trials", "15,10",
                 "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "15_undisturbed_fast_translation_A" in text and "overall" in text and "VQFa" in text
    doc = json.loads(out.read_text())
    assert set(doc["trials"]) == {TRIALS[0], TRIALS[2]}
    assert doc["trials"][TRIALS[2]]["split"] == "test" and doc["trials"][TRIALS[0]]["split"] == "train"
    for entry in [*doc["trials"].values(), doc["overall"]]:
        for m in ("model", "EKFa", "GRDa", "VQFa"):
            e = entry[m]
            assert set(e["r"]) == {"X", "Y", "Z", "A"} and all(-1 <= v <= 1 for v in e["r"].values())
            assert len(e["pos_err_5s"]) == 3 and len(e["pos_err_10s"]) == 3
    # hand-held motion, 9-axis filters: the baselines track the optical truth closely
    t15 = doc["trials"][TRIALS[2]]
    assert t15["VQFa"]["r"]["A"] > 0.95 and t15["EKFa"]["r"]["A"] > 0.9
    assert t15["windows"] >= 15
    # the scheme's floor (integrating the optical acceleration itself) is far below any estimator's error
    assert max(t15["integration_floor"]["pos_err_5s"]) < 0.1
    assert max(t15["integration_floor"]["pos_err_5s"]) < min(t15["VQFa"]["pos_err_5s"])
    # r recomputed independently from the trial's arrays
    sc = broad_scenario(read_broad(cropped / f"{TRIALS[2]}.hdf5"), tokens=["VQFa"])
    mask = sc["valid"] & sc["movement"]
    r = r_xyza(sc["target"][mask], band_limit(sc["VQFa"], 100.0)[mask])
    assert r == pytest.approx(t15["VQFa"]["r"], abs=1e-12)
    assert t15["samples"] == int(mask.sum())


def test_validate_unseen_and_errors(trained, cropped, tmp_path, capsys):
    _, model = trained
    doc = validate_broad(model, cropped, ValidateConfig(horizons_s=(5.0,)), unseen=True)
    assert set(doc["trials"]) == {TRIALS[2]}  # trained on 10 and 06, early-stopped on 11
    assert "pos_err_5s" in doc["overall"]["model"] and "pos_err_10s" not in doc["overall"]["model"]
    est = Estimator.load(model)
    assert doc["spec"] == est.spec == "AccGyrMagGRDa"
    assert main(["validate", "broad", str(model), "--data", str(tmp_path / "none")]) == 2
    assert "BROAD data folder not found" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "01_x.mat").write_bytes(b"not a mat file")
    assert main(["validate", "broad", str(model), "--data", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "01_x.mat" in err and "not a readable MATLAB file" in err
    assert main(["validate", "broad", str(tmp_path / "no.safetensors"), "--data", str(cropped)]) == 2


def test_validate_broad_overall_rows(trained, cropped):
    _, model = trained
    doc = validate_broad(model, cropped, trials=["15", "10"])
    ov = doc["overall"]
    assert {"model", "EKFa", "GRDa", "VQFa", "integration_floor"} <= set(ov)  # the keys it had
    assert set(ov["baselines"]) == {"EKFa", "GRDa", "VQFa", "EKFa+bias", "GRDa+bias", "VQFa+bias"}
    for row in [ov["model"], *ov["baselines"].values()]:  # the ROW of margnet evaluate / validate flights
        assert set(row["r"]) == {"X", "Y", "Z", "A"} and set(row["pos_err_m"]) == {"5", "10", "15"}
        assert all(v is None or len(v) == 3 for v in row["pos_err_m"].values())
    assert ov["baselines"]["VQFa"]["r"] == pytest.approx(ov["VQFa"]["r"], abs=1e-12)  # same samples, same band
    assert ov["row_windows"] > 0
