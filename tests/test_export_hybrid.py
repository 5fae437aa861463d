"""C99 export of the default estimator (margnet.export.hybrid), built with gcc and checked against Python."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest

from _export_models import needs_gcc
from _helpers import EARTH_UT, gentle_flight
from margnet.cli import main
from margnet.dataset import DatasetConfig
from margnet.export import cbuild as xb
from margnet.export import hybrid as xh
from margnet.export import hybrid_verify as xhv
from margnet.export.chain import ChainSettings
from margnet.export.csource import ExportError
from margnet.export.flops import count_flops
from margnet.features.bias import BiasConfig
from margnet.nn import Estimator
from margnet.nn.hybrid import HybridBaroConfig, HybridEstimator, Plan

RATE = 100.0
BLOCK = ChainSettings(DatasetConfig(), 1000.0, "test")
BUTTER = ChainSettings(DatasetConfig(antialias="butter"), 1000.0, "test")
CORRECTED = {"X": "corrected", "Y": "corrected", "Z": "corrected"}


def hybrid_model(baro=True, cfnn=False, axes=None, bias=None, base="GRDa", z_filter="EKFa", others=("EKFa",),
                 seed=3) -> HybridEstimator:
    """A default estimator with random linear weights (and a random CFNN2H4, gain 0.5)."""
    rng = np.random.default_rng(seed)
    plan = Plan(base, z_filter, (0.25, 1.0, 4.0, 16.0), baro, others if cfnn else ())
    tensors = None
    if cfnn:
        d, h = len(plan.nn_inputs()), 4
        shapes = {"nn_mu": (d,), "IW1": (h, d), "b1": (h,), "IW2": (h, d), "LW2_1": (h, h), "b2": (h,),
                  "IW3": (3, d), "LW3_1": (3, h), "LW3_2": (3, h), "b3": (3,)}
        tensors = {k: 0.1 * rng.normal(size=s) for k, s in shapes.items()}
        tensors["nn_sd"] = rng.uniform(0.5, 2.0, d)
    return HybridEstimator("".join(plan.tokens(cfnn)), RATE, plan, 0.3 * rng.normal(size=(3, plan.k)), tensors,
                           0.5 if cfnn else 0.0, axes or dict(CORRECTED), bias or BiasConfig(), HybridBaroConfig(),
                           {})


def export(est, d, settings=BLOCK) -> xh.CHybrid:
    code = xh.hybrid_code(est, settings)
    xb.write_files(code.files, d)
    return code


# --- C against Python -------------------------------------------------------------------------------------

CASES = {
    # name: (model kwargs, settings, scenario kwargs)
    "baro-block": ({}, BLOCK, {}),
    "no-baro-butter": ({"baro": False}, BUTTER, {}),
    "cfnn-fallback-Y": ({"cfnn": True, "axes": {"X": "corrected", "Y": "fallback", "Z": "corrected"}}, BLOCK, {}),
    "zupt-world-pause": ({"bias": BiasConfig(mode="zupt", frame="world")}, BLOCK, {"pauses": ((14.0, 19.0),)}),
}


@needs_gcc
@pytest.mark.parametrize("name", list(CASES))
def test_c_matches_python_over_30_s(tmp_path, name):
    kw, settings, scn = CASES[name]
    est = hybrid_model(**kw)
    code = export(est, tmp_path, settings)  # HybridLib builds with -std=c99 -Wall -Wextra -Werror -O2 + PEDANTIC
    r = xhv.verify_hybrid(est, settings, tmp_path, seconds=30.0, **scn)
    assert r["outputs"] == 3000
    assert r["max_rel_err"] <= xh.HYBRID_RTOL and r["max_abs_err"] <= xh.HYBRID_ATOL, r
    assert r["a0_max_abs_err"] < 1e-3
    # the bias calibration kicks in, at the same NN-rate sample in C and in Python
    assert r["calibrated_at"]["c"] == r["calibrated_at"]["python"] is not None
    assert 300 < r["calibrated_at"]["c"] < 400  # the scenario starts with 3 s at rest
    assert r["state_bytes"] == code.state_bytes  # no padding: the printed size is the compiler's
    assert code.uses["baro"] == kw.get("baro", True) and code.uses["cfnn"] == kw.get("cfnn", False)


@needs_gcc
def test_fallback_axis_outputs_the_bias_handled_base(tmp_path):
    est = hybrid_model(baro=False, axes={"X": "corrected", "Y": "fallback", "Z": "fallback"})
    export(est, tmp_path)
    gyr, acc, mag, baro = xhv.hybrid_scenario(12.0, 1000.0, seed=2)
    lib = xhv.HybridLib(tmp_path)
    try:
        out, a0, _ = lib.run(gyr, acc, mag, baro)
    finally:
        lib.close()
    np.testing.assert_array_equal(out[:, 1:], a0[:, 1:])
    assert np.max(np.abs(out[:, 0] - a0[:, 0])) > 1e-2  # X is corrected
    py = xhv.python_hybrid(est, BLOCK, gyr, acc, mag, baro)
    assert xhv.differences(out, py["out"])["max_rel_err"] <= xh.HYBRID_RTOL
    np.testing.assert_array_equal(py["out"][:, 1:], py["a0"][:, 1:])


@needs_gcc
def test_model_without_baro_ignores_the_barometer(tmp_path):
    est = hybrid_model(baro=False)
    code = export(est, tmp_path)
    assert "MARGNET_HYBRID_USES_BARO 0" in code.files[xh.HYBRID_H] and "Baro" not in est.spec
    gyr, acc, mag, baro = xhv.hybrid_scenario(10.0, 1000.0, seed=4)
    lib = xhv.HybridLib(tmp_path)
    try:
        out, _, flags = lib.run(gyr, acc, mag, baro)
        out2, _, flags2 = lib.run(gyr, acc, mag, np.full_like(baro, np.nan))
    finally:
        lib.close()
    np.testing.assert_array_equal(out, out2)
    np.testing.assert_array_equal(flags, flags2)  # a NaN barometer is not even 'held'
    # with the barometer, only Z depends on it
    est_b = hybrid_model(baro=True)
    export(est_b, tmp_path / "b")
    lib = xhv.HybridLib(tmp_path / "b")
    try:
        z1, _, _ = lib.run(gyr, acc, mag, baro)
        z2, _, _ = lib.run(gyr, acc, mag, baro + 0.5 * np.sin(np.arange(baro.size) / 700.0))
    finally:
        lib.close()
    np.testing.assert_array_equal(z1[:, :2], z2[:, :2])
    assert np.max(np.abs(z1[:, 2] - z2[:, 2])) > 1e-3


@needs_gcc
@pytest.mark.parametrize("still_s", [0.0, 1.7, 4.4])
def test_calibration_starts_at_the_same_sample(tmp_path, still_s):
    est = hybrid_model(bias=BiasConfig(frame="body"))
    export(est, tmp_path)
    gyr, acc, mag, baro = xhv.hybrid_scenario(8.0, 1000.0, seed=5, still_s=still_s)
    py = xhv.python_hybrid(est, BLOCK, gyr, acc, mag, baro)
    lib = xhv.HybridLib(tmp_path)
    try:
        out, a0, flags = lib.run(gyr, acc, mag, baro)
    finally:
        lib.close()
    k = xhv.first_calibrated(flags)
    assert k == py["k0"]
    if still_s == 0.0:
        assert k is None and not py["calibrated"]  # no initial still run: nothing subtracted
    else:
        assert abs(k - still_s * RATE) < 40
        # the bias subtracted from k0 on is the one Python subtracts (the base differs from the raw filter)
        assert np.max(np.abs(a0[k:] - py["a0"][k:])) < 1e-4
    assert xhv.differences(out, py["out"])["max_rel_err"] <= xh.HYBRID_RTOL


@needs_gcc
def test_cadence_and_held_samples(tmp_path):
    est = hybrid_model()
    export(est, tmp_path)
    gyr, acc, mag, baro = xhv.hybrid_scenario(8.0, 1000.0, seed=6)
    lib = xhv.HybridLib(tmp_path)
    try:
        out, _, flags = lib.run(gyr, acc, mag, baro)
        assert np.array_equal(np.flatnonzero(flags & xhv.NEW), np.arange(9, 8000, 10))
        assert not np.any(flags & xhv.HELD)
        g2, a2, m2, b2 = gyr.copy(), acc.copy(), mag.copy(), baro.copy()
        g2[4000:4003, 0] = np.nan
        a2[5000, :] = np.inf
        b2[6000:6040] = np.nan
        out2, _, flags2 = lib.run(g2, a2, m2, b2)
        assert np.all(np.isfinite(out2))
        assert set(np.flatnonzero(flags2 & xhv.HELD)) == {4000, 4001, 4002, 5000, *range(6000, 6040)}
        held = [x.copy() for x in (g2, a2, m2, b2)]
        for x in held:
            for k in range(1, x.shape[0]):
                bad = ~np.isfinite(x[k])
                x[k] = np.where(bad, x[k - 1], x[k])
        py = xhv.python_hybrid(est, BLOCK, *held)
        assert xhv.differences(out2, py["out"])["max_rel_err"] <= xh.HYBRID_RTOL
        assert xhv.differences(out2, out)["max_abs_err"] > 1e-4  # the disturbed samples did change the outputs
    finally:
        lib.close()


# --- generated code: FLOPs, state, determinism, refusals ---------------------------------------------------


def test_flops_counted_from_the_generated_c():
    est = hybrid_model(cfnn=True)
    code = xh.hybrid_code(est, BLOCK)
    src = code.files[xh.HYBRID_C]
    per = {fn: f for _, fn, f, _ in code.flop_calls}
    T = len(est.plan.taus_s)
    d = len(est.plan.nn_inputs())
    assert per["hyb_ema"] == 3 * 3 * T and per["hyb_linear"] == 3 * 2 * (T + 1)
    assert per["hyb_detect"] == 50  # Python counts 53: 3 comparisons more
    assert per["hyb_standardise"] == 2 * d and per["hyb_cfnn_add"] == 6
    assert per["hyb_baro_predict"] == 10 + 2 * 45 + 3
    assert per["margnet_forward"] == code.model.flops
    assert code.flops_total == sum(f * n for _, _, f, n in code.flop_calls)
    # the same stages as the Python count, within 10 %
    py = est.flops_breakdown()
    assert set(code.flops) == set(py)
    assert abs(code.flops_total - est.flops) < 0.1 * est.flops
    # the counter refuses the branching orchestration (so a count cannot silently include it)
    with pytest.raises(ExportError, match="FLOP counter"):
        count_flops(src, "hyb_bias_track", {})


def test_state_fields_and_determinism():
    est = hybrid_model()
    a, b = xh.hybrid_code(est, BLOCK), xh.hybrid_code(est, BLOCK)
    assert a.files == b.files
    cal = a.calibration
    assert (cal["need"], cal["settle"], cal["lag"], cal["skip_min"]) == (50, 20, 60, 12)
    # two bias handlers (GRD base, EKF for Z): their rings of lag + 1 samples dominate the state
    assert a.state_bytes == 4 * sum(n for _, _, n in a.state_fields)
    assert sum(n for t, _, n in a.state_fields if t == "margnet_hybrid_bias") == 2 * (4 + 3 * 61 + 3 * 8 + 9)
    assert "malloc" not in a.files[xh.HYBRID_C] and "double" not in a.files[xh.HYBRID_C]
    assert xh.hybrid_code(hybrid_model(baro=False), BLOCK).state_bytes < a.state_bytes


def test_refusals():
    vqf = hybrid_model(base="VQFa", z_filter="EKFa")
    with pytest.raises(ExportError, match="VQF"):
        xh.hybrid_code(vqf, BLOCK)
    with pytest.raises(ExportError, match="VQFa"):
        xh.hybrid_code(hybrid_model(cfnn=True, others=("EKFa", "VQFa")), BLOCK)
    six = hybrid_model()
    six.plan = dataclasses.replace(six.plan, base="GRD6a", z_filter="EKF6a")
    with pytest.raises(ExportError, match="6-axis"):
        xh.hybrid_uses(six)
    with pytest.raises(ExportError, match="100 Hz"):
        xh.hybrid_code(hybrid_model(), ChainSettings(DatasetConfig(rate_hz=50.0), 1000.0, "test"))


@needs_gcc
def test_no_globals_no_malloc(tmp_path):
    export(hybrid_model(cfnn=True), tmp_path)
    rep = xb.object_report(tmp_path)
    assert rep["mutable_globals"] == []
    assert not {"malloc", "free", "calloc"} & set(rep["undefined"])
    assert set(rep["undefined"]) <= {"expf", "sqrtf", "fabsf", "atan2f", "sinf", "cosf", "sincosf"}


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc not installed (Debian: apt-get install gcc-arm-none-eabi)")
def test_cortex_m4_build_single_precision_only(tmp_path):
    export(hybrid_model(cfnn=True, bias=BiasConfig(mode="zupt")), tmp_path, BUTTER)
    rep = xb.object_report(tmp_path, shutil.which("arm-none-eabi-gcc"), xb.PEDANTIC + xb.CORTEX_M4)
    assert rep["double_helpers"] == [] and rep["mutable_globals"] == []
    assert not {"malloc", "free", "calloc"} & set(rep["undefined"])
    assert rep["chain"]["text"] > 0 and rep["model"]["rodata"] > 0


# --- a trained model through the command line --------------------------------------------------------------




@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A default estimator trained 2 epochs on a small simulated dataset (GRD + EKF, barometer; no VQF)."""
    from margnet.dataset import build_dataset
    from margnet.io.database import write_database
    from margnet.nn.hybrid import HybridConfig
    from margnet.real.default import train_default

    d = tmp_path_factory.mktemp("hybrid-export")
    rng = np.random.default_rng(5)
    write_database(d / "db.h5", [gentle_flight(f"{i:03d}_s", 20.0, rng) for i in range(10)], config={"test": True},
                   seed=5, earth_field_uT=EARTH_UT)
    build_dataset(d / "db.h5", d / "ds.h5", DatasetConfig(filters=["EKF", "GRD"]), seed=1)
    res = train_default(d / "ds.h5", HybridConfig(epochs=2, eval_every=2), seeds=(0,))
    res.model.save(d / "model.safetensors")
    return d


