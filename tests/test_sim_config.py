"""SimConfig: non-finite and absurd values, impossible scenario plans, one-line errors naming the file."""

from __future__ import annotations

import pytest

from margnet.cli import main
from margnet.core.config import from_dict, load_config
from margnet.core.errors import ConfigError
from margnet.sim.simulate import SimConfig, check_plan, plan


@pytest.mark.parametrize("toml, msg", [
    ("total_duration_s = inf\n", "config.total_duration_s: must be a finite number, got inf"),
    ("total_duration_s = -inf\n", "config.total_duration_s: must be a finite number, got -inf"),
    ("total_duration_s = nan\n", "config.total_duration_s: must be a finite number, got nan"),
    ("total_duration_s = 1e300\n", "config.total_duration_s: 1e+300 is out of range"),
    ("total_duration_s = 1e9\n", "config.total_duration_s 1e+09 s is out of range (at most 100000 s = 27.8 h)"),
    ("total_duration_s = 90000.0\nrate_hz = 5000.0\n", "config.total_duration_s 90000 s at rate_hz 5000 is 4.5e+08 "
                                                       "samples (at most 1e+08)"),
    ("duration_range_s = [20.0, 1e6]\n", "config.duration_range_s: high 1e+06 s is out of range"),
    ("min_scenarios = 0\n", "config.min_scenarios must be >= 1, got 0"),
    ("min_scenarios = 1000000\n", "config.min_scenarios 1000000 is out of range (at most 10000)"),
    ("rate_hz = 1e7\n", "config.rate_hz 1e+07 is out of range (at most 100000 Hz)"),
    ("rate_hz = 10.0\n", "config.rate_hz 10.0 is below maneuvers.fit_knot_hz"),
    ("[sensors]\ngyr_noise_dps_rthz = inf\n", "config.sensors.gyr_noise_dps_rthz: must be a finite number, got inf"),
    ("[magnetic]\ntotal_uT = 1e20\n", "config.magnetic.total_uT: 1e+20 is out of range"),
])
def test_simulate_config_errors_name_file_and_key(tmp_path, capsys, toml, msg):
    cfg = tmp_path / "sim.toml"
    cfg.write_text(toml)
    with pytest.raises(ConfigError) as e:
        load_config(SimConfig, cfg)
    assert str(e.value).startswith(f"{cfg}: ") and msg in str(e.value)
    out = tmp_path / "db.h5"
    assert main(["simulate", "--config", str(cfg), "--out", str(out), "--quiet", "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: {e.value}" and "Traceback" not in err
    assert not out.exists()


def test_impossible_plan_is_found_when_the_scale_is_final():
    # min_scenarios = 20 fits the paper preset (2500 s) but not the quick one (300 s of 20-24 s)
    cfg = from_dict(SimConfig, {"min_scenarios": 20})
    with pytest.raises(ConfigError, match=r"min_scenarios 20, duration_range_s \(20, 24\) and total_duration_s 300: "
                                          r"impossible scenario plan \(20 scenarios"):
        cfg.resolved()
    assert len(plan(from_dict(SimConfig, {"min_scenarios": 20, "scale": "paper"}), 0)) >= 20
    assert check_plan(300.0, 20.0, 24.0, 1) == 14
