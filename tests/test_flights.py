"""Datasets from real logs with truth (`margnet dataset from-logs`) and `margnet validate flights`.

Generated logs with a known motion (generic HDF5 + gt_* datasets, a CSV with a mapping file) and,
where ../shared is present, three of the real quadrotor flights with GNSS truth.
"""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from _real_synth import marg_from_truth, truth
from margnet.cli import main
from margnet.core.frames import quat_to_euler
from margnet.core.stats import r_xyza
from margnet.dataset import Dataset
from margnet.features import channels as ch
from margnet.io.truth import read_log_truth
from margnet.real.flights import FlightsConfig, discover, flight_channels, read_source
from margnet.real.flightset import FlightsetConfig, build_flight_dataset
from margnet.real.gnss import GnssConfig, band_limit

OFFSET = 0.23  # truth clock = IMU clock + OFFSET


def _write_log(path, seed, *, mag=True, own_clock=True, gt_acc=False, seconds=40.0):
    """A 200-Hz IMU log of a known motion; truth at 10 Hz on its own clock, or in the IMU's rows."""
    tr = truth(seconds, 200.0, rest_s=1.0, seed=seed)
    m = marg_from_truth(tr, noise=0.5, seed=seed + 10)
    with h5py.File(path, "w") as f:
        f["ts"] = m.t_s
        f["acc"] = m.acc_mps2
        f["gyr"] = m.gyr_rads
        if mag:
            f["mag"] = m.mag_uT
        if own_clock:
            k = np.arange(0, tr["t_s"].size, 20)  # 10 Hz, stamped on the truth's clock
            f["gt_ts"] = tr["t_s"][k] + OFFSET
            f["gt_p"] = tr["pos_m"][k]
            f["gt_q"] = tr["quat_wxyz"][k]
        else:
            f["gt_p"] = tr["pos_m"]
            f["gt_q"] = tr["quat_wxyz"]
            f["gt_v"] = tr["vel_mps"]
            if gt_acc:
                f["gt_acc"] = tr["acc_mps2"]
    return tr


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    truths = {f"log{i}": _write_log(d / f"log{i}.h5", i, mag=False) for i in range(4)}
    return d, truths


def test_log_truth_offset_and_target(logs):
    d, truths = logs
    src = discover([d / "log1.h5"])[0]
    cfg = FlightsConfig(gnss=GnssConfig(cutoff_hz=2.0, margin_s=1.0))
    marg, ft = read_source(src, cfg)
    assert marg.mag_uT is None
    assert ft.offset_s == pytest.approx(OFFSET, abs=0.01) and ft.offset_r > 0.97
    arrs, info = flight_channels(marg, ft, cfg.dataset, where="log1")
    assert info["rate_hz"] == 100.0 and info["resample"]["factor"] == 2
    v = arrs["valid"]
    # valid: inside the truth's span (IMU time 0 .. 40 s once aligned) less the 1-s margins
    assert 0.98 <= arrs["t_s"][v][0] <= 1.05 and 38.8 <= arrs["t_s"][v][-1] <= 39.0
    tr = truths["log1"]
    want = np.column_stack([np.interp(arrs["t_s"], tr["t_s"], tr["acc_mps2"][:, j]) for j in range(3)])
    r = r_xyza(want[v], arrs["target"][v])
    assert min(r.values()) > 0.98
    # 6-axis channels only (no magnetometer), their heading the truth's at the first valid sample
    assert {"EKF6a", "GRD6q", "VQF6e"} <= set(arrs) and "EKFa" not in arrs
    k0 = info["heading_index"]
    assert arrs["VQF6e"][k0, 2] == pytest.approx(arrs["ANGe"][k0, 2], abs=1e-9)
    err = np.degrees(np.abs(np.angle(np.exp(1j * (arrs["VQF6e"][v, 2] - arrs["ANGe"][v, 2])))))
    assert np.median(err) < 3.0
    assert r_xyza(want[v], arrs["VQF6a"][v])["A"] > 0.9


