"""Gain tuning on a (small, synthetic) database and the `filters run` command."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from _helpers import synthetic_scenario
from margnet.cli import main
from margnet.core import frames
from margnet.core.config import load_config
from margnet.core.errors import ConfigError
from margnet.filters import FilterConfig, run_filter
from margnet.filters.synth import EARTH_FIELD_UT, synthetic_marg
from margnet.io.database import write_database
from margnet.paper.tune import TuneConfig, config_toml, tune


def _scenario(i, n, rate, **kw):
    rec, q, a = synthetic_marg(n, rate, seed=100 + i, **kw)
    return synthetic_scenario(f"{i:03d}_synthetic", rec, q, a, meta={"seed": i})


def _db(path, n_scen=2, n=12000, **kw):
    write_database(path, [_scenario(i, n, 1000.0, **kw) for i in range(n_scen)], {"test": True}, seed=1,
                   rate_hz=1000.0, earth_field_uT=EARTH_FIELD_UT)
    return path


SMALL = dict(beta=[0.005, 0.5], gyro_noise=[0.01], bias_noise=[1e-4], acc_noise=[0.05, 3.0], mag_noise=[0.2])


def test_tuning_prefers_strong_correction_when_the_gyro_is_biased(tmp_path):
    db = _db(tmp_path / "bias.h5", gyr_bias=(0.08, -0.06, 0.05), acc_amp_mps2=0.05, acc_noise=0.01, mag_noise=0.05)
    fc, rep = tune(db, TuneConfig(**SMALL))
    assert fc.grd.beta == 0.5 and fc.ekf.acc_noise == 0.05
    assert rep["rate_hz"] == 100.0 and rep["scenarios"] == ["000_synthetic", "001_synthetic"]
    rows = {r["beta"]: r["rmse_deg"] for r in rep["grd"]["grid"]}
    assert rows[0.005] > 2 * rows[0.5]  # an uncorrected 0.1 rad/s bias drifts by degrees per second


def test_tuning_prefers_weak_correction_when_accelerations_are_large(tmp_path):
    db = _db(tmp_path / "acc.h5", gyr_noise=0.0005, acc_amp_mps2=6.0, rate_amp_rads=0.3, quiet_start_s=2.0)
    fc, rep = tune(db, TuneConfig(**SMALL))
    assert fc.grd.beta == 0.005 and fc.ekf.acc_noise == 3.0
    best = rep["ekf"]["best"]
    assert best["rmse_deg"] == min(r["rmse_deg"] for r in rep["ekf"]["grid"])
    assert len(rep["ekf"]["grid"]) == 2


def test_tune_cli_writes_a_loadable_config(tmp_path):
    db = _db(tmp_path / "db.h5", n_scen=1, n=6000)
    cfg = tmp_path / "tune.toml"
    cfg.write_text("beta = [0.02, 0.2]\ngyro_noise = [0.01]\nbias_noise = [1e-4]\nacc_noise = [0.1]\n"
                   "mag_noise = [0.1, 1.0]\nskip_s = 0.5\n")
    out = tmp_path / "tuned.toml"
    assert main(["filters", "tune", "--db", str(db), "--config", str(cfg), "--out", str(out), "--no-progress"]) == 0
    fc = load_config(FilterConfig, out)
    assert fc.grd.beta in (0.02, 0.2) and fc.ekf.mag_noise in (0.1, 1.0)
    assert (tmp_path / "tuned.json").is_file()
    assert load_config(FilterConfig, _write(tmp_path / "again.toml", config_toml(fc))) == fc
    bad = _write(tmp_path / "bad.toml", "beta = []\n")
    assert main(["filters", "tune", "--db", str(db), "--config", str(bad), "--out", str(out)]) == 2
    with pytest.raises(ConfigError, match="tune.acc_noise"):
        TuneConfig(acc_noise=[float("nan")])


def _write(p, text):
    p.write_text(text)
    return p


def test_run_cli_writes_quaternions(tmp_path, broad_dir):
    db = _db(tmp_path / "db.h5", n_scen=1, n=3000)
    out = tmp_path / "o.h5"
    assert main(["filters", "run", "--db", str(db), "--filter", "GRD", "--filter", "EKF6", "--out", str(out)]) == 0
    from margnet.io.database import open_database

    with open_database(db) as d:
        marg = d.load(d.names[0]).marg
    with h5py.File(out) as f:
        assert f.attrs["format"] == "margnet-orientation/1" and "code_version" in f.attrs and "config" in f.attrs
        assert set(f) == {"t_s", "GRD", "EKF6"}
        np.testing.assert_array_equal(f["GRD/quat_wxyz"][()], run_filter("GRD", marg).quat_wxyz)
        np.testing.assert_array_equal(f["EKF6/euler_rad"][()], run_filter("EKF6", marg).euler_rad)
        assert f["GRD/acc_ext_mps2"].attrs["unit"] == "m/s2"
    # the same inputs give the same bytes (no timestamps)
    out2 = tmp_path / "o2.h5"
    assert main(["filters", "run", "--db", str(db), "--filter", "GRD", "--filter", "EKF6", "--out", str(out2)]) == 0
    assert out.read_bytes() == out2.read_bytes()
    trial = sorted(broad_dir.glob("0*.mat"))[0]
    assert main(["filters", "run", "--broad", str(trial), "--filter", "VQF", "--out", str(tmp_path / "b.h5")]) == 0
    with h5py.File(tmp_path / "b.h5") as f:
        q = f["VQF/quat_wxyz"][()]
        assert np.all(np.isfinite(q)) and np.allclose(np.linalg.norm(q, axis=1), 1)
        assert frames.quat_to_euler(q).shape == f["VQF/euler_rad"].shape
    # a generic log (margnet.io.generic's HDF5 layout: ts, acc, gyr, mag)
    rec, _, _ = synthetic_marg(2000, 100.0, seed=1)
    with h5py.File(tmp_path / "log.h5", "w") as f:
        f["ts"], f["acc"], f["gyr"], f["mag"] = rec.t_s, rec.acc_mps2, rec.gyr_rads, rec.mag_uT
    assert main(["filters", "run", "--log", str(tmp_path / "log.h5"), "--filter", "GRD",
                 "--out", str(tmp_path / "g.h5")]) == 0
    with h5py.File(tmp_path / "g.h5") as f:
        np.testing.assert_allclose(f["GRD/quat_wxyz"][()], run_filter("GRD", rec).quat_wxyz, atol=1e-9)
    assert main(["filters", "run", "--out", str(tmp_path / "x.h5")]) == 2
    assert main(["filters", "run", "--db", str(db), "--filter", "XYZ", "--out", str(tmp_path / "x.h5")]) == 2
