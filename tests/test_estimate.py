"""`margnet estimate`: the model's own dataset channels on a log, integration windows, outputs, bad logs."""

from __future__ import annotations

import csv
import json

import h5py
import numpy as np
import pytest

from _real_synth import marg_from_truth, truth
from margnet.cli import main
from margnet.core.errors import DataError
from margnet.dataset import Dataset, DatasetConfig, build_dataset
from margnet.io.database import write_database
from margnet.metrics.trajectory import read_tum
from margnet.nn import Estimator
from margnet.real.estimate import EstimateConfig, detect_rest, integrate_windows, read_states
from test_dataset import EARTH_UT, analytic_scenario


def write_log(path, marg, mag=True, gyr_scale=1.0, t=None):
    """The `margnet estimate` contract: HDF5 with ts (s), acc (m/s^2), gyr (rad/s), optional mag (uT)."""
    with h5py.File(path, "w") as f:
        f["ts"] = marg.t_s if t is None else t
        f["acc"] = marg.acc_mps2
        f["gyr"] = marg.gyr_rads * gyr_scale
        if mag:
            f["mag"] = marg.mag_uT
    return path


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A tiny simulated-style database -> dataset (100 Hz, block mean, filters) -> two tiny models."""
    d = tmp_path_factory.mktemp("est")
    rng = np.random.default_rng(3)
    scns = [analytic_scenario(f"{i:03d}_test", s, rng) for i, s in enumerate([4.0, 3.0, 3.0, 2.5, 3.5])]
    db = d / "db.h5"
    write_database(db, scns, config={"test": True}, seed=1, earth_field_uT=EARTH_UT)
    ds = d / "ds.h5"
    build_dataset(db, ds, DatasetConfig(filters=["GRD"]), seed=0)
    out = {"dir": d, "ds": ds, "scn": scns}
    for key, spec in (("mag", "AccGyrMagGRDaIMUf"), ("imu", "AccGyrIMUf")):
        m = d / f"{key}.safetensors"
        assert main(["train", str(ds), "--arch", "cfnn1", "--hidden", "3", "--inputs", spec, "--max-epochs", "2",
                     "--out", str(m), "--quiet"]) == 0
        out[key] = m
    return out


def test_estimate_uses_the_dataset_channels(models, tmp_path):
    # the log of a scenario gives the model exactly the inputs the dataset gave it: same outputs
    sc = models["scn"][0]
    log = write_log(tmp_path / "log.h5", sc.marg)
    out = tmp_path / "out"
    assert main(["estimate", str(log), "--model", str(models["mag"]), "--out", str(out), "--reset", "none",
                 "--json", str(tmp_path / "s.json")]) == 0
    ds = Dataset.open(models["ds"])
    est = Estimator.load(models["mag"])
    X, _, seg = ds.arrays(est.spec, [sc.name])
    want = est.predict(X, seg)
    with h5py.File(out / "estimate.h5") as f:
        got = f["acc_mps2"][()]
        t = f["t_s"][()]
        pos, vel = f["pos_m"][()], f["vel_mps"][()]
        meta = json.loads(f.attrs["meta"])
    # equal up to the log's rate, 1 / median(dt) = 1000 Hz to ~1e-13, which the filters' dt inherits
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    np.testing.assert_allclose(t, ds.scenario(sc.name)["t_s"] - ds.scenario(sc.name)["t_s"][0], atol=1e-9)
    assert meta["dataset_config"]["source"] == "model file" and meta["attitude"] == "GRD"
    # reset none: one window from rest at the origin, trapezoidal
    dt = np.diff(t)[:, None]
    np.testing.assert_allclose(vel[1:], np.cumsum(dt * (got[1:] + got[:-1]) / 2, axis=0), atol=1e-12)
    np.testing.assert_allclose(pos[1:], np.cumsum(dt * (vel[1:] + vel[:-1]) / 2, axis=0), atol=1e-12)
    # CSV and TUM carry the same trajectory
    rows = list(csv.DictReader(open(out / "estimate.csv")))
    assert len(rows) == t.size and float(rows[-1]["pos_x_m"]) == pos[-1, 0]
    tt, pp, qq = read_tum(out / "trajectory.tum")
    np.testing.assert_array_equal(pp, pos)
    np.testing.assert_allclose(np.linalg.norm(qq, axis=1), 1.0, atol=1e-12)
    assert (out / "estimate.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "s.json").read_text())["windows"] == 1


def test_imu_only_log_and_missing_magnetometer(models, tmp_path, capsys):
    sc = models["scn"][1]
    log = write_log(tmp_path / "imu.h5", sc.marg, mag=False)
    assert main(["estimate", str(log), "--model", str(models["imu"]), "--out", str(tmp_path / "o"),
                 "--no-plot"]) == 0
    with h5py.File(tmp_path / "o" / "estimate.h5") as f:
        assert json.loads(f.attrs["meta"])["attitude"] == "VQF6"
    assert not (tmp_path / "o" / "estimate.png").exists()
    capsys.readouterr()
    assert main(["estimate", str(log), "--model", str(models["mag"]), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "imu.h5" in err and "missing channel 'mag'" in err


def test_bad_logs_fail_in_one_line(models, tmp_path, capsys):
    sc = models["scn"][0]
    cases = {
        # 8 s of 0.5 rad/s yaw: enough field rotation for the gyro / magnetometer unit check
        "degs.h5": (write_log(tmp_path / "degs.h5", analytic_scenario("x", 8.0, np.random.default_rng(0)).marg,
                              gyr_scale=180 / np.pi), "deg/s given as rad/s"),
        "back.h5": (write_log(tmp_path / "back.h5", sc.marg, t=np.r_[sc.marg.t_s[:100], sc.marg.t_s[100:][::-1]]),
                    "ts"),
        "gap.h5": (write_log(tmp_path / "gap.h5", sc.marg, t=sc.marg.t_s + (np.arange(sc.marg.n) >= 2000) * 0.5),
                   "gap"),
    }
    for name, (log, word) in cases.items():
        assert main(["estimate", str(log), "--model", str(models["mag"]), "--out", str(tmp_path / f"o_{name}")]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and name in err and word in err, err
    assert main(["estimate", str(tmp_path / "degs.h5"), "--model", str(models["mag"]), "--out", str(tmp_path / "x"),
                 "--p0", "1,2"]) == 2
    assert "expected three numbers" in capsys.readouterr().err


def test_integrate_windows_closed_forms():
    t = np.arange(1000) / 100.0
    a = np.tile([0.2, -0.1, 0.05], (1000, 1))
    v, p, w = integrate_windows(t, a, p0=(1.0, 2.0, 3.0), v0=(0.1, 0.0, 0.0))
    np.testing.assert_allclose(p, [1.0, 2.0, 3.0] + np.outer(t, [0.1, 0, 0]) + 0.5 * a * t[:, None] ** 2, atol=1e-12)
    assert (w == 0).all()
    # rest in the middle: velocity zero there, position held, motion restarts from v = 0
    rest = (t >= 4.0) & (t < 6.0)
    v, p, w = integrate_windows(t, a, rest=rest)
    assert np.all(v[rest] == 0) and np.ptp(p[rest], axis=0).max() == 0.0
    k = np.flatnonzero(t >= 6.0)
    tr = t[k] - t[k[0] - 1]
    np.testing.assert_allclose(p[k], p[k[0] - 1] + 0.5 * a[k] * tr[:, None] ** 2, atol=1e-12)
    assert set(np.unique(w)) == {-1, 0, 1}
    # given states restart the windows
    v, p, w = integrate_windows(t, a, starts=[(300, np.zeros(3), np.zeros(3)), (700, np.ones(3), np.zeros(3))])
    np.testing.assert_allclose(p[700], 1.0) and np.testing.assert_allclose(p[300], 0.0)
    np.testing.assert_allclose(p[299], 0.5 * a[0] * t[299] ** 2, atol=1e-12)


def test_rest_detection_and_state_file(tmp_path):
    tr = truth(12.0, 100.0, rest_s=3.0, seed=2)
    m = marg_from_truth(tr, noise=1.0)
    rest = detect_rest(m.acc_mps2, m.gyr_rads, 100.0, EstimateConfig())
    assert rest[:250].all() and not rest[600:].any()
    f = tmp_path / "s.csv"
    f.write_text("t_s,px,py,pz,vx,vy,vz\n0,0,0,0,0,0,0\n5.5,1,2,3,0.1,0,0\n")
    st = read_states(f)
    assert len(st) == 2 and st[1][0] == 5.5 and st[1][1].tolist() == [1.0, 2.0, 3.0]
    f.write_text("t_s,px,py,pz,vx,vy,vz\n1,0,0,0,0,0,0\n0.5,1,2,3,0.1,0,0\n")
    with pytest.raises(DataError, match="s.csv: column 't_s'"):
        read_states(f)
    f.write_text("t,x\n1,2\n")
    with pytest.raises(DataError, match="needs the header"):
        read_states(f)


def test_estimate_with_states_file(models, tmp_path):
    sc = models["scn"][0]
    log = write_log(tmp_path / "log.h5", sc.marg)
    st = tmp_path / "init.csv"
    st.write_text("t_s,px,py,pz,vx,vy,vz\n0.0,0,0,0,0,0,0\n2.0,5,5,5,0,0,0\n")
    assert main(["estimate", str(log), "--model", str(models["mag"]), "--out", str(tmp_path / "o"), "--init",
                 str(st), "--no-plot"]) == 0
    with h5py.File(tmp_path / "o" / "estimate.h5") as f:
        t, p, w = f["t_s"][()], f["pos_m"][()], f["window"][()]
    k = int(np.searchsorted(t, 2.0 - 0.005))
    np.testing.assert_allclose(p[k], 5.0) and np.testing.assert_array_equal(np.unique(w), [0, 1])
