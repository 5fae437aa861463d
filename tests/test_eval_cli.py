"""``margnet experiment`` and ``margnet reproduce`` end to end on a tiny database (real CFNN training)."""

from __future__ import annotations

import json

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
    assert doc["wall_s"] > 0 and doc["extra"]["timings_s"]["dataset_s"] > 0
    assert doc["tables"]["selected"]["CFNN2H6"]["paper"] == {"A": 0.878}
    text = (out / "report.md").read_text()
    assert "## Table 7, Figs. 10–13" in text and "![Fig. 10](fig10_error_growth.png)" in text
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
    assert doc2["tables"] == doc["tables"] and doc2["table7"] == doc["table7"]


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
    assert main(["experiment", "table4", str(d / "missing.h5"), "--out", str(out), "--no-dask"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "missing.h5" in err and "Traceback" not in err
    assert main(["reproduce", "--out", str(out), "--config", str(d / "bad.toml")]) == 2
    assert "cannot read config" in capsys.readouterr().err