def test_logged_acceleration_in_the_imu_rows(tmp_path):
    tr = _write_log(tmp_path / "a.h5", 5, own_clock=False, gt_acc=True, seconds=20.0)
    lt = read_log_truth(tmp_path / "a.h5", tr["t_s"])
    assert lt.same_clock and lt.acc_mps2 is not None
    marg, ft = read_source(discover([tmp_path / "a.h5"])[0])
    assert ft.cutoff_hz is None and ft.offset_s == pytest.approx(0.0, abs=0.006)
    np.testing.assert_allclose(ft.acc_mps2, np.column_stack([np.interp(marg.t_s + ft.offset_s, tr["t_s"],
                                                                       tr["acc_mps2"][:, j]) for j in range(3)]))
    assert ft.valid.mean() > 0.99


def test_from_logs_dataset(logs, tmp_path, capsys):
    d, _ = logs
    out, cfgf = tmp_path / "ds.h5", tmp_path / "cfg.toml"
    cfgf.write_text("[flights]\nmin_segment_s = 2.0\n[flights.gnss]\ncutoff_hz = 2.0\nmargin_s = 1.0\n")
    assert main(["dataset", "from-logs", str(d), "--out", str(out), "--config", str(cfgf), "--seed", "1",
                 "--json", str(tmp_path / "s.json"), "--quiet"]) == 0
    assert "validation: 1 flights" in capsys.readouterr().out
    ds = Dataset.open(out)
    assert ds.rate_hz == 100.0 and len(ds.names) == 4
    assert set(ch.SIX_AXIS) <= set(ds.tokens) and "EKFa" not in ds.tokens and "ANGq" in ds.tokens
    with h5py.File(out) as f:
        fs = json.loads(f.attrs["flight_splits"])
        prov = json.loads(f.attrs["flights"])
        assert json.loads(f.attrs["trial_splits"]) == fs
        assert set(json.loads(f.attrs["columns"])) == set(ch.TOKENS)
        assert f.attrs["decimation"] == 2
    assert sorted(sum(fs.values(), [])) == [f"log{i}" for i in range(4)]
    assert {s: ds.splits[s] for s in fs} == fs  # one scenario per flight, whole flights per split
    p = prov["log0"]
    assert p["offset_s"] == pytest.approx(OFFSET, abs=0.01) and p["offset_r"] > 0.97
    assert p["files"][0]["path"].endswith("log0.h5") and len(p["files"][0]["sha256"]) == 64
    assert p["smoothing"]["cutoff_hz"] == 2.0 and p["samples"] < p["samples_total"] and p["split"]
    sc = ds.scenario("log0")
    assert sc["t_s"][0] >= p["segments"][0][0] - 1e-9 and np.all(np.isfinite(sc["target"]))
    # seeded: the same inputs give the same bytes; named held-out flights
    cfg = FlightsetConfig(gnss=GnssConfig(cutoff_hz=2.0, margin_s=1.0))
    build_flight_dataset([d], tmp_path / "again.h5", cfg, seed=1)
    assert (tmp_path / "again.h5").read_bytes() == out.read_bytes()
    s = build_flight_dataset([d], tmp_path / "named.h5", FlightsetConfig(test_flights=["log2"],
                                                                         validation_flights=["3"]))
    assert s["flights"] == {"train": ["log0", "log1"], "validation": ["log3"], "test": ["log2"]}