@needs_gcc
def test_export_cli_on_a_trained_model(trained, tmp_path, capsys):
    model = trained / "model.safetensors"
    est = Estimator.load(model)
    assert isinstance(est, HybridEstimator)  # which Z, gain and axes training picks is not this test's concern
    out = tmp_path / "c"
    rc = main(["export", str(model), "--c", str(out), "--json", str(tmp_path / "s.json"), "--iterations", "2000",
               "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0, text
    lines = dict(line.split(" ", 1) for line in text.splitlines() if " " in line)
    code = xh.hybrid_code(est, ChainSettings(DatasetConfig(filters=["EKF", "GRD"]), 1000.0, "test"))
    assert lines["estimator"] == "hybrid" and int(lines["parameters"]) == est.n_params
    assert int(lines["flops"]) == code.flops_total and int(lines["flops_python"]) == est.flops
    assert int(lines["state_bytes"]) == int(lines["state_bytes_compiled"]) == code.state_bytes
    assert float(lines["hybrid_max_rel_err"]) <= xh.HYBRID_RTOL
    assert float(lines["hybrid_max_abs_err"]) <= xh.HYBRID_ATOL
    c_at, py_at = lines["calibrated_at"].replace("(python ", "").rstrip(")").split()
    assert c_at == py_at != "None"
    assert float(lines["hybrid_raw_ns"]) > 0 and lines["mutable_globals"] == "0"
    for f in (xh.HYBRID_H, xh.HYBRID_C, "margnet_filters.h", "margnet_filters.c"):
        assert (out / f).is_file()
    assert (out / "margnet_model.c").is_file() == (est.gain > 0)
    summ = json.loads((tmp_path / "s.json").read_text())
    assert summ["chain"]["settings_source"].startswith("dataset") and summ["estimator"] == "hybrid"
    assert summ["hybrid_check"]["calibrated_at"]["c"] == summ["hybrid_check"]["calibrated_at"]["python"]
    # ONNX: one error line
    assert main(["export", str(model), "--onnx", str(tmp_path / "m.onnx")]) == 2
    err = capsys.readouterr().err
    assert "no ONNX export" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m.onnx").exists()


@needs_gcc
def test_c_reproduces_the_dataset_file(trained, tmp_path):
    """The C fed a database scenario's raw sensors (barometer included) gives what the model gives on the
    dataset file's channels of that scenario."""
    from margnet.dataset import Dataset
    from margnet.export.chain import settings_for
    from margnet.io.database import open_database

    est = Estimator.load(trained / "model.safetensors")
    s = settings_for(est)  # through the model's dataset record
    assert s.source.startswith("dataset") and s.factor == 10
    export(est, tmp_path, s)
    ds = Dataset.open(trained / "ds.h5")
    name = ds.split_names("test")[0]
    with open_database(trained / "db.h5") as db:
        m = db.load(name).marg
    lib = xhv.HybridLib(tmp_path)
    try:
        out, _, _ = lib.run(m.gyr_rads, m.acc_mps2, m.mag_uT, m.baro_m)
    finally:
        lib.close()
    X, _, _ = ds.arrays(est.spec, [name])
    d = xhv.differences(out, est.predict(X))
    assert out.shape == (2000, 3) and d["max_rel_err"] <= xh.HYBRID_RTOL and d["max_abs_err"] <= xh.HYBRID_ATOL
