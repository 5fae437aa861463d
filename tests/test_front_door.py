"""The front door: ``import margnet`` (lazy, light), the README's Python examples, and the contract of
``margnet.run_filter``, ``margnet.train`` / ``fit`` on channel tables and ``margnet.Estimator.estimate``."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

import margnet
from margnet.cli import main
from margnet.core.errors import ConfigError, DataError
from margnet.core.records import ChannelTable, EstimateRecord
from margnet.filters import run_filter as run_filter_record
from margnet.filters.synth import synthetic_marg

README = Path(__file__).resolve().parents[1] / "README.md"
SPEC = "AccGyrMagGRDaIMUf"


def readme_python_blocks() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", README.read_text(), re.S | re.M)


def test_readme_has_python_examples():
    blocks = readme_python_blocks()
    assert len(blocks) >= 3
    text = "\n".join(blocks)
    for call in ("margnet.run_filter(", "margnet.train(", "margnet.Estimator.load(", ".estimate("):
        assert call in text


@pytest.mark.parametrize("i", range(len(readme_python_blocks())))
def test_readme_python_example_runs(i, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the examples write their files into the current folder
    code = readme_python_blocks()[i]
    exec(compile(code, f"README.md python block {i + 1}", "exec"), {"__name__": f"readme_{i}"})
    assert capsys.readouterr().out.strip()  # every example prints its result


def test_import_margnet_is_light():
    code = ("import sys, margnet\n"
            "heavy = ('torch', 'dask', 'distributed', 'matplotlib')\n"
            "assert not [m for m in heavy if m in sys.modules], [m for m in heavy if m in sys.modules]\n"
            "for name in margnet.__all__:\n"
            "    getattr(margnet, name)\n"
            "print(sorted(m for m in heavy if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    # even resolving every front-door name loads no trainer, no cluster and no plotting
    assert out.strip() == "[]"


def test_front_door_names():
    assert margnet.__version__
    assert margnet.run_filter is margnet.filters.run_filter_arrays
    assert issubclass(margnet.Estimator, margnet.nn.Estimator) and hasattr(margnet.Estimator, "estimate")
    assert margnet.fit is margnet.nn.fit and margnet.train is margnet.nn.train
    assert margnet.MargRecord is margnet.core.records.MargRecord
    assert set(margnet.__all__) <= set(dir(margnet))
    with pytest.raises(AttributeError):
        margnet.no_such_name  # noqa: B018
    import margnet.io as mio

    for name in mio.__all__:
        assert callable(getattr(mio, name)), name
    assert mio.read_log.__module__ == "margnet.io.logs"


# --- run_filter on arrays --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def marg():
    return synthetic_marg(1500, rate_hz=100.0, seed=4, quiet_start_s=1.0)


@pytest.mark.parametrize("name", ["EKF", "GRD", "VQF"])
def test_run_filter_arrays_is_run_filter(name, marg):
    rec, q_true, _ = marg
    q = margnet.run_filter(name, gyr=rec.gyr_rads, acc=rec.acc_mps2, mag=rec.mag_uT, rate_hz=rec.rate_hz)
    assert q.shape == (rec.n, 4) and q.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    np.testing.assert_array_equal(q, run_filter_record(name, rec).quat_wxyz)
    # lists in, 6-axis without mag
    q6 = margnet.run_filter(name, gyr=rec.gyr_rads.tolist(), acc=rec.acc_mps2.tolist(), rate_hz=100)
    np.testing.assert_array_equal(q6, run_filter_record(name + "6", rec).quat_wxyz)
    # the 9-axis attitude is right: angle to the truth after the start-up
    err = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(q * q_true, axis=1)), 0, 1)))
    assert np.median(err[300:]) < 5.0


def test_run_filter_arrays_gains_and_errors(marg):
    rec = marg[0]
    kw = dict(gyr=rec.gyr_rads, acc=rec.acc_mps2, mag=rec.mag_uT, rate_hz=100.0)
    from margnet.filters import EKFConfig, GRDConfig

    np.testing.assert_array_equal(margnet.run_filter("GRD", beta=0.3, **kw),
                                  run_filter_record("GRD", rec, GRDConfig(beta=0.3)).quat_wxyz)
    np.testing.assert_array_equal(margnet.run_filter("EKF", acc_noise=0.05, **kw),
                                  run_filter_record("EKF", rec, EKFConfig(acc_noise=0.05)).quat_wxyz)
    assert not np.array_equal(margnet.run_filter("GRD", beta=0.3, **kw), margnet.run_filter("GRD", **kw))
    for bad, match in ((dict(name="Madgwick"), "unknown filter"), (dict(name="GRD", alpha=1.0), "unknown key 'alpha'"),
                       (dict(name="GRD", beta=-1.0), "beta"), (dict(name="VQF", tau_acc_s="x"), "tau_acc_s"),
                       (dict(name="GRD6"), "6-axis"), (dict(name="EKF", rate_hz=0.0), "rate_hz")):
        args = {**kw, **bad}
        with pytest.raises(ConfigError, match=match):
            margnet.run_filter(args.pop("name"), **args)
    with pytest.raises(DataError):
        margnet.run_filter("GRD", gyr=rec.gyr_rads[:10], acc=rec.acc_mps2, rate_hz=100.0)


# --- training from channel tables, estimating from records ---------------------------------------------


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """60 s of simulated maneuvers -> dataset (GRD) -> a small model trained from Python."""
    from margnet.dataset import build_dataset
    from margnet.sim.simulate import SimConfig, run_simulation

    d = tmp_path_factory.mktemp("front")
    run_simulation(SimConfig(total_duration_s=60, duration_range_s=(6, 8), min_scenarios=8), seed=3,
                   out=d / "db.h5", workers=1)
    build_dataset(d / "db.h5", d / "ds.h5", margnet.DatasetConfig(filters=["GRD"]), seed=0)
    ds = margnet.Dataset.open(d / "ds.h5")
    tables = {s: ds.table(SPEC, s) for s in ("train", "validation", "test")}
    runs = margnet.train_repeats(tables["train"], tables["validation"], test=tables["test"], repeats=2, seed=7,
                                 arch="cfnn1", hidden=4, epochs=8)
    model = d / "model.safetensors"
    runs.model.save(model)
    return {"dir": d, "ds": ds, "tables": tables, "runs": runs, "model": model}


def test_channel_table(trained):
    ds, t = trained["ds"], trained["tables"]["validation"]
    X, Y, seg = ds.arrays(SPEC, "validation")
    assert isinstance(t, ChannelTable)
    np.testing.assert_array_equal(t.X, X)
    np.testing.assert_array_equal(t.Y, Y)
    np.testing.assert_array_equal(t.seg, seg)
    a, b, c = t  # unpacks like the old tuple
    assert a is t.X and b is t.Y and c is t.seg
    assert t.columns == margnet.features.channels.columns(SPEC) and len(t.units) == t.X.shape[1] == 16
    assert t.units[:3] == ["m/s2"] * 3 and t.units[6:9] == ["uT"] * 3 and t.units[-4:] == ["m/s2", "rad/s", "m/s2",
                                                                                            "m/s3"]
    assert t.spec == SPEC and t.rate_hz == ds.rate_hz == 100.0 and t.scenarios == ds.split_names("validation")
    src = t.source
    assert src.path == str(ds.path) and len(src.sha256) == 64 and src.config == ds.config
    assert src.samples == {s: ds.n_samples(s) for s in ("train", "validation", "test")}
    with pytest.raises(DataError):
        ChannelTable(X=X, Y=Y[:-1], seg=seg, columns=t.columns, units=t.units)


def test_fit_records_the_tables_provenance(trained, tmp_path, capsys):
    tables, ds = trained["tables"], trained["ds"]
    cfg = margnet.nn.configure(arch="cfnn1", hidden=3, epochs=2)
    est, _ = margnet.fit(tables["train"], tables["validation"], cfg, seed=0)
    assert est.spec == SPEC and est.columns == tables["train"].columns
    # the same entry as `margnet train` writes, so estimate/validate find the dataset settings
    cli_model = tmp_path / "cli.safetensors"
    assert main(["train", str(ds.path), "--arch", "cfnn1", "--hidden", "3", "--inputs", SPEC, "--max-epochs", "2",
                 "--out", str(cli_model), "--quiet"]) == 0
    capsys.readouterr()
    cli = margnet.nn.Estimator.load(cli_model)
    assert json.loads(json.dumps(est.meta["dataset"])) == cli.meta["dataset"]
    assert est.meta["dataset"]["config"] == ds.config and est.meta["dataset"]["rate_hz"] == 100.0
    from margnet.real.inputs import model_dataset_config

    assert model_dataset_config(est)[1]["source"] == "model file"
    # the old call form still works and stores nothing it was not given
    X, Y, seg = tables["train"]
    old, _ = margnet.fit((X, Y, seg), tables["validation"].arrays(), cfg, seed=0)
    assert old.spec is None and "dataset" not in old.meta
    np.testing.assert_array_equal(old.net.get_flat(), est.net.get_flat())
    with pytest.raises(DataError, match="columns"):
        other = ds.table("AccGyrMagGRDa", "validation")
        margnet.fit(tables["train"], other, cfg)


def test_train_repeats_picks_the_best_validation_run(trained):
    runs = trained["runs"]
    assert runs.seeds == [7, 8] and len(runs.runs) == 2
    best = max(runs.runs, key=lambda r: r.r["validation"]["A"])
    assert runs.best is best and runs.model is best.model
    for run in runs.runs:
        assert set(run.r) == {"train", "validation", "test"} and run.model.meta["metrics"]["r"] == run.r
        assert run.parameters == run.model.n_params and run.flops_per_sample == run.model.flops
        assert 0 < run.epochs <= 8 and run.wall_s > 0 and run.details.history
    vals = [r.r["test"]["A"] for r in runs.runs]
    assert runs.mean["test"]["A"] == pytest.approx(np.mean(vals))
    assert runs.sd["test"]["A"] == pytest.approx(np.std(vals, ddof=1))
    s = runs.summary()
    assert set(s) == {"r", "parameters", "flops_per_sample", "wall_s", "epochs", "stopped", "r_sd", "seeds", "runs"}
    ev = margnet.score(best.model, trained["tables"])
    assert ev["test"] == ev.r["test"] == best.r["test"]


def test_estimate_equals_the_cli(trained, tmp_path, capsys):
    from margnet.io.database import open_database

    db = open_database(trained["dir"] / "db.h5")
    rec = db.load(db.names[1]).marg
    log = tmp_path / "log.h5"
    with h5py.File(log, "w") as f:
        f["ts"], f["acc"], f["gyr"], f["mag"] = rec.t_s, rec.acc_mps2, rec.gyr_rads, rec.mag_uT
    out = tmp_path / "out"
    assert main(["estimate", str(log), "--model", str(trained["model"]), "--out", str(out), "--no-plot"]) == 0
    capsys.readouterr()
    est = margnet.Estimator.load(trained["model"])
    got = est.estimate(margnet.read_log(log), margnet.EstimateConfig(plot=False))
    assert isinstance(got, EstimateRecord)
    with h5py.File(out / "estimate.h5") as f:
        meta = json.loads(f.attrs["meta"])
        for key in ("t_s", "acc_mps2", "vel_mps", "pos_m", "quat_wxyz", "window"):
            np.testing.assert_array_equal(getattr(got, key), f[key][()], err_msg=key)
        np.testing.assert_array_equal(got.rest, f["rest"][()].astype(bool))
    same = {k for k in meta if k not in ("wall_s", "log")}
    mine = json.loads(json.dumps(got.meta))
    assert {k: mine[k] for k in same} == {k: meta[k] for k in same}
    assert meta["dataset_config"]["source"] == "model file"  # a Python-trained model knows its dataset
    # the record straight from memory: the same numbers up to the file's time base
    direct = est.estimate(rec)
    np.testing.assert_allclose(direct.acc_mps2, got.acc_mps2, rtol=0, atol=1e-9)
    # from_model: a trained network as the front-door class
    wrapped = margnet.Estimator.from_model(trained["runs"].model)
    np.testing.assert_allclose(wrapped.estimate(rec).pos_m, direct.pos_m, rtol=0, atol=1e-9)
    # a model that needs a magnetometer on a record without one: one clear error
    from dataclasses import replace

    with pytest.raises(DataError, match="magnetometer"):
        est.estimate(replace(rec, mag_uT=None))
