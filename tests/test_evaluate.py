"""``margnet evaluate``: rows of a model and the filters on the same windows (closed forms, CLI)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from margnet.cli import main
from margnet.metrics.evaluate import EvaluationRows, evaluate_dataset, format_rows, rows_for
from margnet.metrics.integration import WindowConfig

RATE = 100.0


def _scenario(seconds: float, rng) -> dict:
    t = np.arange(int(seconds * RATE)) / RATE
    f = rng.uniform(0.2, 0.8, 3) * 2 * np.pi
    amp = rng.uniform(0.5, 2.0, 3)
    pos = amp * np.sin(f * t[:, None])
    vel = amp * f * np.cos(f * t[:, None])
    acc = -amp * f**2 * np.sin(f * t[:, None])
    return {"t_s": t, "pos_m": pos, "vel_mps": vel, "target": acc}


class FakeDataset:
    """The slice of the Dataset API the evaluation uses: splits, scenarios, arrays, tokens."""

    path = "fake.h5"

    def __init__(self, scen: dict, bias: np.ndarray):
        self._scen = scen
        for sc in scen.values():
            sc["GRDa"] = sc["target"] + bias  # a filter with a constant world-frame bias
            sc["EKFa"] = sc["target"] + 2 * bias
        self.tokens = ["GRDa", "EKFa"]

    def split_names(self, split):
        return list(self._scen)

    def scenario(self, name):
        return self._scen[name]

    def arrays(self, spec, split):
        X = np.concatenate([sc["GRDa"] for sc in self._scen.values()])
        Y = np.concatenate([sc["target"] for sc in self._scen.values()])
        seg = np.concatenate([np.full(len(sc["t_s"]), i) for i, sc in enumerate(self._scen.values())])
        return X, Y, seg


def test_constant_bias_gives_half_b_t_squared():
    rng = np.random.default_rng(0)
    bias = np.array([0.1, -0.04, 0.0])
    ds = FakeDataset({f"s{i}": _scenario(40.0, rng) for i in range(3)}, bias)
    truth_model = lambda X, seg: np.concatenate([sc["target"] for sc in ds._scen.values()])  # noqa: E731
    ev = evaluate_dataset(ds, truth_model, "GRDa", "test", WindowConfig(n_windows=20, seed=1))
    assert isinstance(ev, EvaluationRows) and ev.windows == 20
    assert set(ev.baselines) == {"GRDa", "EKFa"}  # VQFa is absent from this dataset: skipped
    # a constant bias b adds exactly b T^2 / 2 (the trapezoid is exact for constants); the true
    # acceleration itself integrates to within the trapezoid's O(dt^2) floor (a few mm at 15 s)
    for h in (5, 10, 15):
        assert ev.model["pos_err_m"][str(h)] == pytest.approx([0, 0, 0], abs=1e-2)
        assert ev.baselines["GRDa"]["pos_err_m"][str(h)] == pytest.approx(np.abs(bias) * h**2 / 2, abs=1e-2)
        assert ev.baselines["EKFa"]["pos_err_m"][str(h)] == pytest.approx(np.abs(bias) * h**2, abs=1e-2)
    assert ev.model["r"] == pytest.approx({"X": 1, "Y": 1, "Z": 1, "A": 1})
    # r ignores an offset per axis but A (axes concatenated) does not
    assert ev.baselines["GRDa"]["r"]["X"] == pytest.approx(1.0)
    assert ev.baselines["GRDa"]["r"]["A"] < 1.0
    d = ev.to_dict()
    assert set(d) == {"split", "windows", "model", "baselines"}
    assert set(d["model"]) == {"r", "pos_err_m"} and set(d["model"]["pos_err_m"]) == {"5", "10", "15"}
    lines = format_rows(ev)
    assert lines[1].startswith("model") and len(lines) == 4


def test_corrected_baselines_are_added_with_suffix():
    rng = np.random.default_rng(1)
    bias = np.array([0.0, 0.0, 0.2])
    ds = FakeDataset({f"s{i}": _scenario(30.0, rng) for i in range(2)}, bias)
    ev = evaluate_dataset(ds, None, None, "test", WindowConfig(n_windows=10),
                          corrected={"+bias": lambda sc, name, a: a - bias})
    assert ev.model is None
    assert ev.baselines["GRDa+bias"]["pos_err_m"]["10"] == pytest.approx([0, 0, 0], abs=1e-2)
    assert ev.baselines["GRDa"]["pos_err_m"]["10"][2] == pytest.approx(0.2 * 100 / 2, abs=1e-2)


def test_same_windows_for_every_method():
    rng = np.random.default_rng(2)
    scen = {f"s{i}": _scenario(20.0, rng) for i in range(2)}
    a = {n: sc["target"] + 0.1 for n, sc in scen.items()}
    rows, n = rows_for(scen, {"m1": a, "m2": a}, WindowConfig(n_windows=7, seed=3))
    assert n == 7 and rows["m1"] == rows["m2"]


def test_cli_evaluate_json_contract(tmp_path, capsys):
    from margnet.dataset import DatasetConfig, build_dataset
    from margnet.io.database import write_database
    from test_cli_train import EARTH_UT, random_scenario

    rng = np.random.default_rng(5)
    db, ds = tmp_path / "db.h5", tmp_path / "ds.h5"
    write_database(db, [random_scenario(f"{i:03d}_test", 20.0, rng) for i in range(10)], config={"test": True},
                   seed=5, earth_field_uT=EARTH_UT)
    build_dataset(db, ds, DatasetConfig(), seed=1)
    model, js = tmp_path / "m.safetensors", tmp_path / "eval.json"
    assert main(["train", str(ds), "--arch", "cfnn1", "--hidden", "4", "--inputs", "AccGyrGRDq", "--max-epochs",
                 "3", "--out", str(model), "--quiet"]) == 0
    capsys.readouterr()
    rc = main(["evaluate", str(ds), str(model), "--split", "test", "--windows", "5", "--json", str(js)])
    out = capsys.readouterr().out
    assert rc == 0
    doc = json.loads(js.read_text())
    assert doc["split"] == "test" and doc["windows"] == 5
    assert set(doc["baselines"]) == {"EKFa", "GRDa", "VQFa", "EKFa+bias", "GRDa+bias", "VQFa+bias"}
    for row in [doc["model"], *doc["baselines"].values()]:
        assert set(row["r"]) == {"X", "Y", "Z", "A"}
        assert all(len(v) == 3 and min(v) >= 0 for v in row["pos_err_m"].values())
    assert out.splitlines()[1].startswith("model")
    # a model that does not match the dataset's channels is one clean error
    assert main(["evaluate", str(ds), str(tmp_path / "missing.safetensors")]) == 2
