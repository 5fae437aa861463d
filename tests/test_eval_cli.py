"""``margnet experiment`` and ``margnet reproduce`` end to end on a tiny database (real CFNN training)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from margnet.cli import main
from margnet.paper import report

TINY_TOML = """
[experiment]
repeats = 1
hidden_step = 20
rate_divisors = [20, 10]
channel_hidden = [5]
figure_windows = 1
figure_window_s = 5.0
position_hidden = 6
rate_hidden = 5
trainer_config = {epochs = 3, batch = 512, patience = 2}

[experiment.windows]
horizons_s = [1.0, 2.0, 3.0]
n_windows = 20
"""


@pytest.fixture(scope="module")
def tiny_db(tmp_path_factory):
    from _helpers import EARTH_UT, sines_scenario
    from margnet.io.database import write_database

    d = tmp_path_factory.mktemp("cli")
    rng = np.random.default_rng(11)
    write_database(d / "db.h5", [sines_scenario(f"{i:03d}_cli", 8.0, rng) for i in range(10)], config={"test": True},
                   seed=11, earth_field_uT=EARTH_UT)
    (d / "tiny.toml").write_text(TINY_TOML)
    return d


@pytest.mark.usefixtures("paper_results")  # the report reads ../shared
def test_reproduce_resumes_and_writes_contract(tiny_db, capsys):
    d = tiny_db
    out = d / "rep"
    args = ["reproduce", "--database", str(d / "db.h5"), "--config", str(d / "tiny.toml"), "--out", str(out),
            "--no-dask", "--experiments", "position"]
    assert main(args) == 0
    first = capsys.readouterr()
    assert "report:" in first.out and "| AccGyrMagGRDeIMUf (CFNN2H6) | 16 |" in first.out
    doc = json.loads((out / "results.json").read_text())
    report.validate_results(doc)
    assert set(doc["tables"]) == {"selected"} and set(doc["table7"]) >= {"GRDa", "EKFa", "truth",
                                                                                    "CFNN2H6"}
    assert doc["timings"]["wall_s"] > 0 and doc["timings"]["stages_s"]["dataset_s"] > 0
    assert doc["extra"]["inputs"]["dataset"] == "dataset.h5"  # relative: the folder can move
    assert doc["extra"]["training_budget"] == {"trainer": "fast", "epochs": 3, "patience": 2, "max_time_s": None,
                                               "deterministic": True}
    task_times = doc["timings"]["tasks"]["position"]["position CFNN2H6 s0"]
    assert task_times["cached"] is False and task_times["train_wall_s"] > 0 and "worker" in task_times
    assert doc["tables"]["selected"]["CFNN2H6"]["paper"] == {"A": 0.878}
    text = (out / "report.md").read_text()
    assert "## Table 7, Figs. 10–13" in text and "![Fig. 10](fig10_error_growth.png)" in text
    assert "Training budget: at most 3 epochs" in text and "no wall-clock limit" in text
    assert doc["extra"]["position"]["traces_file"] == "traces.json" and "traces" not in doc["extra"]["position"]
    traces = json.loads((out / "traces.json").read_text())
    assert len(traces) == 1 and traces[0]["t_s"][0] == 0.0 and "CFNN2H6" in traces[0]["estimates"]
    for png in ("fig10_error_growth.png", "fig11_trajectory.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    # a second run finds the dataset up to date and every task cached: same numbers
    assert main(args) == 0
    second = capsys.readouterr()
    assert "dataset: " in second.err and "up to date" in second.err and "1 cached, 0 to run" in second.err
    doc2 = json.loads((out / "results.json").read_text())
    assert report.comparable(doc2) == report.comparable(doc)  # resumed = clean, apart from the timings
    assert doc2["timings"]["tasks"]["position"]["position CFNN2H6 s0"]["cached"] is True


@pytest.mark.usefixtures("paper_results")
def test_reproduce_copied_folder_and_damaged_stage(tiny_db, capsys):
    d = tiny_db
    out = d / "rep"
    args = ["--database", str(d / "db.h5"), "--config", str(d / "tiny.toml"), "--no-dask", "--experiments", "position"]
    if not (out / "results.json").exists():
        assert main(["reproduce", *args, "--out", str(out)]) == 0
    first = json.loads((out / "results.json").read_text())
    stamps = json.loads((out / "stages.json").read_text())
    assert set(stamps["dataset"]) == {"config", "sha256"}
    # a copied folder keeps its whole cache: dataset up to date, every task cached, the same results
    moved = d / "moved" / "rep"
    shutil.copytree(out, moved)
    capsys.readouterr()
    assert main(["reproduce", *args, "--out", str(moved)]) == 0
    err = capsys.readouterr().err
    assert "up to date" in err and "1 cached, 0 to run" in err
    assert report.comparable(json.loads((moved / "results.json").read_text())) == report.comparable(first)
    # a truncated dataset is rebuilt (its SHA-256 no longer matches stages.json), then the tasks hit the cache
    ds = moved / "dataset.h5"
    good = ds.read_bytes()
    ds.write_bytes(good[: len(good) // 2])
    assert main(["reproduce", *args, "--out", str(moved)]) == 0
    err = capsys.readouterr().err
    assert "damaged" in err and "rebuilding" in err and "1 cached, 0 to run" in err
    assert ds.read_bytes() == good
    assert report.comparable(json.loads((moved / "results.json").read_text())) == report.comparable(first)
    (moved / "stages.json").write_text("{not json")  # a damaged stamp file: stages checked and rebuilt
    assert main(["reproduce", *args, "--out", str(moved)]) == 0
    assert report.comparable(json.loads((moved / "results.json").read_text())) == report.comparable(first)


@pytest.mark.parametrize("toml, msg", [
    ("[sim]\ntotal_duration_s = inf\n", "reproduce.sim.total_duration_s: must be a finite number, got inf"),
    ("[sim]\ntotal_duration_s = 1e300\n", "reproduce.sim.total_duration_s: 1e+300 is out of range"),
    ("[sim]\ntotal_duration_s = 1e9\n", "reproduce.sim.total_duration_s 1e+09 s is out of range"),
    ("[sim]\nmin_scenarios = 0\n", "reproduce.sim.min_scenarios must be >= 1, got 0"),
    ("[sim]\nmin_scenarios = 500\n", "reproduce.sim: min_scenarios 500, duration_range_s (20, 40) and "
                                      "total_duration_s 900: impossible scenario plan"),
    ("[sim]\nrate_hz = 1.0\n", "reproduce.sim.rate_hz 1.0 is below maneuvers.fit_knot_hz"),
    ("[sim]\nrate_hz = nan\n", "reproduce.sim.rate_hz: must be a finite number, got nan"),
    ("[dataset]\nrate_hz = 333.0\n", "reproduce.dataset: rate 333 Hz is not 1000 Hz divided by an integer"),
    ('{"dataset": {"rate_hz": null, "decimation": 3}}', "reproduce.experiment.windows.horizons_s: 5 s is not a "
                                                        "whole number of samples at the dataset's rate 333.333 Hz"),
    ("[experiment]\ntrainer_config = {epochz = 3}\n", "reproduce.experiment.trainer_config: unknown key 'epochz'"),
    ("[experiment]\ntrainer_config = {max_time_s = inf}\n", "trainer_config.max_time_s: must be a finite number"),
    ("seed = -1\n", "reproduce.seed must be >= 0"),
])
def test_reproduce_config_errors_name_key_and_file(tmp_path, capsys, toml, msg):
    cfg = tmp_path / ("bad.json" if toml.startswith("{") else "bad.toml")
    cfg.write_text(toml)
    out = tmp_path / "out"
    assert main(["reproduce", "--config", str(cfg), "--out", str(out), "--no-dask"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {cfg}: ") and msg in err and len(err.splitlines()) == 1, err
    assert not (out / "database.h5").exists() and not (out / "cache").exists()  # stopped before any stage


@pytest.mark.usefixtures("paper_results")  # the report reads ../shared
def test_experiment_command_and_errors(tiny_db, capsys):
    d = tiny_db
    ds = d / "rep" / "dataset.h5"
    if not ds.exists():  # the reproduce test builds it; build it here when run alone
        assert main(["reproduce", "--database", str(d / "db.h5"), "--config", str(d / "tiny.toml"), "--out",
                     str(d / "rep"), "--no-dask", "--experiments", "position"]) == 0
    out = d / "exp"
    assert main(["experiment", "rate", str(ds), "--database", str(d / "db.h5"), "--out", str(out), "--no-dask",
                 "--config", str(d / "tiny.toml")]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert [r["divisor"] for r in doc["tables"]["rate"].values()] == [20, 10]
    assert (out / "figA1_rate.png").exists()
    capsys.readouterr()
    assert main(["experiment", "rate", str(ds), "--out", str(out), "--no-dask"]) == 2
    assert "give --database" in capsys.readouterr().err
    assert main(["experiment", "table4", str(ds), "--out", str(out), "--trainer-config", "{bad"]) == 2
    assert "--trainer-config: not valid JSON" in capsys.readouterr().err
    # a bad trainer key: one error before the sweep (not one traceback per task from the workers)
    bad = d / "exp_bad"
    assert main(["experiment", "table4", str(ds), "--out", str(bad), "--trainer-config", '{"epochz": 3}']) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --trainer-config: unknown key 'epochz' (valid: batch") and len(err.splitlines()) == 1
    assert not (bad / "cache").exists()
    assert main(["experiment", "table4", str(ds), "--out", str(bad), "--trainer", "lm", "--trainer-config",
                 '{"patience": 3}']) == 2
    assert "--trainer-config: unknown key 'patience'" in capsys.readouterr().err
    (d / "badexp.toml").write_text("[experiment]\ntrainer_config = {epochs = 0}\n")
    assert main(["experiment", "table4", str(ds), "--out", str(bad), "--config", str(d / "badexp.toml")]) == 2
    assert capsys.readouterr().err.startswith(f"error: {d / 'badexp.toml'}: experiment.trainer_config")
    assert main(["experiment", "table4", str(d / "missing.h5"), "--out", str(out), "--no-dask"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "missing.h5" in err and "Traceback" not in err
    assert main(["reproduce", "--out", str(out), "--config", str(d / "bad.toml")]) == 2
    assert "cannot read config" in capsys.readouterr().err
