"""Dataset assembly: splits, per-scenario processing, end-to-end build and reader, CLI."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _helpers import EARTH_UT, motion_scenario
from margnet.cli import main
from margnet.core.config import from_dict
from margnet.core.errors import ConfigError, DataError
from margnet.core.frames import G_WORLD_MPS2, quat_angle, quat_rotate, quat_to_euler
from margnet.core.records import MargRecord, Scenario
from margnet.dataset import (
    Dataset,
    DatasetConfig,
    SplitConfig,
    assign_splits,
    build_dataset,
    file_sha256,
)
from margnet.features import channels as ch
from margnet.features.compute import process_scenario
from margnet.features.imuf import decimate, imuf
from margnet.filters import run_filter
from margnet.io.database import open_database, write_database


def analytic_scenario(name: str, seconds: float, rng, rate: float = 1000.0, kind: str = "test",
                      translate: bool = True) -> Scenario:
    """Closed-form motion: sinusoidal translation (optional), yaw spin and a roll wobble; noisy sensors."""
    t = np.arange(int(round(seconds * rate))) / rate
    w = 2 * np.pi * np.array([0.4, 0.3, 0.5])
    amp = np.array([1.0, 0.8, 0.3]) if translate else np.zeros(3)
    pos = amp * np.sin(w * t[:, None])
    vel = amp * w * np.cos(w * t[:, None])
    acc = -amp * w**2 * np.sin(w * t[:, None])
    spin, wob, fw = 0.5, 0.3, 2 * np.pi * 0.2
    rpy = np.stack([wob * np.sin(fw * t), np.zeros_like(t), spin * t], axis=1)
    rpy_dot = np.stack([wob * fw * np.cos(fw * t), np.zeros_like(t), np.full_like(t, spin)], axis=1)
    # body rates of ZYX Euler angles with pitch = 0: p = roll', q = yaw' sin(roll), r = yaw' cos(roll)
    gyr = np.stack([rpy_dot[:, 0], rpy_dot[:, 2] * np.sin(rpy[:, 0]), rpy_dot[:, 2] * np.cos(rpy[:, 0])], axis=1)
    return motion_scenario(name, t, pos, vel, acc, rpy, gyr, rng, EARTH_UT, rate=rate, kind=kind, meta={"seed": 1})


@pytest.fixture(scope="module")
def tiny_db(tmp_path_factory):
    rng = np.random.default_rng(7)
    lengths = [3.0, 2.0, 2.5, 1.5, 2.0, 3.5]
    scns = [analytic_scenario(f"{i:03d}_test", s, rng) for i, s in enumerate(lengths)]
    path = tmp_path_factory.mktemp("db") / "db.h5"
    write_database(path, scns, config={"test": True}, seed=7, earth_field_uT=EARTH_UT)
    return path


# --- splits ------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 5000), min_size=3, max_size=40), st.integers(0, 2**31))
def test_splits_partition_and_reproducible(lengths, seed):
    names = [f"{i:03d}" for i in range(len(lengths))]
    s = assign_splits(names, lengths, seed=seed)
    all_ = s["train"] + s["validation"] + s["test"]
    assert sorted(all_) == names  # every scenario exactly once
    assert all(len(v) >= 1 for v in s.values())
    assert assign_splits(names, lengths, seed=seed) == s
    # cuts at the scenario boundary nearest to 70 % / 85 %: off by at most one scenario's share
    total, big = sum(lengths), max(lengths)
    n_of = dict(zip(names, lengths, strict=True))
    if len(lengths) >= 6 and big <= 0.05 * total:
        for k, f in (("train", 0.70), ("validation", 0.15), ("test", 0.15)):
            assert abs(sum(n_of[x] for x in s[k]) / total - f) <= big / total + 1e-12


def test_splits_paper_scale_within_2_percent():
    # the simulator's paper preset: 2500 s in 25 scenarios of 30-180 s (each 1-7 % of the data), at 100 Hz
    rng = np.random.default_rng(0)
    worst = 0.0
    for seed in range(40):
        d = np.clip(rng.uniform(30, 180, 25), 30, 180)
        lengths = np.round(d * 2500 / d.sum() * 100).astype(int)
        names = [f"{i:03d}" for i in range(len(lengths))]
        s = assign_splits(names, lengths, seed=seed)
        n_of = dict(zip(names, lengths, strict=True))
        for k, f in (("train", 0.70), ("validation", 0.15), ("test", 0.15)):
            worst = max(worst, abs(sum(n_of[x] for x in s[k]) / lengths.sum() - f))
    assert worst < 0.02


def test_splits_keep_shuffled_order():
    names = [f"{i:03d}" for i in range(30)]
    s = assign_splits(names, [100 + 7 * i for i in range(30)], seed=11)
    perm = [names[i] for i in np.random.default_rng(11).permutation(30)]
    for v in s.values():  # each split lists its scenarios in the seeded random order
        assert v == [x for x in perm if x in v]


def test_splits_seed_changes_order_and_errors():
    names = [f"{i:03d}" for i in range(20)]
    a = assign_splits(names, [100] * 20, seed=1)
    b = assign_splits(names, [100] * 20, seed=2)
    assert a != b
    assert [len(a[k]) for k in ("train", "validation", "test")] == [14, 3, 3]
    assert [len(v) for v in assign_splits(["a", "b", "c"], [100, 1, 1]).values()] == [1, 1, 1]
    with pytest.raises(DataError, match="at least 3 scenarios"):
        assign_splits(["a", "b"], [10, 10])
    with pytest.raises(ConfigError, match="sum to 1"):
        from_dict(SplitConfig, {"train": 0.8})


# --- one scenario ------------------------------------------------------------------------


def test_process_scenario_without_filters(rng):
    scn = analytic_scenario("000_x", 1.234, rng)
    cfg = DatasetConfig(filters=[])
    out = process_scenario(scn, 10, cfg, 1000.0)
    assert out["t_s"].shape == (123,)
    np.testing.assert_allclose(out["t_s"], scn.truth.t_s[9::10][:123])  # the last raw sample of each block
    np.testing.assert_allclose(out["target"], decimate(scn.truth.acc_mps2, 10))
    np.testing.assert_allclose(out["Acc"], scn.marg.acc_mps2[:1230].reshape(123, 10, 3).mean(axis=1))
    np.testing.assert_allclose(out["pos_m"], scn.truth.pos_m[9:1230:10])
    np.testing.assert_allclose(out["IMUf"], imuf(out["Acc"], out["Gyr"], 100.0))
    assert (out["ANGq"][:, 0] >= 0).all()
    np.testing.assert_allclose(out["ANGe"][:, 2], np.angle(np.exp(1j * 0.5 * out["t_s"])), atol=1e-9)
    # the block mean of the true acceleration is the raw right-rectangle sum over the block, so at the
    # instants it integrates to the true velocity up to the trapezoid end correction dt/2 (a_m - a_0)
    a_at = scn.truth.acc_mps2[9:1230:10]
    v = scn.truth.vel_mps[9] + np.cumsum(out["target"][1:], axis=0) * 0.01 - 0.0005 * (a_at[1:] - a_at[0])
    np.testing.assert_allclose(v, out["vel_mps"][1:], atol=1e-5)
    assert not any(k.startswith(("EKF", "GRD", "VQF")) for k in out)


def test_filters_run_at_the_nn_rate(rng):
    # no translation: gravity is the only specific force, so every filter must find the true attitude
    scn = analytic_scenario("000_spin", 6.0, rng, translate=False)
    out = process_scenario(scn, 10, DatasetConfig(), 1000.0)
    m = out["t_s"].shape[0]
    for f in ("EKF", "GRD", "VQF"):
        q = out[f"{f}q"]
        assert q.shape == (m, 4) and (q[:, 0] >= 0).all()
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
        np.testing.assert_allclose(out[f"{f}e"], quat_to_euler(q), atol=1e-12)
        err_deg = np.degrees(quat_angle(q, out["ANGq"]))[100:]  # after 1 s of convergence
        # 0.5 rad/s of yaw times the block mean's 4.5 ms delay is 0.13 deg of the error
        assert err_deg.mean() < 0.5, f
        assert np.sqrt(np.mean((out[f"{f}a"][100:] - out["target"][100:]) ** 2)) < 0.2, f
    # the filters saw the decimated record, not the raw one
    raw = run_filter("GRD", MargRecord(t_s=out["t_s"], acc_mps2=out["Acc"], gyr_rads=out["Gyr"],
                                       mag_uT=out["Mag"], rate_hz=100.0))
    np.testing.assert_allclose(out["GRDq"], raw.quat_wxyz, atol=1e-12)


def test_process_scenario_rejects_bad_data(rng):
    scn = analytic_scenario("000_bad", 0.5, rng)
    cfg = DatasetConfig(filters=[])
    scn.marg.gyr_rads[100, 1] = np.nan
    with pytest.raises(DataError, match="'000_bad' gyr holds 1 non-finite"):
        process_scenario(scn, 10, cfg, 1000.0)
    scn = analytic_scenario("001_gap", 0.5, rng)
    scn.marg.t_s = scn.marg.t_s.copy()
    scn.marg.t_s[300:] += 0.05
    with pytest.raises(DataError, match="'001_gap': sample spacing .* at sample 300"):
        process_scenario(scn, 10, cfg, 1000.0)
    scn = analytic_scenario("002_back", 0.5, rng)
    scn.marg.t_s = scn.marg.t_s.copy()
    scn.marg.t_s[200] = scn.marg.t_s[198]
    with pytest.raises(DataError, match="not strictly increasing at sample 200"):
        process_scenario(scn, 10, cfg, 1000.0)
    with pytest.raises(DataError, match="too short"):
        process_scenario(analytic_scenario("003_short", 0.015, rng), 10, cfg, 1000.0)
    with pytest.raises(DataError, match="does not match 500 Hz"):
        process_scenario(analytic_scenario("004_rate", 0.5, rng), 10, cfg, 500.0)


def test_config_rate_and_decimation():
    assert DatasetConfig().factor(1000.0) == 10
    assert DatasetConfig(rate_hz=None, decimation=32).factor(1000.0) == 32
    assert DatasetConfig(rate_hz=31.25, decimation=32).factor(1000.0) == 32
    with pytest.raises(ConfigError, match="disagree"):
        DatasetConfig(rate_hz=100.0, decimation=8).factor(1000.0)
    with pytest.raises(ConfigError, match="not 1000 Hz divided by an integer"):
        DatasetConfig(rate_hz=300.0).factor(1000.0)


# --- end to end ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def built(tiny_db, tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "ds.h5"
    summary = build_dataset(tiny_db, out, DatasetConfig(filters=[]), seed=3)
    return out, summary


def test_build_and_read_back(tiny_db, built):
    out, summary = built
    ds = Dataset.open(out)
    assert ds.rate_hz == 100.0 and ds.decimation == 10 and ds.seed == 3
    assert sorted(ds.split_names("all")) == ds.names == [f"{i:03d}_test" for i in range(6)]
    assert summary["samples"] == {k: ds.n_samples(k) for k in ("train", "validation", "test")}
    assert sum(summary["samples"].values()) == 1450  # 14.5 s at 100 Hz
    assert ds.attrs["source_db_sha256"] == file_sha256(tiny_db)
    assert ds.attrs["source_db"] == str(tiny_db) and ds.attrs["code_version"]
    assert ds.config["rate_hz"] == 100.0 and ds.config["filters"] == []
    assert from_dict(DatasetConfig, ds.config) == DatasetConfig(filters=[])  # the record is a loadable config
    # the simulated barometer travels as the Baro channel (Z fusion of the default estimator)
    assert ds.tokens == ["Acc", "Gyr", "Mag", "ANGe", "ANGq", "IMUf", "Baro"]
    with h5py.File(out) as f:
        assert f["scenarios/000_test/Acc"].attrs["unit"] == "m/s2"
        assert f["scenarios/000_test/Baro"].attrs["unit"] == "m"
        assert f["scenarios/000_test/IMUf"].attrs["unit"] == "m/s2,rad/s,m/s2,m/s3"
    with open_database(tiny_db) as db:
        raw = db.load("000_test").marg.baro_m
    np.testing.assert_allclose(ds.scenario("000_test")["Baro"][:, 0], raw.reshape(-1, 10).mean(axis=1), rtol=1e-12)


def test_arrays_contract(built):
    ds = Dataset.open(built[0])
    spec = "AccGyrMagIMUf"
    for split in ("train", "validation", "test"):
        X, Y, seg = ds.arrays(spec, split)
        names = ds.splits[split]
        assert X.shape == (ds.n_samples(split), ch.dim(spec)) and Y.shape == (X.shape[0], 3)
        assert np.array_equal(np.unique(seg), np.arange(len(names))) and (np.diff(seg) >= 0).all()
        for i, name in enumerate(names):  # scenarios in split order, samples in time order
            sc = ds.scenario(name)
            np.testing.assert_array_equal(X[seg == i], np.hstack([sc["Acc"], sc["Gyr"], sc["Mag"], sc["IMUf"]]))
            np.testing.assert_array_equal(Y[seg == i], sc["target"])
            assert (np.diff(sc["t_s"]) > 0).all()
    X, _, _ = ds.arrays("AccGyr", "test")
    Xs, _, _ = ds.arrays("AccGyr-GX", "test")
    np.testing.assert_array_equal(Xs, X[:, [0, 1, 2, 4, 5]])
    Xo, _, _ = ds.arrays("GyrAcc", "test")
    np.testing.assert_array_equal(Xo, X[:, [3, 4, 5, 0, 1, 2]])
    with pytest.raises(DataError, match="lacks channel 'EKFe'"):
        ds.arrays("AccEKFe", "train")
    Xb, _, _ = ds.arrays("Baro", "test")
    assert Xb.shape == (ds.n_samples("test"), 1)
    with pytest.raises(ConfigError, match="unknown split"):
        ds.arrays("Acc", "training")


def test_build_is_byte_identical_and_seeded(tiny_db, built, tmp_path):
    out, _ = built
    again = tmp_path / "again.h5"
    build_dataset(tiny_db, again, DatasetConfig(filters=[]), seed=3)
    assert again.read_bytes() == out.read_bytes()
    orders = set()
    for seed in (4, 5):
        p = tmp_path / f"s{seed}.h5"
        build_dataset(tiny_db, p, DatasetConfig(filters=[]), seed=seed)
        orders.add(tuple(Dataset.open(p).split_names("all")))
    orders.add(tuple(Dataset.open(out).split_names("all")))
    assert len(orders) > 1


def test_cli_build_info_and_errors(tiny_db, tmp_path, capsys):
    out, js = tmp_path / "ds50.h5", tmp_path / "s.json"
    rc = main(["dataset", "build", str(tiny_db), "--out", str(out), "--rate", "50", "--filters", "none",
               "--antialias", "butter", "--json", str(js), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    summary = json.loads(js.read_text())
    assert summary["rate_hz"] == 50.0 and summary["decimation"] == 20
    assert sum(summary["samples"].values()) == Dataset.open(out).n_samples("all") == 725
    assert Dataset.open(out).config["antialias"] == "butter"
    capsys.readouterr()
    assert main(["dataset", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "50 Hz (decimation 20" in text and "channels Acc Gyr Mag ANGe ANGq IMUf" in text
    for args, msg in [
        (["--rate", "300"], "rate 300 Hz is not 1000 Hz divided by an integer"),
        (["--rate", "100", "--decimation", "10"], "not both"),
        (["--filters", "KALMAN"], "filters must be distinct names"),
    ]:
        assert main(["dataset", "build", str(tiny_db), "--out", str(tmp_path / "x.h5"), "--quiet", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert msg in err and "\n" not in err
    assert not (tmp_path / "x.h5").exists()
    assert main(["dataset", "build", str(tmp_path / "nope.h5"), "--out", str(tmp_path / "x.h5")]) == 2
    assert "database not found" in capsys.readouterr().err


def test_build_with_filters_and_config_file(tiny_db, tmp_path):
    cfg = tmp_path / "ds.toml"
    cfg.write_text('rate_hz = 50\nfilters = ["GRD", "EKF"]\n[split]\ntrain = 0.5\nvalidation = 0.25\ntest = 0.25\n'
                   '[filter_config.grd]\nbeta = 0.05\n')
    out = tmp_path / "f.h5"
    assert main(["dataset", "build", str(tiny_db), "--out", str(out), "--config", str(cfg), "--quiet"]) == 0
    ds = Dataset.open(out)
    assert ds.rate_hz == 50.0 and ds.config["filter_config"]["grd"]["beta"] == 0.05
    assert "EKFq" in ds.tokens and "GRDa" in ds.tokens and "VQFe" not in ds.tokens
    X, Y, seg = ds.arrays("AccGyrMagGRDeIMUf", "validation")
    assert X.shape[1] == 16 and np.isfinite(X).all() and np.isfinite(Y).all()
    # the cut nearest to 50 % is off by at most half the longest scenario (3.5 s of 14.5 s)
    assert abs(ds.n_samples("train") / ds.n_samples("all") - 0.5) <= 175 / 1450


def test_end_to_end_from_the_simulator(tmp_path):
    # a tiny database from the simulator's own API, then the full default build (100 Hz, EKF/GRD/VQF)
    from margnet.sim.simulate import SimConfig, run_simulation

    db = tmp_path / "sim.h5"
    cfg = SimConfig(total_duration_s=8.0, duration_range_s=(2.0, 2.0), min_scenarios=4,
                    classes=["random", "flip", "hover", "loop"])
    run_simulation(cfg, 5, db, workers=1)
    out = tmp_path / "ds.h5"
    summary = build_dataset(db, out, seed=1)
    ds = Dataset.open(out)
    assert summary["samples"] == {"train": 400, "validation": 200, "test": 200}
    assert ds.tokens == list(ch.LEGACY)  # every paper channel is there (6-axis ones only when asked for)
    X, Y, seg = ds.arrays("AccGyrMagGRDeIMUf", "all")
    assert X.shape == (800, 16) and np.isfinite(X).all() and np.isfinite(Y).all()
    for name in ds.names:
        sc = ds.scenario(name)
        # the decimated accelerometer, rotated by the true attitude, minus gravity, is the decimated
        # target up to the sensor model's noise and bias (block mean: same filter on both)
        resid = quat_rotate(sc["quat_wxyz"], sc["Acc"]) + G_WORLD_MPS2 - sc["target"]
        assert np.sqrt(np.mean(resid**2)) < 1.0, name
        for f in ("EKF", "GRD", "VQF"):
            np.testing.assert_allclose(np.linalg.norm(sc[f"{f}q"], axis=1), 1.0, atol=1e-9)


def test_open_rejects_non_datasets(tiny_db, tmp_path):
    with pytest.raises(DataError, match="not a margnet dataset"):
        Dataset.open(tiny_db)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    with pytest.raises(DataError, match="junk.h5: not a readable HDF5 file"):
        Dataset.open(junk)
