"""The default estimator (``margnet.nn.hybrid``): closed forms of its paths, selection, model file, commands."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from scipy.signal import lfilter

import margnet
from _helpers import EARTH_UT, gentle_flight
from margnet.cli import main
from margnet.core.errors import ConfigError, DataError, ModelFileError
from margnet.core.frames import GRAVITY_MPS2
from margnet.core.records import ChannelTable
from margnet.features import channels as ch
from margnet.features.bias import BiasConfig, lowpass
from margnet.metrics.integration import WindowConfig
from margnet.nn import Estimator
from margnet.nn.hybrid import (
    BUDGET_FLOPS,
    BUDGET_PARAMETERS,
    HybridConfig,
    HybridEstimator,
    Plan,
    budget,
    ema_bank,
)
from margnet.nn.hybrid_train import fit_hybrid, ridge_weights, select_candidate
from margnet.real.default import position_score, train_default

RATE = 100.0


# --- closed forms ----------------------------------------------------------------------------------------


def test_ema_bank_is_lfilter():
    x = np.random.default_rng(0).normal(size=(500, 3))
    bank = ema_bank(x, (0.25, 4.0), RATE)
    assert bank.shape == (500, 3, 3)
    np.testing.assert_array_equal(bank[..., 0], x)
    for k, tau in enumerate((0.25, 4.0), start=1):
        a = 1 - np.exp(-1 / (tau * RATE))
        want, _ = lfilter([a], [1, -(1 - a)], x, axis=0, zi=(1 - a) * x[:1])
        np.testing.assert_allclose(bank[..., k], want, rtol=0, atol=1e-12)
        # the recursion it stands for, started at the first sample
        y = x[0].copy()
        for i in range(1, 50):
            y = y + a * (x[i] - y)
        np.testing.assert_allclose(bank[49, :, k], y, atol=1e-12)
    np.testing.assert_array_equal(lowpass(x, 1.0, RATE)[0], x[0])


def _motion(seconds: float, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """t, pos, vel, acc (world) of a sum of sines with periods 1.5-8 s."""
    t = np.arange(int(seconds * RATE)) / RATE
    w = 2 * np.pi / rng.uniform(1.5, 8.0, size=(3, 3))
    amp, ph = rng.uniform(0.2, 1.0, size=(3, 3)), rng.uniform(0, 6.3, (3, 3))
    arg = w[None] * t[:, None, None] + ph[None]
    pos = (amp * np.sin(arg)).sum(-1)
    vel = (amp * w * np.cos(arg)).sum(-1)
    acc = (-amp * w**2 * np.sin(arg)).sum(-1)
    return t, pos - pos[0], vel, acc


def test_linear_path_undoes_a_first_order_lag():
    # a filter that follows sustained accelerations with its tilt: error -LP(a), a first-order lag.
    # The exact inverse adds an integral of a0 (a pole at z = 1), which the bank's EMAs (a leaky
    # integral at most 16 s long) stand in for: near-exact for a short lag, most of the error for a 1-s lag
    rng = np.random.default_rng(1)
    _, _, _, a = _motion(300.0, rng)
    for lag_s, tol in ((0.25, 0.08), (1.0, 0.2)):
        a0 = a - lowpass(a, lag_s, RATE)
        bank = ema_bank(a0, (0.25, 1.0, 4.0, 16.0), RATE)
        W = ridge_weights(bank, a - a0, 1e-8)
        fixed = a0 + np.einsum("njk,jk->nj", bank, W)
        err0, err1 = np.sqrt(np.mean((a0 - a) ** 2, 0)), np.sqrt(np.mean((fixed[3000:] - a[3000:]) ** 2, 0))
        assert np.all(err1 < tol * err0), (lag_s, err1 / err0)
    # no intercept: a zero residual gives zero weights
    np.testing.assert_allclose(ridge_weights(bank, np.zeros_like(a), 1e-3), 0.0, atol=1e-15)


def test_select_candidate_gate():
    # the CFNN part must beat the best linear candidate (any epoch) by 5 %
    assert select_candidate({(0, 0.0): 0.8, (4, 0.0): 0.7, (4, 0.5): 0.68}, 0.05) == (4, 0.0)
    assert select_candidate({(0, 0.0): 0.8, (4, 0.0): 0.7, (8, 0.5): 0.66}, 0.05) == (8, 0.5)
    assert select_candidate({(0, 0.0): 0.8, (4, 0.25): 0.5, (4, 1.0): 0.5}, 0.05) == (4, 0.25)  # ties: smaller
    assert select_candidate({(0, 0.0): 0.8, (4, 0.0): 0.8}, 0.05) == (0, 0.0)  # ties: earlier epoch
    with pytest.raises(ConfigError):
        select_candidate({(4, 0.5): 0.5}, 0.05)


def test_budget_and_config_checks():
    plan = Plan("GRDa", "EKFa", (0.25, 1.0, 4.0, 16.0), True, ("EKFa", "VQFa"))
    p, f = budget(plan, 12)
    assert p == 15 + (12 * 34 + 12) + (12 * 46 + 12) + (3 * 58 + 3) == 1176
    assert f <= BUDGET_FLOPS and p <= BUDGET_PARAMETERS
    assert budget(plan, 0) == (15, 406)
    with pytest.raises(ConfigError, match="budget"):
        HybridConfig(hidden=40)
    with pytest.raises(ConfigError, match="gains"):
        HybridConfig(gains=(0.5, 1.0))
    with pytest.raises(ConfigError, match="unknown key"):
        margnet.core.config.from_dict(HybridConfig, {"hiden": 3})


# --- selection on synthetic channel tables ---------------------------------------------------------------


def _tables(shuffle_axes=(), lagged=(0, 2), n_train=6, n_val=2, seconds=40.0):
    """Channel tables of a "filter" whose ``lagged`` axes lag the truth (error -LP(a), 0.25 s), the others
    exact + noise; training targets of ``shuffle_axes`` permuted (nothing to learn there)."""
    rng = np.random.default_rng(7)
    spec = "AccGyrGRDqGRDa"
    truth, out = {}, {}
    for split, n in (("train", n_train), ("validation", n_val)):
        X, Y, seg, names = [], [], [], []
        for i in range(n):
            t, pos, vel, a = _motion(seconds, rng)
            grd = a + 0.05 * rng.normal(size=a.shape)
            for j in lagged:
                grd[:, j] = a[:, j] - lowpass(a[:, j], 0.25, RATE)
            m = len(t)
            acc = np.tile([0.0, 0.0, GRAVITY_MPS2], (m, 1))
            X.append(np.hstack([acc, np.zeros((m, 3)), np.tile([1.0, 0, 0, 0], (m, 1)), grd]))
            y = a.copy()
            if split == "train":
                for j in shuffle_axes:
                    y[:, j] = rng.permutation(y[:, j])
            Y.append(y)
            seg.append(np.full(m, i))
            names.append(f"{split}{i}")
            truth[names[-1]] = {"t_s": t, "pos_m": pos, "vel_mps": vel, "target": a}
        out[split] = ChannelTable(X=np.vstack(X), Y=np.vstack(Y), seg=np.concatenate(seg), columns=ch.columns(spec),
                                  units=["1"] * ch.dim(spec), spec=spec, rate_hz=RATE, split=split, scenarios=names)
    return out, truth


def _fit(shuffle_axes=(), lagged=(0, 2), **kw):
    tables, truth = _tables(shuffle_axes, lagged)
    va = tables["validation"]
    score = position_score(truth, va.scenarios, va.seg, WindowConfig(horizons_s=(2.0, 4.0), n_windows=40))
    cfg = HybridConfig(hidden=0, epochs=2, eval_every=1, bias=BiasConfig(mode="off"), **kw)
    return fit_hybrid(tables["train"], va, score, cfg, seeds=(0,)), tables


def test_per_axis_fallback_to_the_base_filter():
    fit, tables = _fit(shuffle_axes=(1,))
    m = fit.model
    # X and Z are corrected (the lag is undone), Y's correction learned a shuffled target: it falls back
    assert m.axes == {"X": "corrected", "Y": "fallback", "Z": "corrected"} and not m.fallback
    assert m.spec == "AccGyrGRDqGRDa" and m.z == "learned" and m.gain == 0.0 and m.n_params == 15
    assert fit.best.axis_scores[1] == 1.0 and max(fit.best.axis_scores[0], fit.best.axis_scores[2]) < 0.7
    va = tables["validation"]
    pred = m.predict(va.X, va.seg)
    np.testing.assert_array_equal(pred[:, 1], va.X[:, -2])  # bias handler off: exactly the filter's Y
    assert not np.allclose(pred[:, 0], va.X[:, -3])


def test_all_axes_useless_marks_the_model_fallback():
    fit, tables = _fit(shuffle_axes=(0, 1, 2), lagged=())
    m = fit.model
    assert m.fallback and set(m.axes.values()) == {"fallback"}
    va = tables["validation"]
    np.testing.assert_array_equal(m.predict(va.X, va.seg), va.X[:, -3:])


def test_fit_rejects_bad_input():
    tables, truth = _tables()
    va = tables["validation"]
    score = position_score(truth, va.scenarios, va.seg, WindowConfig(horizons_s=(2.0,), n_windows=5))
    with pytest.raises(DataError, match="ChannelTable"):
        fit_hybrid(tables["train"].arrays(), va, score)
    with pytest.raises(ConfigError, match="seeds"):
        fit_hybrid(tables["train"], va, score, seeds=(1, 1))
    with pytest.raises(DataError, match="IMUf"):  # a CFNN needs IMUf
        fit_hybrid(tables["train"], va, score, HybridConfig(hidden=4))


# --- a tiny simulated dataset: training, model file, commands ---------------------------------------------




@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from margnet.dataset import DatasetConfig, build_dataset
    from margnet.io.database import write_database

    d = tmp_path_factory.mktemp("hybrid")
    rng = np.random.default_rng(5)
    scns = [gentle_flight(f"{i:03d}_s", 20.0, rng) for i in range(10)]
    write_database(d / "db.h5", scns, config={"test": True}, seed=5, earth_field_uT=EARTH_UT)
    build_dataset(d / "db.h5", d / "ds.h5", DatasetConfig(), seed=1)
    cfg = HybridConfig(epochs=4, eval_every=2, base="GRDa")  # a fixed base (auto: tests/test_hybrid_finetune.py)
    res = train_default(d / "ds.h5", cfg, seeds=(0, 1))
    model = d / "model.safetensors"
    res.model.save(model)
    return {"dir": d, "ds": d / "ds.h5", "res": res, "model": model, "cfg": cfg, "scns": scns}


def test_train_default_result(tiny):
    res = tiny["res"]
    m = res.model
    assert isinstance(m, HybridEstimator) and res.seeds == [0, 1] and len(res.runs) == 2
    assert set(res.r) == set(res.pos_err_m) == {"train", "validation", "test"}
    assert all(set(v) == {"5", "10", "15"} and all(len(x) == 3 for x in v.values()) for v in res.pos_err_m.values())
    assert res.parameters == m.n_params <= BUDGET_PARAMETERS and res.flops_per_sample == m.flops <= BUDGET_FLOPS
    assert m.z == "EKFa+baro" and m.spec.endswith("Baro") and m.rate_hz == 100.0  # the sim has a barometer
    assert res.fit.best.score == min(r.score for r in res.fit.runs)
    e = m.estimator_entry()
    assert e["kind"] == "hybrid" and e["base"] == "GRDa" and e["selection"]["selected_seed"] == res.fit.best.seed
    assert set(e["selection"]["seeds"]) == {"0", "1"}
    s = res.summary()
    assert s["estimator"] == "hybrid" and s["axes"] == m.axes and s["fallback"] == m.fallback
    assert m.meta["dataset"]["path"] == str(tiny["ds"]) and m.meta["dataset"]["config"]
    # the validation score of the selected run is its model's position error on the validation split
    va_rel = np.mean(np.array([res.pos_err_m["validation"][h] for h in ("5", "10", "15")])
                     / np.array(e["selection"]["base_errors_m"]), axis=0)
    for j, ax in enumerate("XYZ"):
        if m.axes[ax] == "corrected":
            assert va_rel[j] == pytest.approx(res.fit.best.axis_scores[j], rel=1e-9)


def test_same_seed_same_bytes_and_round_trip(tiny, tmp_path):
    res2 = train_default(tiny["ds"], tiny["cfg"], seeds=(0, 1))
    again = tmp_path / "again.safetensors"
    res2.model.save(again)
    assert again.read_bytes() == tiny["model"].read_bytes()
    loaded = Estimator.load(tiny["model"])  # the network class's loader dispatches on the metadata
    assert isinstance(loaded, HybridEstimator) and loaded.path == tiny["model"]
    from margnet.dataset import Dataset

    ds = Dataset.open(tiny["ds"])
    X, _, seg = ds.arrays(loaded.spec, "test")
    np.testing.assert_array_equal(loaded.predict(X, seg), tiny["res"].model.predict(X, seg))
    loaded.save(tmp_path / "resaved.safetensors")  # a loaded model writes the same file
    assert (tmp_path / "resaved.safetensors").read_bytes() == tiny["model"].read_bytes()


def _cfnn_model(rng) -> HybridEstimator:
    plan = Plan("GRDa", "EKFa", (0.25, 1.0), True, ("EKFa", "VQFa"))
    d, h = len(plan.nn_inputs()), 3
    shapes = {"nn_mu": (d,), "IW1": (h, d), "b1": (h,), "IW2": (h, d), "LW2_1": (h, h), "b2": (h,), "IW3": (3, d),
              "LW3_1": (3, h), "LW3_2": (3, h), "b3": (3,)}
    cfnn = {k: 0.1 * rng.normal(size=s) for k, s in shapes.items()}
    cfnn["nn_sd"] = rng.uniform(0.5, 2.0, d)
    spec = "".join(plan.tokens(True))
    axes = {"X": "corrected", "Y": "corrected", "Z": "fallback"}
    from margnet.nn.hybrid import HybridBaroConfig

    return HybridEstimator(spec, RATE, plan, 0.1 * rng.normal(size=(3, plan.k)), cfnn, 0.5, axes, BiasConfig(),
                           HybridBaroConfig(), {"training": {"seed": 0}})


def test_cfnn_model_file_round_trip_and_mismatches(tiny, tmp_path):
    from safetensors import safe_open
    from safetensors.numpy import save_file

    from margnet.dataset import Dataset

    m = _cfnn_model(np.random.default_rng(3))
    d = len(m.plan.nn_inputs())
    assert d == 9 + 3 + 3 + 3 + 4 + 6 and m.spec == "AccGyrIMUfGRDqGRDaEKFqEKFaVQFaBaro"
    assert m.n_params == 9 + (3 * d + 3) + (3 * (d + 3) + 3) + (3 * (d + 6) + 3)
    p = tmp_path / "cfnn.safetensors"
    m.save(p)
    back = Estimator.load(p)
    X, _, seg = Dataset.open(tiny["ds"]).arrays(m.spec, "validation")
    got = back.predict(X, seg)
    np.testing.assert_array_equal(got, m.predict(X, seg))
    base = m.features(X, seg)
    np.testing.assert_array_equal(got[:, 2], np.concatenate([f.a0[:, 2] for f in base]))  # Z falls back
    with safe_open(str(p), framework="numpy") as f:
        tensors, meta = {k: f.get_tensor(k) for k in f.keys()}, json.loads(f.metadata()["margnet"])  # noqa: SIM118

    def tampered(name, tens, md):
        q = tmp_path / f"{name}.safetensors"
        save_file(tens, str(q), metadata={"margnet": json.dumps(md)})
        return q

    bad = {
        "shape": (dict(tensors, IW1=tensors["IW1"][:, :-1]), meta),
        "missing": ({k: v for k, v in tensors.items() if k != "LW2_1"}, meta),
        "params": (tensors, dict(meta, parameters=meta["parameters"] + 1)),
        "axes": (tensors, dict(meta, estimator=dict(meta["estimator"], axes={"X": "maybe", "Y": "corrected",
                                                                            "Z": "corrected"}))),
        "fallback": (tensors, dict(meta, estimator=dict(meta["estimator"], fallback=True))),
        "spec": (tensors, dict(meta, spec="AccGyrGRDqGRDa")),
        "bias": (tensors, dict(meta, estimator=dict(meta["estimator"], bias={"mode": "always"}))),
        "nan": (dict(tensors, b1=np.full(3, np.nan)), meta),
        "sd": (dict(tensors, nn_sd=-tensors["nn_sd"]), meta),
    }
    for name, (tens, md) in bad.items():
        with pytest.raises(ModelFileError) as err:
            Estimator.load(tampered(name, tens, md))
        msg = str(err.value)
        assert len(msg.splitlines()) == 1 and str(tmp_path) in msg, name
    rc = main(["info", str(tampered("shape", *bad["shape"]))])
    assert rc == 2


def test_info_lines_for_both_kinds(tiny, tmp_path, capsys):
    assert main(["info", str(tiny["model"])]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    m = tiny["res"].model
    assert "estimator hybrid" in lines and f"fallback {'yes' if m.fallback else 'no'}" in lines
    assert lines[-1] == f"parameters {m.n_params}" and f"flops_per_sample {m.flops}" in lines
    net = tmp_path / "net.safetensors"
    assert main(["train", str(tiny["ds"]), "--arch", "cfnn1", "--hidden", "3", "--inputs", "AccGyrGRDa",
                 "--max-epochs", "2", "--out", str(net), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["info", str(net)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[1] == "estimator paper-network" and "fallback no" in lines and lines[-1].startswith("parameters ")
    # the C export of the default estimator is tests/test_export_hybrid.py's; ONNX it has not
    assert main(["export", str(tiny["model"]), "--onnx", str(tmp_path / "m.onnx")]) == 2
    assert "no ONNX export" in capsys.readouterr().err


def test_cli_train_default_path(tiny, tmp_path, capsys):
    out, js = tmp_path / "m.safetensors", tmp_path / "m.json"
    rc = main(["train", str(tiny["ds"]), "--out", str(out), "--json", str(js), "--seed", "3", "--repeats", "1",
               "--max-epochs", "2", "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0
    s = json.loads(js.read_text())
    assert {"estimator", "r", "pos_err_m", "parameters", "flops_per_sample", "fallback", "axes", "seeds",
            "wall_s"} <= set(s)
    assert s["estimator"] == "hybrid" and s["seeds"] == [3] and set(s["axes"]) == {"X", "Y", "Z"}
    assert set(s["r"]) == set(s["pos_err_m"]) == {"train", "validation", "test"}
    assert all(set(v) == {"X", "Y", "Z", "A"} for v in s["r"].values())
    assert all(set(v) == {"5", "10", "15"} for v in s["pos_err_m"].values())
    assert text.strip().splitlines()[-1].endswith(f"parameters {s['parameters']}")
    est = Estimator.load(out)
    assert est.meta["training"]["seeds"] == [3] and est.meta["training"]["epochs"] == 2
    assert main(["train", str(tiny["ds"]), "--trainer", "lm", "--out", str(out)]) == 2
    assert "--trainer applies to the paper's networks" in capsys.readouterr().err


def test_evaluate_predict_estimate_front_door(tiny, tmp_path, capsys):
    from margnet.dataset import Dataset

    model, ds_path = tiny["model"], tiny["ds"]
    m = Estimator.load(model)
    js = tmp_path / "eval.json"
    assert main(["evaluate", str(ds_path), str(model), "--split", "test", "--windows", "20", "--json", str(js)]) == 0
    doc = json.loads(js.read_text())
    assert set(doc["model"]["r"]) == {"X", "Y", "Z", "A"} and "GRDa+bias" in doc["baselines"]
    assert main(["predict", str(model), str(ds_path), "--split", "validation"]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith("r validation")

    # margnet estimate on the log of a test scenario: the dataset's channels, so the dataset's numbers
    ds = Dataset.open(ds_path)
    name = ds.split_names("test")[0]
    sc = next(s for s in tiny["scns"] if s.name == name)
    log = tmp_path / "log.h5"
    with h5py.File(log, "w") as f:
        f["ts"], f["acc"], f["gyr"], f["mag"], f["baro"] = (sc.marg.t_s, sc.marg.acc_mps2, sc.marg.gyr_rads,
                                                             sc.marg.mag_uT, sc.marg.baro_m)
    out = tmp_path / "est"
    assert main(["estimate", str(log), "--model", str(model), "--out", str(out), "--no-plot", "--reset", "none"]) == 0
    # the front door: margnet.Estimator.load gives the default estimator with estimate(); on the
    # scenario's record it computes the dataset's channels, so the model's dataset output
    fd = margnet.Estimator.load(model)
    assert isinstance(fd, margnet.Estimator) and isinstance(fd, HybridEstimator) and fd.kind == "hybrid"
    rec = fd.estimate(sc.marg, margnet.EstimateConfig(reset="none", plot=False))
    X = ds.arrays(m.spec, [name])[0]
    np.testing.assert_allclose(rec.acc_mps2, m.predict(X), rtol=0, atol=1e-9)
    with h5py.File(out / "estimate.h5") as f:
        # the log's rate is read as 1000.0000000001 Hz (float noise of its time stamps), which moves
        # VQF's output (a CFNN input) by up to ~1e-2 m/s^2 after 3 s; GRD and EKF agree to 1e-12
        tol = 0.05 if "VQFa" in m.spec else 1e-9
        np.testing.assert_allclose(f["acc_mps2"][()], rec.acc_mps2, rtol=0, atol=tol)
    wrapped = margnet.Estimator.from_model(tiny["res"].model)
    np.testing.assert_array_equal(wrapped.estimate(sc.marg).acc_mps2, fd.estimate(sc.marg).acc_mps2)
    from dataclasses import replace

    with pytest.raises(DataError, match="barometer"):
        fd.estimate(replace(sc.marg, baro_m=None))


def test_reproduction_gains_the_default_estimator_rows(tiny):
    from margnet.paper import estimator_rows, report
    from margnet.paper.reproduce import build_report

    results = report.Results(config={}, seed=0)
    doc = estimator_rows.run_default(str(tiny["ds"]), [0], results, HybridConfig(epochs=2, eval_every=2, base="GRDa"))
    assert results.extra["default"] is doc and doc["split"] == "test"
    assert {"EKFa", "GRDa", "VQFa", "GRDa+bias"} <= set(doc["baselines"])
    assert set(doc["ratio_to_best_filter"]) == {"5", "10", "15"}
    assert "wall_s" not in doc and "default" in results.timings["tasks"]  # timings only under timings
    md = build_report(results, {"table7_position_error_m": {}}, {}, "header")
    assert "The default estimator vs the filters" in md and "| **default estimator** |" in md
