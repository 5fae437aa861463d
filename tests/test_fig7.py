"""Fig. 7: rough estimate on original vs bench-replayed sensor data (cropped BROAD trial)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from _real_synth import crop_broad
from margnet.cli import main
from margnet.io.broad import read_broad
from margnet.paper.fig7 import Fig7Config, _on_grid, replay
from margnet.sim.sensors import SensorConfig
from margnet.trajectories.rough import compare_positions, highpass2

T10 = "10_undisturbed_slow_translation_A"


@pytest.fixture(scope="module")
def trial_dir(tmp_path_factory, broad_dir):
    d = tmp_path_factory.mktemp("fig7")
    crop_broad(broad_dir / f"{T10}.mat", d / f"{T10}.hdf5", pre_s=5.0, dur_s=40.0)
    return d


def test_replay_with_ideal_sensors_reproduces_the_z_chain(trial_dir):
    tr = read_broad(trial_dir / f"{T10}.hdf5")
    base = Fig7Config()
    r = {}
    for ideal in (True, False):
        cfg = dataclasses.replace(base, sim=dataclasses.replace(base.sim, sensors=SensorConfig(ideal=ideal)))
        b, marg, c, meta = replay(tr.marg, cfg, "t10")
        assert marg.rate_hz == 1000.0 and meta["disturbed"] is False and b.meta["z_mode"] == "highpass"
        assert c.meta["z_mode"] == "highpass"  # the simulated barometer is ignored, like the original's absence
        pc = _on_grid(b.t_s, c.t_s, c.pos_m)
        r[ideal] = compare_positions(pc, b.pos_m)["r"]
        if ideal:
            # exact sensors: the replay's vertical specific force is the trajectory's, so its rough Z is the
            # 0.03 Hz double high-pass of the rough Z it was built from
            assert compare_positions(pc, highpass2(b.pos_m, b.rate_hz, 0.03))["r"]["Z"] > 0.98
    # the sensor model's errors are what separates c from b
    assert r[True]["A"] > 0.9 and r[True]["A"] > r[False]["A"]


def test_fig7_cli(trial_dir, tmp_path, capsys):
    out = tmp_path / "figs"
    js = tmp_path / "f.json"
    assert main(["rough", "fig7", "--data", str(trial_dir), "--out", str(out), "--trials", "10", "--json",
                 str(js)]) == 0
    assert "paper: r 0.894" in capsys.readouterr().out
    doc = json.loads(js.read_text())
    m = doc["trials"][T10]
    assert set(m["r"]) == {"X", "Y", "Z", "A"} and all(-1 <= v <= 1 for v in m["r"].values())
    assert m["n"] == read_broad(trial_dir / f"{T10}.hdf5").marg.n
    assert doc["overall"]["n"] == m["n"] and doc["overall"]["r"] == pytest.approx(m["r"])
    assert np.all(np.array(list(m["spectrum_r"].values())) > 0.9)
    for f in doc["figures"].values():
        assert (tmp_path / "figs" / f.split("/")[-1]).stat().st_size > 20_000
    assert main(["rough", "fig7", "--data", str(trial_dir), "--out", str(out), "--trials", "77"]) == 2
    assert "no BROAD trial '77'" in capsys.readouterr().err
