"""Experiment drivers end to end on a tiny simulated-analytic database (least-squares model).

The networks of margnet.nn plug into the same tasks; ``arch="linear"`` (ordinary least
squares, closed form) exercises the whole chain here in seconds: dataset -> tasks ->
sweep cache -> aggregation -> results.json rows next to the paper's numbers.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from _helpers import EARTH_UT, sines_scenario
from margnet.core.config import from_dict
from margnet.core.errors import ConfigError, DataError
from margnet.dataset import Dataset, DatasetConfig, build_dataset, file_sha256
from margnet.io.database import write_database
from margnet.metrics import correlation as metrics
from margnet.metrics.integration import WindowConfig
from margnet.paper import experiments as ex
from margnet.paper import report
from margnet.paper.sweep import SweepOptions

OPTS = SweepOptions(no_dask=True, progress=False)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("exp")
    rng = np.random.default_rng(5)
    write_database(d / "db.h5", [sines_scenario(f"{i:03d}_eval", 8.0, rng) for i in range(10)], config={"test": True},
                   seed=5, earth_field_uT=EARTH_UT)
    build_dataset(d / "db.h5", d / "ds.h5", DatasetConfig(filters=["EKF", "GRD"]), seed=1)
    return d


@pytest.fixture(scope="module")
def ecfg():
    return ex.ExperimentConfig(repeats=2, windows=WindowConfig(horizons_s=(1.0, 2.0, 3.0), n_windows=20),
                               figure_windows=1, figure_window_s=5.0, hidden_step=20)


def test_tables_4_and_6(tiny, ecfg, paper_results):
    ds_path = str(tiny / "ds.h5")
    res = report.Results()
    ex.run_table("table4", ds_path, paper_results, ecfg, tiny / "cache", OPTS, res, arch="linear")
    ex.run_table("table6", ds_path, paper_results, ecfg, tiny / "cache", OPTS, res, arch="linear",
                 t4_model=("linear", 18))
    t4, t6 = res.tables["table4"], res.tables["table6"]
    assert list(t4)[:3] == ["baseline:Acc", "baseline:GRDa", "baseline:EKFa"]  # BASELINES order; no VQF built
    assert len(t4) == 3 + 16 + 4 and len(t6) == 1 + 8 + 2
    # the baselines equal r computed through the other dataset path (arrays of the test split)
    # timings live apart from the rows: one record per task of each sweep, nothing machine-dependent in rows
    assert set(res.timings["tasks"]) == {"table4", "table6"} and len(res.timings["tasks"]["table4"]) == 40
    assert res.timings["tasks"]["table6"]["table4 AccGyrMagGRDe s0"]["cached"] is True
    assert not any("wall" in k or "worker" in k for rows in res.tables.values() for r in rows.values() for k in r)
    ds = Dataset.open(ds_path)
    for b in ("EKFa", "GRDa", "Acc"):
        X, Y, _ = ds.arrays(b, "test")
        assert t4[f"baseline:{b}"]["mean"] == pytest.approx(metrics.r_xyza(Y, X))
        assert t4[f"baseline:{b}"]["paper"] == {ax: paper_results["table4_cfnn1h18"]["baseline"][b][ax]
                                                for ax in "XYZA"}
    row = t4["applicable:AccGyrMag"]
    assert row["n"] == 2 and row["dim"] == 9 and row["paper"]["A"] == 0.83
    assert row["sd"] == {ax: 0.0 for ax in "XYZA"}  # least squares does not depend on the seed
    # Table 6's first row reuses Table 4's task (cache) and carries Table 4's paper value
    assert t6["best_table4:AccGyrMagGRDe"]["mean"] == t4["applicable:AccGyrMagGRDe"]["mean"]
    md = report.r_table_markdown(res.rows_for_markdown("table6"))
    assert md.count("\n") == 2 + 11 and "| AccGyrMagGRDeIMUf (LINEAR) | 16 |" in md


def test_task_identity_follows_dataset_content(tiny, ecfg, tmp_path):
    # the same path rebuilt with another seed (other split) must not hit the old cache entries
    p = tmp_path / "ds.h5"
    build_dataset(tiny / "db.h5", p, DatasetConfig(filters=[]), seed=1)
    a = ex._task(str(p), "Acc", "linear", 0, 0, ecfg, "a")
    (tmp_path / "moved").mkdir()
    copy = tmp_path / "moved" / "copy.h5"
    shutil.copyfile(p, copy)
    build_dataset(tiny / "db.h5", p, DatasetConfig(filters=[]), seed=2)
    b = ex._task(str(p), "Acc", "linear", 0, 0, ecfg, "b")
    assert a.inputs["dataset"] == b.inputs["dataset"] and a.key != b.key
    # a copy of the first file elsewhere is the same task (a copied report folder keeps its cache)
    c = ex._task(str(copy), "Acc", "linear", 0, 0, ecfg, "c")
    assert c.key == a.key and c.inputs["dataset"] == str(copy.resolve())
    assert str(tmp_path) not in json.dumps(c.config) and c.config["dataset_sha256"] == file_sha256(copy)


def test_train_and_score_ols_identity(tiny):
    # for least squares with an intercept, the training r per axis is the multiple correlation sqrt(R^2)
    cfg = {"dataset": str(tiny / "ds.h5"), "spec": "AccGyrMag", "arch": "linear", "hidden": 0, "seed": 0,
           "trainer": "fast", "trainer_config": {}}
    out = ex.train_and_score(cfg)
    X, Y, _ = Dataset.open(tiny / "ds.h5").arrays("AccGyrMag", "train")
    A = np.hstack([X, np.ones((len(X), 1))])
    res = Y - A @ np.linalg.pinv(A) @ Y
    r2 = 1 - (res**2).sum(0) / ((Y - Y.mean(0)) ** 2).sum(0)
    assert [out["r"]["train"][ax] for ax in "XYZ"] == pytest.approx(np.sqrt(r2), abs=1e-9)
    assert out["parameters"] == 10 * 3 and out["stopped"] == "closed form"
    # dropping input columns can only lower a least-squares fit on its own training split
    for skipped in ("AccGyrMag-GX", "AccGyrMag-AZ", "AccGyrMag-MX-MY"):
        fewer = ex.train_and_score(dict(cfg, spec=skipped))["r"]["train"]
        assert all(fewer[ax] <= out["r"]["train"][ax] + 1e-12 for ax in "XYZ")
    with pytest.raises(ConfigError, match="unknown arch"):
        ex.train_and_score(dict(cfg, arch="rnn"))


def test_position_channels_rate_neurons_and_results(tiny, ecfg, paper_results, tmp_path):
    ds_path = str(tiny / "ds.h5")
    res = report.Results(config={"test": 1}, seed=0)
    pos = ex.run_position(ds_path, paper_results, ecfg, tiny / "cache", OPTS, res, arch="linear")
    assert set(res.table7) == {"GRDa", "EKFa", "truth", "LINEAR"}
    assert list(res.table7["LINEAR"]) == ["1s", "2s", "3s"]
    # integrating the true target from the true state: only the scheme and decimation delay remain
    assert max(res.table7["truth"]["3s"]["mean"]) < 0.2
    assert res.table7["LINEAR"]["3s"]["sd"] == [0.0, 0.0, 0.0]
    ds = Dataset.open(ds_path)
    assert {w[0] for w in pos["windows"]} <= set(ds.split_names("validation"))
    te = pos["trajectory_errors"]
    assert set(te) == {"GRDa", "EKFa", "truth", "LINEAR"} and te["truth"]["ate_m"] < te["EKFa"]["ate_m"]
    tr = pos["traces"][0]
    assert len(tr["t_s"]) == 101 and set(tr["estimates"]) == {"LINEAR", "GRDa", "EKFa"}
    assert tr["estimates"]["LINEAR"]["pos"][0] == pytest.approx(tr["truth"]["pos"][0])  # starts at the true state

    chans = ex.run_channels(ds_path, ecfg, tiny / "cache", OPTS, res, arch="linear")
    assert chans["channels"][0] == "all" and len(chans["channels"]) == 17
    rows = res.tables["channels_LINEAR15"]
    assert [rows[c]["mean"]["A"] for c in chans["channels"]] == chans["nets"]["LINEAR15"]["A"]
    assert rows["MX"]["spec"] == "AccGyrMagGRDeIMUf-MX" and rows["MX"]["dim"] == 15

    rate = ex.run_rate(str(tiny / "db.h5"), ds_path, ecfg, tiny / "cache", OPTS, res, divisors=(20, 10),
                       arch="linear")
    assert rate["rates_hz"] == [50.0, 100.0]
    built = sorted((tiny / "cache" / "rate_datasets").glob("*.h5"))
    assert [p.name[:5] for p in built] == ["d020-"]  # the main dataset serves 100 Hz
    assert Dataset.open(built[0]).rate_hz == 50.0
    stamp = built[0].with_name(built[0].name + ".sha256")
    assert stamp.read_text().strip() == file_sha256(built[0])
    # a truncated cache file (killed copy, full disk) is rebuilt, not read: the same bytes and results again
    good = built[0].read_bytes()
    built[0].write_bytes(good[: len(good) // 3])
    again = report.Results()
    assert ex.run_rate(str(tiny / "db.h5"), ds_path, ecfg, tiny / "cache", OPTS, again, divisors=(20, 10),
                       arch="linear") == rate
    assert built[0].read_bytes() == good and again.tables["rate"] == res.tables["rate"]
    stamp.unlink()  # a file without its stamp is not trusted either
    calls = []
    ex.run_rate(str(tiny / "db.h5"), ds_path, ecfg, tiny / "cache", OPTS, again, divisors=(20,), arch="linear",
                build=lambda *a: (calls.append(a), ex._build_at_divisor(*a)))
    assert len(calls) == 1 and stamp.exists()
    with pytest.raises(DataError, match="not built from this database"):
        other = tmp_path / "other.h5"
        write_database(other, [sines_scenario("000_x", 2.0, np.random.default_rng(0))], config={}, seed=0,
                       earth_field_uT=EARTH_UT)
        ex.run_rate(str(other), ds_path, ecfg, tiny / "cache", OPTS, res, divisors=(20,), arch="linear")

    curves = ex.run_neurons(ds_path, ecfg, tiny / "cache", OPTS, res, archs=("linear",))
    assert curves["linear"]["hidden"] == [10, 30, 50]
    assert set(curves["linear"]["r"]) == {"train", "validation", "test"}

    p = res.write(tmp_path / "results.json", wall_s=3.0)
    doc = json.loads(p.read_text())
    report.validate_results(doc)
    assert doc["table7"]["EKFa"]["1s"]["paper"] is None  # the paper has 5/10/15 s only
    assert set(doc["tables"]) == {"channels_LINEAR15", "channels_LINEAR25", "rate", "neurons", "selected"}


def test_position_on_dask_matches_in_process(tiny, ecfg, paper_results, tmp_path):
    a, b = report.Results(), report.Results()
    ex.run_position(str(tiny / "ds.h5"), paper_results, ecfg, tmp_path / "c1", OPTS, a, arch="linear")
    ex.run_position(str(tiny / "ds.h5"), paper_results, ecfg, tmp_path / "c2",
                    SweepOptions(n_workers=2, progress=False, dashboard_address=""), b, arch="linear")
    assert a.table7 == b.table7


def test_experiment_config_checks_trainer_keys_and_budget():
    with pytest.raises(ConfigError, match=r"experiment.trainer_config: unknown key 'epochz' \(valid: batch"):
        from_dict(ex.ExperimentConfig, {"trainer_config": {"epochz": 3}}, "experiment")
    with pytest.raises(ConfigError, match="experiment.trainer_config.*epochs"):
        from_dict(ex.ExperimentConfig, {"trainer_config": {"epochs": 0}}, "experiment")
    with pytest.raises(ConfigError, match=r"unknown key 'patience' \(valid: chunk"):  # lm has max_fail
        from_dict(ex.ExperimentConfig, {"trainer": "lm", "trainer_config": {"patience": 3}}, "experiment")
    with pytest.raises(ConfigError, match="must be a finite number"):
        from_dict(ex.ExperimentConfig, {"trainer_config": {"max_time_s": float("inf")}}, "experiment")
    for bad, msg in [({"seed": -1}, "experiment.seed must be >= 0"), ({"rate_divisors": [0]}, "rate_divisors"),
                     ({"channel_hidden": []}, "channel_hidden"), ({"position_hidden": 0}, "position_hidden")]:
        with pytest.raises(ConfigError, match=msg):
            from_dict(ex.ExperimentConfig, bad, "experiment")
    b = ex.training_budget(ex.ExperimentConfig(trainer_config={"epochs": 60, "patience": 10}))
    assert b == {"trainer": "fast", "epochs": 60, "patience": 10, "max_time_s": None, "deterministic": True}
    assert ex.training_budget(ex.ExperimentConfig())["patience"] == 20  # the fast trainer's default
    assert ex.training_budget(ex.ExperimentConfig(trainer="lm"))["patience"] == 6
    timed = ex.ExperimentConfig(trainer_config={"max_time_s": 15.0})
    assert ex.training_budget(timed)["deterministic"] is False
    assert "not reproducible" in ex.budget_text(timed) and "same networks" in ex.budget_text(ex.ExperimentConfig())


def test_cfnn_task_through_nn_fit(tiny):
    # a real (small, short) CFNN2 trained by margnet.nn's fast trainer inside the sweep task
    cfg = {"dataset": str(tiny / "ds.h5"), "spec": "AccGyrMagGRDeIMUf", "arch": "cfnn2", "hidden": 6, "seed": 3,
           "trainer": "fast", "trainer_config": {"epochs": 15, "batch": 128, "patience": 5}}
    out = ex.train_and_score(cfg)
    # cascade: every layer sees the 16 inputs and all previous layers (IW, LW, b)
    assert out["parameters"] == (16 * 6 + 6) + (16 * 6 + 6 * 6 + 6) + (16 * 3 + 6 * 3 + 6 * 3 + 3)
    assert 1 <= out["epochs"] <= 15 and out["stopped"]
    assert out["r"]["train"]["A"] > 0.5  # it learned something on its own training split
    again = ex.train_and_score(cfg)
    assert again["r"] == out["r"]  # same seed, same network
    assert set(out["timings"]) == {"fit_s", "train_wall_s"} and "wall_s" not in out
    with pytest.raises(ConfigError, match="epochs"):
        ex.train_and_score(dict(cfg, trainer_config={"epochs": 0}))
