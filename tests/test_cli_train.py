"""``margnet train / predict / info`` end to end on a tiny database -> dataset."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from _helpers import motion_scenario
from margnet.cli import main
from margnet.core.frames import euler_rates_to_body_rates
from margnet.core.records import Scenario
from margnet.dataset import DatasetConfig, build_dataset
from margnet.io.database import write_database
from margnet.nn import Estimator, architecture, count_parameters

SPEC = "AccGyrMagANGeIMUf"  # 16 channels available without running the filters
EARTH_UT = np.array([0.0, 22.0, -43.0])


def random_scenario(name: str, seconds: float, rng, rate: float = 1000.0) -> Scenario:
    """Sum-of-sines translation and attitude with random amplitudes/frequencies; noisy sensors."""
    t = np.arange(int(round(seconds * rate))) / rate
    f = rng.uniform(0.2, 1.0, size=(2, 3)) * 2 * np.pi
    amp = rng.uniform(0.3, 1.5, size=3)
    ph = rng.uniform(0, 2 * np.pi, size=3)
    pos = amp * np.sin(f[0] * t[:, None] + ph)
    vel = amp * f[0] * np.cos(f[0] * t[:, None] + ph)
    acc = -amp * f[0] ** 2 * np.sin(f[0] * t[:, None] + ph)
    ang_amp = np.array([0.3, 0.3, 1.0]) * rng.uniform(0.3, 1.0, size=3)
    rpy = ang_amp * np.sin(f[1] * t[:, None])
    rpy_dot = ang_amp * f[1] * np.cos(f[1] * t[:, None])
    gyr = euler_rates_to_body_rates(rpy, rpy_dot)
    return motion_scenario(name, t, pos, vel, acc, rpy, gyr, rng, EARTH_UT, rate=rate)


@pytest.fixture(scope="module")
def ds_path(tmp_path_factory):
    rng = np.random.default_rng(11)
    d = tmp_path_factory.mktemp("nn_cli")
    db = d / "db.h5"
    write_database(db, [random_scenario(f"{i:03d}_test", 6.0, rng) for i in range(12)], config={"test": True},
                   seed=11, earth_field_uT=EARTH_UT)
    out = d / "ds.h5"
    build_dataset(db, out, DatasetConfig(filters=[]), seed=2)
    return out


def run(args, capsys):
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_train_info_predict_round_trip(ds_path, tmp_path, capsys):
    model, js = tmp_path / "m.safetensors", tmp_path / "m.json"
    rc, out, err = run(["train", ds_path, "--arch", "cfnn2", "--hidden", "6", "--inputs", SPEC, "--trainer", "fast",
                        "--seed", "3", "--max-epochs", "15", "--out", model, "--json", js, "--quiet"], capsys)
    assert rc == 0, err
    summary = json.loads(js.read_text())
    assert set(summary) == {"r", "parameters", "flops_per_sample", "wall_s", "epochs", "stopped"}
    assert set(summary["r"]) == {"train", "validation", "test"}
    assert all(set(v) == {"X", "Y", "Z", "A"} for v in summary["r"].values())
    assert summary["parameters"] == count_parameters(architecture("cfnn2", 6), 16) == 6 * 17 + 6 * 23 + 3 * 29
    assert 0 < summary["epochs"] <= 15 and summary["wall_s"] > 0
    # the toy motion is learnable: a trained net correlates with the truth on unseen scenarios
    assert summary["r"]["test"]["A"] > 0.5
    assert f"parameters {summary['parameters']}" in out

    rc, out, _ = run(["info", model], capsys)
    assert rc == 0
    lines = out.strip().splitlines()
    assert lines[-1] == f"parameters {summary['parameters']}"
    assert "CFNN2H6" in lines[0] and SPEC in out and "fast seed 3" in out

    pred = tmp_path / "pred.h5"
    rc, out, _ = run(["predict", model, ds_path, "--split", "test", "--out", pred], capsys)
    assert rc == 0
    r_line = next(line for line in out.splitlines() if line.startswith("r test"))
    assert float(r_line.split()[-1]) == pytest.approx(summary["r"]["test"]["A"], abs=1e-4)
    with h5py.File(pred) as f:
        assert f.attrs["format"] == "margnet-predictions/1" and f["pred"].shape == f["target"].shape
        assert f["pred"].shape[1] == 3 and f["seg"].shape == (f["pred"].shape[0],)
    est = Estimator.load(model)
    assert est.meta["metrics"]["r"]["test"] == summary["r"]["test"]
    assert est.meta["dataset"]["path"] == str(ds_path) and len(est.meta["dataset"]["sha256"]) == 64


def test_repeats_report_mean_and_sd(ds_path, tmp_path, capsys):
    js = tmp_path / "rep.json"
    rc, out, err = run(["train", ds_path, "--arch", "cfnn1", "--hidden", "4", "--inputs", SPEC, "--repeats", "2",
                        "--seed", "5", "--max-epochs", "4", "--out", tmp_path / "r.safetensors", "--json", js,
                        "--quiet"], capsys)
    assert rc == 0, err
    s = json.loads(js.read_text())
    assert s["seeds"] == [5, 6] and len(s["runs"]) == 2
    for sp in ("train", "validation", "test"):
        vals = [run_["r"][sp]["A"] for run_ in s["runs"]]
        assert s["r"][sp]["A"] == pytest.approx(np.mean(vals))
        assert s["r_sd"][sp]["A"] == pytest.approx(np.std(vals, ddof=1))
    assert "+-" in out


def test_lm_and_ftdnn_from_the_cli(ds_path, tmp_path, capsys):
    js = tmp_path / "lm.json"
    rc, _, err = run(["train", ds_path, "--arch", "ftdnn", "--hidden", "3", "--inputs", SPEC, "--trainer", "lm",
                      "--max-epochs", "3", "--device", "cpu", "--out", tmp_path / "lm.safetensors", "--json", js,
                      "--quiet"], capsys)
    assert rc == 0, err
    s = json.loads(js.read_text())
    assert s["epochs"] <= 3 and s["parameters"] == 3 * 64 + 3 + 3 * 3 + 3
    rc, out, _ = run(["predict", tmp_path / "lm.safetensors", ds_path, "--split", "validation"], capsys)
    assert rc == 0 and out.startswith("r validation")


def test_user_errors_are_one_line(ds_path, tmp_path, capsys):
    rc, _, err = run(["train", tmp_path / "none.h5", "--out", tmp_path / "x.safetensors"], capsys)
    assert rc == 2 and "not found" in err and len(err.strip().splitlines()) == 1
    rc, _, err = run(["train", ds_path, "--inputs", "AccGRDe", "--out", tmp_path / "x.safetensors"], capsys)
    assert rc == 2 and "lacks channel 'GRDe'" in err
    bad_cfg = tmp_path / "bad.toml"
    bad_cfg.write_text("[fast]\nepoch = 3\n")
    rc, _, err = run(["train", ds_path, "--inputs", SPEC, "--config", bad_cfg, "--out", tmp_path / "x.safetensors"],
                     capsys)
    assert rc == 2 and "unknown key 'epoch'" in err
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a model")
    for cmd in (["info", junk], ["predict", junk, ds_path]):
        rc, _, err = run(cmd, capsys)
        assert rc == 2 and "not a readable safetensors" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.safetensors").exists()