def test_mapping_file_csv_with_ned_truth(tmp_path):
    tr = truth(20.0, 100.0, rest_s=1.0, seed=7)
    m = marg_from_truth(tr, noise=0.5, seed=3)
    # a CSV in ms, truth in NED / FRD at 10 Hz in the IMU's rows (other rows empty)
    T = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
    p_ned = tr["pos_m"] @ T.T
    from margnet.core.frames import matrix_to_quat, quat_to_matrix

    q_ned = matrix_to_quat(T @ quat_to_matrix(tr["quat_wxyz"]) @ np.diag([1.0, -1, -1]))
    rows = ["time_ms;ax;ay;az;gx;gy;gz;N;E;D;qw;qx;qy;qz"]
    for k in range(m.t_s.size):
        gt = [*p_ned[k], *q_ned[k]] if k % 10 == 0 else [""] * 7
        rows.append(";".join(str(v) for v in [m.t_s[k] * 1e3, *m.acc_mps2[k], *m.gyr_rads[k], *gt]))
    log = tmp_path / "flight.csv"
    log.write_text("\n".join(rows) + "\n")
    mp = tmp_path / "map.toml"
    mp.write_text('delimiter = ";"\n[time]\ncolumns = ["time_ms"]\nunit = "ms"\n'
                  '[acc]\ncolumns = ["ax", "ay", "az"]\n[gyr]\ncolumns = ["gx", "gy", "gz"]\n[mag]\nignore = true\n'
                  '[truth]\nframe = "ned"\noffset_s = 0.0\n[truth.pos]\ncolumns = ["N", "E", "D"]\n'
                  '[truth.quat]\ncolumns = ["qw", "qx", "qy", "qz"]\n')
    src = discover([log], mp)[0]
    marg, ft = read_source(src, FlightsConfig(gnss=GnssConfig(cutoff_hz=2.0, margin_s=1.0)), mp)
    assert ft.offset_s == 0.0 and ft.meta["offset_from"] == "mapping offset_s"
    v = ft.valid
    np.testing.assert_allclose(ft.pos_m[v], tr["pos_m"][v], atol=0.02)  # back in ENU
    ang = np.abs(quat_to_euler(ft.quat_wxyz[v]) - tr["euler_rad"][v])
    assert np.max(np.minimum(ang, 2 * np.pi - ang)) < 0.01


@pytest.fixture(scope="module")
def model6(logs, tmp_path_factory):
    d, _ = logs
    t = tmp_path_factory.mktemp("m6")
    ds = t / "ds.h5"
    build_flight_dataset([d], ds, FlightsetConfig(gnss=GnssConfig(cutoff_hz=2.0, margin_s=1.0)), seed=0)
    model = t / "m.safetensors"
    assert main(["train", str(ds), "--arch", "cfnn1", "--hidden", "3", "--inputs", "AccGyrVQF6aIMUf",
                 "--max-epochs", "3", "--out", str(model), "--quiet"]) == 0
    return ds, model


