"""``margnet demo``: the main job end to end on a tiny built-in database."""

from __future__ import annotations

import json

import pytest

from margnet.cli import main
from margnet.core.errors import ConfigError
from margnet.paper.demo import DemoConfig


def test_demo_writes_report_rows_and_figures(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--duration", "200", "--workers", "1", "--seed", "1",
               "--seeds", "1", "--epochs", "3"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert cap.out.strip().splitlines()[-1] == f"report {out}/report.md"
    doc = json.loads((out / "results.json").read_text())
    ev = doc["evaluation"]
    assert ev["split"] == "test" and ev["windows"] > 0
    assert {"EKFa", "GRDa", "VQFa", "EKFa+bias", "GRDa+bias", "VQFa+bias"} <= set(ev["baselines"])
    assert set(ev["model"]["pos_err_m"]) == {"5", "10", "15"}
    assert set(doc["timings"]) >= {"simulate_s", "train_s", "total_s"}  # wall times only under "timings"
    for f in ("report.md", "model.safetensors", "trajectory.png", "error_growth.png"):
        assert (out / f).stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "GRDa+bias" in report and "trajectory.png" in report
    assert rc == 0 and main(["info", str(out / "model.safetensors")]) == 0
    assert "estimator hybrid" in capsys.readouterr().out


def test_demo_config_is_checked():
    with pytest.raises(ConfigError, match="duration_s"):
        DemoConfig(duration_s=float("inf"))
    with pytest.raises(ConfigError, match="scenario_s"):
        DemoConfig(scenario_s=(5.0, 10.0))
