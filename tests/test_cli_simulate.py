"""``margnet simulate`` / ``margnet database stats``: the contract, determinism, replay, one-line errors."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from margnet.cli import main
from margnet.core.config import from_dict, to_dict
from margnet.io.database import open_database
from margnet.io.trajectory import write_trajectories
from margnet.sim.simulate import SimConfig
from margnet.trajectories.maneuvers import generate

TINY = """
total_duration_s = 8.0
duration_range_s = [4.0, 4.0]
min_scenarios = 2
classes = ["random", "roll"]
[magnetic]
disturbed_share = 1.0
"""


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


def test_contract_quick_scale(tmp_path):
    out, js = tmp_path / "db.h5", tmp_path / "s.json"
    rc = main(["simulate", "--scale", "quick", "--seed", "1", "--out", str(out), "--json", str(js), "--quiet",
               "--workers", "1"])
    assert rc == 0
    s = json.loads(js.read_text())
    assert set(s) == {"scenarios", "duration_s", "samples", "wall_s", "tracking_rms"}
    assert s["duration_s"] == pytest.approx(300.0) and s["samples"] == 300000 and s["scenarios"] >= 8
    assert s["tracking_rms"]["max_pos_m"] < 1e-3 and set(s["tracking_rms"]) >= {"x", "roll", "yaw", "max_ang_rad"}
    with open_database(out) as db:
        assert len(db) == s["scenarios"] and db.attrs["seed"] == 1
        assert all(db.meta(n)["duration_s"] >= 20.0 for n in db.names)  # 15-s evaluation windows fit
        assert {db.kind(n) for n in db.names} == set(SimConfig().classes)
        assert db.attrs["config"]["scale"] == "quick" and db.attrs["config"]["source"] == "maneuvers"
        sc = db.load(db.names[0])
        assert sc.marg.baro_m.shape == (sc.truth.t_s.shape[0],)


def test_same_seed_same_bytes_any_workers(tmp_path, tiny):
    a, b, c = tmp_path / "a.h5", tmp_path / "b.h5", tmp_path / "c.h5"
    assert main(["simulate", "--config", str(tiny), "--seed", "3", "--out", str(a), "--quiet", "--workers", "1"]) == 0
    assert main(["simulate", "--config", str(tiny), "--seed", "3", "--out", str(b), "--quiet", "--workers", "2"]) == 0
    assert main(["simulate", "--config", str(tiny), "--seed", "4", "--out", str(c), "--quiet", "--workers", "1"]) == 0
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    with open_database(a) as db:
        assert db.names == ["000_random", "001_roll"] or db.names == ["000_roll", "001_random"]
        assert all(db.meta(n)["meta"]["disturbed"] for n in db.names)


@pytest.mark.parametrize("toml, flags, msg", [
    ("rate_hz = -5.0\n", [], "rate_hz must be positive"),
    ("", ["--classes", "hover,barrel"], "unknown scenario class 'barrel' (valid: hover, random"),
    ("total_duration_s = 10.0\nduration_range_s = [20.0, 40.0]\n", [], "impossible scenario plan"),
    ("[sensors]\nbogus = 1\n", [], "unknown key 'bogus'"),
    ("[maneuvers]\ndrag_coeff = [0.5, 0.1]\n", [], "drag_coeff"),
])
def test_bad_configs_give_one_line_errors(tmp_path, capsys, toml, flags, msg):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    out = tmp_path / "db.h5"
    rc = main(["simulate", "--config", str(cfg), "--out", str(out), "--quiet", "--workers", "1", *flags])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and msg in err and len(err.splitlines()) == 1 and err.startswith("error:")
    assert not out.exists()


def test_print_config_roundtrip(capsys):
    assert main(["simulate", "--scale", "paper", "--print-config"]) == 0
    text = capsys.readouterr().out
    cfg = from_dict(SimConfig, tomllib.loads(text))
    assert to_dict(cfg) == to_dict(SimConfig(scale="paper").resolved())
    assert cfg.total_duration_s == 2500.0 and cfg.min_scenarios == 25


def test_replay_trajectory_file(tmp_path):
    trajs = [generate("hover", 3.0, 1, name="a"), generate("roll", 5.0, 2, name="b")]
    trajs[1].kind = "real flight"  # a name with a space becomes a safe group name
    src = write_trajectories(tmp_path / "t.h5", trajs, {}, source="test")
    out = tmp_path / "db.h5"
    assert main(["simulate", "--from", str(src), "--out", str(out), "--quiet", "--workers", "1"]) == 0
    with open_database(out) as db:
        assert db.names == ["000_hover", "001_real_flight"]
        sc = db.load("001_real_flight")
        np.testing.assert_allclose(sc.truth.joints, trajs[1].q_d, atol=1e-4)
        assert db.attrs["config"]["source"].startswith("trajectories:")


def test_database_stats_and_figure(tmp_path, tiny, capsys):
    out = tmp_path / "db.h5"
    assert main(["simulate", "--config", str(tiny), "--seed", "1", "--out", str(out), "--quiet", "--workers", "1"]) == 0
    capsys.readouterr()
    png, js = tmp_path / "fig4.png", tmp_path / "stats.json"
    assert main(["database", "stats", str(out), "--figure", str(png), "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert "acc std x,y,z" in text and "real quadcopter (stated)" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    s = json.loads(js.read_text())
    assert s["scenarios"] == 2 and len(s["acc_std_mps2"]) == 3 and s["speed_max_mps"] > 0
    with open_database(out) as db:  # the std is the std of the stored true acceleration
        acc = np.concatenate([db.array(n, "truth/acc_mps2") for n in db.names])
    np.testing.assert_allclose(s["acc_std_mps2"], acc.std(0), atol=1e-3)
    assert main(["database", "stats", str(tmp_path / "missing.h5")]) == 2


def test_quick_plan_has_every_class_at_least_twice():
    """The quick preset is representative: 15 scenarios of >= 20 s, every class twice or more, any seed."""
    from collections import Counter

    from margnet.sim.simulate import plan

    for seed in range(5):
        tasks = plan(SimConfig(scale="quick"), seed)
        assert len(tasks) == 15 and sum(t.duration_s for t in tasks) == pytest.approx(300.0)
        assert min(t.duration_s for t in tasks) >= 20.0
        counts = Counter(t.kind for t in tasks)
        assert set(counts) == set(SimConfig().classes) and min(counts.values()) >= 2