def test_validate_flights_contract(logs, model6, tmp_path, capsys):
    d, _ = logs
    ds, model = model6
    cfgf = tmp_path / "v.toml"
    cfgf.write_text("[validate]\nn_windows = 20\n[validate.gnss]\ncutoff_hz = 2.0\nmargin_s = 1.0\n")
    out = tmp_path / "v.json"
    assert main(["validate", "flights", str(d), "--model", str(model), "--config", str(cfgf), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "overall" in text and "VQF6a+bias" in text and "log3" in text
    doc = json.loads(out.read_text())
    assert set(doc["flights"]) == {f"log{i}" for i in range(4)} and doc["baselines"] == ["EKF6a", "GRD6a", "VQF6a"]
    for e in [*doc["flights"].values(), doc["overall"]]:
        assert set(e["baselines"]) == {"EKF6a", "GRD6a", "VQF6a", "EKF6a+bias", "GRD6a+bias", "VQF6a+bias"}
        for row in [e["model"], *e["baselines"].values()]:
            assert set(row["r"]) == {"X", "Y", "Z", "A"} and set(row["pos_err_m"]) == {"5", "10", "15"}
            assert all(len(row["pos_err_m"][h]) == 3 for h in ("5", "10", "15"))
    assert doc["overall"]["windows"] == 80 and doc["overall"]["flights"] == 4
    assert doc["flights"]["log0"]["split"] in ("train", "validation", "test")
    # --unseen keeps the model's test flight(s) only
    with h5py.File(ds) as f:
        test = json.loads(f.attrs["flight_splits"])["test"]
    assert main(["validate", "flights", str(d), "--model", str(model), "--config", str(cfgf), "--unseen",
                 "--json", str(out)]) == 0
    assert sorted(json.loads(out.read_text())["flights"]) == sorted(test)


def test_magnetometer_model_on_imu_only_flights(logs, tmp_path, capsys):
    d, _ = logs
    m9 = tmp_path / "with_mag"
    m9.mkdir()
    for i in range(3):
        _write_log(m9 / f"m{i}.h5", 10 + i, mag=True, seconds=25.0)
    ds = tmp_path / "ds9.h5"
    assert main(["dataset", "from-logs", str(m9), "--out", str(ds), "--quiet"]) == 0
    assert {"EKFa", "VQFa", "VQF6a", "Mag"} <= set(Dataset.open(ds).tokens)
    model = tmp_path / "m9.safetensors"
    assert main(["train", str(ds), "--arch", "cfnn1", "--hidden", "2", "--inputs", "AccGyrMagGRDeIMUf",
                 "--max-epochs", "2", "--out", str(model), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["validate", "flights", str(d), "--model", str(model)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing channel 'mag'" in err[0] and "AccGyrMagGRDeIMUf" in err[0]
    # a log without truth, a folder of nothing
    bare = tmp_path / "bare.h5"
    with h5py.File(bare, "w") as f:
        f["ts"], f["acc"], f["gyr"] = np.arange(10.0), np.zeros((10, 3)), np.zeros((10, 3))
    assert main(["dataset", "from-logs", str(bare), "--out", str(tmp_path / "x.h5")]) == 2
    assert "log has no truth" in capsys.readouterr().err


@pytest.fixture(scope="module")
def quad_flights():
    from conftest import SHARED

    root = SHARED / "data" / "quadrotor" / "horizontal"
    if not root.is_dir():
        pytest.skip(f"quadrotor flights not found at {root} (../shared is absent)")
    return [root / n for n in ("path_02", "path_08", "path_16")]


def test_quadrotor_flights_from_logs_and_validate(quad_flights, tmp_path, capsys):
    out = tmp_path / "quad.h5"
    assert main(["dataset", "from-logs", *map(str, quad_flights), "--out", str(out), "--quiet"]) == 0
    ds = Dataset.open(out)
    assert sorted(ds.names) == ["path_02", "path_08", "path_16"] and ds.rate_hz == 100.0
    assert "Mag" not in ds.tokens and {"VQF6a", "EKF6q", "ANGq"} <= set(ds.tokens)
    with h5py.File(out) as f:
        prov = json.loads(f.attrs["flights"])
        res = json.loads(f.attrs["resample"])
    # the docs/real.md table: clock offsets per recording session, their correlation
    assert prov["path_02"]["offset_s"] == pytest.approx(-0.055, abs=0.005)
    assert prov["path_16"]["offset_s"] == pytest.approx(0.361, abs=0.005)
    assert all(p["offset_r"] > 0.99 for p in prov.values())
    assert prov["path_08"]["prepare"]["interpolated_to_hz"] == 120.0 and res["up"] == 5 and res["down"] == 6
    assert prov["path_02"]["smoothing"]["cutoff_hz"] == 0.5 and "imu_repairs" in prov["path_02"]
    # cropped to the truth's valid span: 2 s margins off the GNSS span
    sc = ds.scenario("path_02")
    assert sc["t_s"][0] > 1.9 and sc["t_s"].size < prov["path_02"]["samples_total"] - 350
    assert r_xyza(sc["target"], band_limit(sc["VQF6a"], 100.0, 0.5))["X"] > 0.9  # in the truth's band
    model = tmp_path / "m.safetensors"
    assert main(["train", str(out), "--arch", "cfnn1", "--hidden", "2", "--inputs", "AccGyrGRD6a", "--max-epochs",
                 "2", "--out", str(model), "--quiet"]) == 0
    js = tmp_path / "v.json"
    assert main(["validate", "flights", str(quad_flights[1].parent), "--model", str(model), "--flights", "2,16",
                 "--windows", "10", "--json", str(js)]) == 0
    doc = json.loads(js.read_text())
    assert set(doc["flights"]) == {"path_02", "path_16"} and doc["band_hz"] == [0.5]
    vq = doc["flights"]["path_02"]["baselines"]["VQF6a"]
    assert vq["r"]["X"] > 0.9 and vq["r"]["X"] >= vq["r_raw"]["X"] - 0.05
    assert doc["overall"]["windows"] == 20
