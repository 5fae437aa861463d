"""C99 export of the network and of the onboard chain, built with gcc and checked against Python."""

from __future__ import annotations

import ctypes
import json
import platform
import shutil
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _export_models import chain_model, needs_gcc, task_model
from _helpers import synthetic_scenario
from margnet.cli import main
from margnet.dataset import DatasetConfig, build_dataset
from margnet.export import c_model as xc
from margnet.export import cbuild as xb
from margnet.export import chain as xch
from margnet.export import csource as xs
from margnet.export import flops as xf
from margnet.export import verify as xv
from margnet.export.csource import ExportError
from margnet.features import channels as ch
from margnet.filters import EKFConfig, FilterConfig, GRDConfig
from margnet.filters.synth import synthetic_marg
from margnet.io.database import write_database

STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")


def write_c(est, d, settings=None, chain=True):
    m = xc.model_code(est)
    files = dict(m.files)
    c = None
    if chain:
        c = xch.chain_code(est, m, settings or xch.ChainSettings(DatasetConfig(), 1000.0, "defaults"))
        files.update(c.files)
    xb.write_files(files, d)
    return m, c


class ModelLib:
    """margnet_model.c built with the issue's flags as a shared library."""

    def __init__(self, d, n_in):
        assert xb.STRICT_FLAGS == STRICT
        so = xb.compile_c([d / xc.MODEL_C], d / "libmodel.so", d, flags=xb.PEDANTIC, shared=True)
        self.lib = ctypes.CDLL(str(so))
        fp = np.ctypeslib.ndpointer(np.float32, flags="C_CONTIGUOUS")
        self.lib.margnet_forward.argtypes = [fp, fp]
        self.n_in = n_in

    def __call__(self, X):
        X = np.ascontiguousarray(X, dtype=np.float32)
        out = np.zeros((X.shape[0], 3), dtype=np.float32)
        for k in range(X.shape[0]):
            o = np.zeros(3, dtype=np.float32)
            self.lib.margnet_forward(np.ascontiguousarray(X[k]), o)
            out[k] = o
        return out.astype(np.float64)


# --- literals and the FLOP counter (no compiler needed) ------------------------------------


@settings(max_examples=300, deadline=None)
@given(st.floats(width=32, allow_nan=False, allow_infinity=False))
def test_float_literal_round_trips(v):
    s = xs.flit(v)
    assert s.endswith("f") and ("." in s or "e" in s)
    assert np.float32(s[:-1]) == np.float32(v)


def test_flop_counter_on_hand_written_code():
    src = """
    #define N 5
    void f(const float x[N], float y[3]) {
        float a[4];                               /* 0 */
        for (int i = 0; i < 4; ++i) {
            a[i] = 0.5f;                          /* 0 */
            for (int j = 0; j < N; ++j) {
                a[i] += x[j * 2 + 1] * 3.0e-1f;   /* 2 x 20, subscript arithmetic not counted */
            }
            a[i] = 1.0f / (1.0f + expf(-a[i]));   /* 4 x 4 */
        }
        for (int i = 1; i < 3; ++i) {
            y[i] = -a[i] - a[i + 1];              /* 2 x 2 */
        }
        y[0] = +a[0];                             /* 0 */
    }
    """
    assert xf.count_flops(src, "f", {"N": 5}) == 40 + 16 + 4
    with pytest.raises(ExportError, match="data-dependent"):
        xf.count_flops("void f(float *y) { if (y[0] > 0.0f) y[0] = 1.0f; }", "f")
    with pytest.raises(ExportError, match="not counted"):
        xf.count_flops("void f(float *y) { y[0] = g(y[1]); }", "f")
    with pytest.raises(ExportError, match="not an integer constant"):
        xf.count_flops("void f(float *y, int n) { for (int i = 0; i < n; ++i) y[i] *= 2.0f; }", "f")


@pytest.mark.parametrize("arch,hidden,const_col", [("cfnn2", 34, None), ("cfnn1", 18, None), ("ftdnn", 10, None),
                                                   ("cfnn2", 15, 12)])
def test_counted_flops_follow_the_layer_shapes(arch, hidden, const_col):
    est = task_model(arch, hidden, const_col=const_col)
    m = xc.model_code(est)
    nk, taps = est.in_scale.n_kept, len(est.arch.delays)
    n_bias = sum(est.arch.hidden) + 3
    n_w = est.n_params - n_bias
    # 2 per weight (multiply, accumulate into the bias), 4 per logsig (negate, exp, add, divide),
    # 3 per scaled input value (every tap is scaled: margnet_forward is stateless) and per output
    assert m.flops == 2 * n_w + 4 * sum(est.arch.hidden) + 3 * nk * taps + 3 * 3
    assert m.weight_bytes == 4 * est.n_params
    if (arch, hidden, const_col) == ("cfnn2", 34, None):
        # the paper's CFNN2H34: 2567 parameters, 5449 FLOPs in its convention (bias adds, 6 per mapminmax)
        assert (est.n_params, m.flops_paper) == (2567, 5449)
        assert m.flops == 5449 - 71 - 3 * 16 - 3 * 3 == 5321


def _padded_flops(est, m) -> int:
    """Closed form of the exported (vectorised) forward pass: every padded lane of a layer does the work of a neuron."""
    from margnet.nn.models import layer_sources

    nk, taps = est.in_scale.n_kept, len(est.arch.delays)
    sizes = [*est.arch.hidden, 3]
    n = 0
    for k, w in enumerate(m.widths, start=1):
        has_in, prev = layer_sources(est.arch, k)
        n += 2 * w * ((nk * taps if has_in else 0) + sum(sizes[l - 1] for l in prev))
    return n + 4 * sum(m.widths[:-1]) + 3 * nk * taps + 3 * 3


@pytest.mark.parametrize("arch,hidden,const_col", [("cfnn2", 34, None), ("cfnn1", 18, 4), ("ftdnn", 10, None),
                                                   ("cfnn2", 3, None)])
def test_exported_loops_are_padded_and_unrolled(arch, hidden, const_col):
    est = task_model(arch, hidden, const_col=const_col)
    m = xc.model_code(est)
    assert m.vectorised and all(w % xc.LANES == 0 for w in m.widths)
    assert m.widths == [-(-s // xc.LANES) * xc.LANES for s in [*est.arch.hidden, 3]]
    assert m.flops_executed == _padded_flops(est, m) >= m.flops
    src = m.files[xc.MODEL_C]
    assert "expf(" not in src.split("margnet_logsig(float z)")[1] and "margnet_logsig(" in src and "<math.h>" not in src
    plain = xc.model_code(est, vectorised=False)
    assert plain.flops == plain.flops_executed == m.flops and "expf(" in plain.files[xc.MODEL_C]


@pytest.mark.skipif(shutil.which("g++") is None, reason="g++ not installed: no dynamic FLOP count")
@pytest.mark.parametrize("arch", ["cfnn2", "ftdnn"])
@pytest.mark.parametrize("vectorised", [False, True], ids=["plain", "vectorised"])
def test_counted_flops_equal_executed_operations(tmp_path, arch, vectorised):
    """Compile margnet_model.c as C++ with float replaced by a counting type: every executed op is counted.

    The exported (vectorised) form counts ``margnet_logsig`` as the 4 FLOPs of the formula; the harness
    also counts the float operations one call of it executes (its polynomial exp)."""
    est = task_model(arch, 9, const_col=3)
    m = xc.model_code(est, vectorised=vectorised)
    xb.write_files(m.files, tmp_path)
    logsig_ops = "CF z(0.3f); long n0 = n_ops; (void)margnet_logsig(z); long k = n_ops - n0;" if vectorised \
        else "long k = 4;"
    (tmp_path / "count.cpp").write_text(r"""
#include <cmath>
#include <cstdio>
#include <math.h>
static long n_ops = 0;
struct CF {
    float v;
    CF() : v(0.0f) {}
    CF(float x) : v(x) {}
};
static CF operator+(CF a, CF b) { ++n_ops; return CF(a.v + b.v); }
static CF operator-(CF a, CF b) { ++n_ops; return CF(a.v - b.v); }
static CF operator*(CF a, CF b) { ++n_ops; return CF(a.v * b.v); }
static CF operator/(CF a, CF b) { ++n_ops; return CF(a.v / b.v); }
static CF operator-(CF a) { ++n_ops; return CF(-a.v); }
static CF &operator+=(CF &a, CF b) { ++n_ops; a.v += b.v; return a; }
static CF expf(CF x) { ++n_ops; return CF(std::exp(x.v)); }
#define float CF
#include "margnet_model.c"
#undef float
int main() {
    CF in[MARGNET_N_IN], out[MARGNET_N_OUT];
    for (int k = 0; k < MARGNET_N_IN; ++k) in[k] = CF(0.25f * (float)k);
    margnet_forward(in, out);
    long total = n_ops;
    LOGSIG_OPS
    std::printf("%ld %ld\n", total, k);
    return 0;
}
""".replace("LOGSIG_OPS", logsig_ops))
    subprocess.run(["g++", "-std=c++11", "-O0", f"-I{tmp_path}", str(tmp_path / "count.cpp"), "-o",
                    str(tmp_path / "count")], check=True, capture_output=True)
    out = subprocess.run([str(tmp_path / "count")], capture_output=True, text=True, check=True).stdout
    executed, per_logsig = (int(v) for v in out.split())
    n_logsig = sum(m.widths[:-1])
    assert executed == m.flops_executed + n_logsig * (per_logsig - 4)
    if not vectorised:
        assert executed == m.flops
    else:
        assert per_logsig == 24  # clamp-free float work of one call: 2 + 2 + 13 (polynomial) + 1 + 2 + ... (C text)


# --- the network in C ----------------------------------------------------------------------


@needs_gcc
@pytest.mark.parametrize("arch,hidden,const_col", [("cfnn2", 34, None), ("cfnn1", 18, 4), ("ftdnn", 10, None)])
def test_c_network_matches_python(tmp_path, arch, hidden, const_col, rng):
    est = task_model(arch, hidden, const_col=const_col)
    m, _ = write_c(est, tmp_path, chain=False)
    f = ModelLib(tmp_path, m.n_in)
    # the self-test program: Python's vectors (10 % beyond the training ranges) compiled in
    assert xb.run_selftest(tmp_path) <= xc.NET_RTOL
    got = f(m.test_in)
    ref = m.test_out
    assert np.max(np.abs(got - ref)) / np.max(np.abs(ref)) <= 1e-5
    # real inputs of the task, through Estimator.predict (the fused float64 route)
    from _nn_synth import make_task

    X, _, seg = make_task(n_scenarios=3, samples=100, seed=5).arrays("test")
    X = X.astype(np.float32).astype(np.float64)
    taps = est.arch.delays
    if len(taps) > 1:  # delay-major taps, as margnet_forward takes them
        from margnet.nn.models import delay_embed

        Xin = delay_embed(X, seg, taps)
    else:
        Xin = X
    pred = est.predict(X, seg)
    rel = np.max(np.abs(f(Xin) - pred)) / np.max(np.abs(pred))
    assert rel <= 1e-5
    # and a wrong weight would be caught: the check is not vacuous
    bad = est.net.params["b1"].copy()
    est.net.params["b1"][0] += 1e-2
    assert np.max(np.abs(f(m.test_in) - xc._reference_forward(est, m.test_in.astype(float)))) > 1e-5
    est.net.params["b1"][:] = bad


@needs_gcc
@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="vector widths checked for x86-64 SSE")
@pytest.mark.parametrize("arch,hidden", [("cfnn2", 34), ("ftdnn", 10), ("cfnn1", 18)])
def test_gcc_O2_vectorises_every_loop_over_neurons(tmp_path, arch, hidden):
    est = task_model(arch, hidden, const_col=4)
    m, _ = write_c(est, tmp_path, chain=False)
    src = m.files[xc.MODEL_C]
    neuron_loops = sum(src.count(f"for (int i = 0; i < {w}; ++i)") for w in set(m.widths))
    p = subprocess.run(["gcc", *STRICT, *xb.PEDANTIC, "-fopt-info-vec-optimized", "-c", str(tmp_path / xc.MODEL_C),
                        f"-I{tmp_path}", "-o", str(tmp_path / "m.o")], capture_output=True, text=True, check=True)
    vectorised = {int(line.split(":")[1]) for line in p.stderr.splitlines() if "loop vectorized" in line}
    lines = src.splitlines()
    for w in set(m.widths):
        for k, line in enumerate(lines, start=1):
            if line.strip() == f"for (int i = 0; i < {w}; ++i) {{":
                assert k in vectorised, f"line {k}: {line.strip()} not vectorised"
    assert neuron_loops >= 2 * len(m.widths)


@needs_gcc
def test_logsig_matches_float64_within_float32_rounding(tmp_path):
    """margnet_logsig against 1 / (1 + exp(-z)) in double over z in [-86, 100] (4e7 points), and its limits."""
    (tmp_path / "ls.c").write_text("#include <math.h>\n#include <stdint.h>\n#include <stdio.h>\n#include <string.h>\n"
                                   + xs.template("model_logsig.c") + r"""
int main(void)
{
    double worst = 0.0, worst_libm = 0.0;
    for (long k = -17200000; k <= 20000000; ++k) {
        float z = (float)k * 5e-6f;
        double ref = 1.0 / (1.0 + exp(-(double)z));
        double e = fabs((double)margnet_logsig(z) - ref) / ref;
        double el = fabs((double)(1.0f / (1.0f + expf(-z))) - ref) / ref;
        worst = e > worst ? e : worst;
        worst_libm = el > worst_libm ? el : worst_libm;
    }
    printf("%.9g %.9g %.9g %.9g %.9g %d\n", worst, worst_libm, (double)margnet_logsig(1e30f),
           (double)margnet_logsig(-1e30f), (double)margnet_logsig(0.0f), isnan(margnet_logsig(NAN)) != 0);
    return 0;
}
""")
    xb.compile_c([tmp_path / "ls.c"], tmp_path / "ls", flags=("-Wno-double-promotion",))
    out = subprocess.run([str(tmp_path / "ls")], capture_output=True, text=True, check=True).stdout.split()
    worst, worst_libm, hi, lo, half, nan = (float(v) for v in out)
    assert worst < 2e-7 and worst <= 1.5 * worst_libm  # ~1 ulp, as float32 expf + add + divide
    assert (hi, half, nan) == (1.0, 0.5, 1.0) and 0.0 < lo < 2e-38


@needs_gcc
def test_model_code_has_no_globals_no_malloc_no_library_call(tmp_path):
    est = task_model("cfnn2", 12, const_col=0)
    write_c(est, tmp_path, chain=False)
    src = (tmp_path / xc.MODEL_C).read_text()
    assert "malloc" not in src and "double" not in src
    rep = xb.object_report(tmp_path, groups={"model": [xc.MODEL_C]})
    assert rep["mutable_globals"] == []
    assert rep["undefined"] == []  # margnet_logsig instead of expf; memcpy of 4 bytes is inlined
    assert rep["model"]["rodata"] >= 4 * est.n_params  # the weights are read-only data
    hdr = (tmp_path / xc.MODEL_H).read_text()
    for j, c in enumerate(ch.columns("AccGyrMagGRDeIMUf")):
        assert f"in[{j:3d}]  {c}" in hdr  # channel order documented
    assert "constant in training: ignored" in hdr.splitlines()[10]  # column 0 was dropped


def test_generation_is_deterministic():
    est = task_model("ftdnn", 6)
    a, b = xc.model_code(est), xc.model_code(est)
    assert a.files == b.files


def test_non_finite_weight_is_refused():
    est = task_model("cfnn1", 4)
    est.net.params["IW1"][0, 0] = np.nan
    with pytest.raises(ExportError, match="non-finite"):
        xc.model_code(est)


# --- the chain in C ------------------------------------------------------------------------

CHAIN_CASES = [
    ("AccGyrMagGRDeIMUf", "cfnn2", DatasetConfig()),
    ("AccGyrMagEKFeGRDqEKFaIMUf-MX", "cfnn1", DatasetConfig()),
    ("AccGyrMagGRDeIMUf", "ftdnn", DatasetConfig(rate_hz=50.0, imuf_window=10)),
    ("AccGyrMagGRDeGRDaIMUf", "cfnn2", DatasetConfig(antialias="butter")),
    ("GyrGRDeEKFqIMUf", "cfnn1", DatasetConfig(filter_config=FilterConfig(
        ekf=EKFConfig(mag_ref=(0.0, 20.0, -45.0), acc_noise=0.05), grd=GRDConfig(beta=0.2, legacy_c_field=True)))),
]


@needs_gcc
@pytest.mark.parametrize("spec,arch,cfg", CHAIN_CASES,
                         ids=["grd-block", "ekf-skip", "ftdnn-50Hz", "butter", "filter-config"])
def test_c_chain_matches_python_over_30_s(tmp_path, spec, arch, cfg):
    s = xch.ChainSettings(cfg, 1000.0, "test")
    est = chain_model(spec, arch, settings=s)
    _, c = write_c(est, tmp_path, s)
    r = xv.verify_chain(est, s, tmp_path, seconds=30.0)
    assert r["outputs"] == 30 * int(s.rate_hz)
    assert r["max_rel_err"] <= xch.CHAIN_RTOL
    assert r["state_bytes"] == c.state_bytes  # no padding: the printed size is the compiler's
    # every network input agrees with the dataset pipeline's channel (units: m/s2, rad, uT, m/s3)
    assert max(r["input_max_abs_err"].values()) < 2e-3
    assert set(r["input_max_abs_err"]) == set(ch.columns(spec))


@needs_gcc
def test_chain_output_cadence_and_held_samples(tmp_path):
    s = xch.ChainSettings(DatasetConfig(), 1000.0, "test")
    est = chain_model("AccGyrMagGRDeIMUf", settings=s)
    write_c(est, tmp_path, s)
    gyr, acc, mag = xv.check_scenario(5.0, 1000.0, seed=3)
    lib = xv.ChainLib(tmp_path, 16)
    try:
        out, _, flags = lib.run(gyr, acc, mag)
        # a new output at the last raw sample of every block of 10, nowhere else
        assert np.array_equal(np.flatnonzero(flags & 1), np.arange(9, 5000, 10))
        assert not np.any(flags & 2)
        # non-finite raw components: held at the last finite value, flagged, never NaN out
        g2, a2, m2 = gyr.copy(), acc.copy(), mag.copy()
        g2[1000:1003, 0] = np.nan
        a2[2000, :] = np.inf
        m2[3000:3050, 2] = np.nan
        out2, _, flags2 = lib.run(g2, a2, m2)
        assert np.all(np.isfinite(out2))
        assert set(np.flatnonzero(flags2 & 2)) == {1000, 1001, 1002, 2000, *range(3000, 3050)}
        # ... and the result is what Python gives on the held (zero-order-hold) sequence
        held = [x.copy() for x in (g2, a2, m2)]
        for x in held:
            for k in range(1, x.shape[0]):
                bad = ~np.isfinite(x[k])
                x[k, bad] = x[k - 1, bad]
        py, _ = xv.python_chain(est, s, *held)
        assert xv.compare(out2, py) <= xch.CHAIN_RTOL
        assert xv.compare(out2, out) > 1e-4  # the disturbed samples did change the outputs
    finally:
        lib.close()


def test_chain_refuses_channels_it_cannot_compute():
    s = xch.ChainSettings(DatasetConfig(), 1000.0, "test")
    for spec, what in (("AccGyrMagVQFeIMUf", "VQF"), ("AccGyrMagANGeIMUf", "ground truth")):
        est = task_model("cfnn1", 3)
        est.spec, est.columns = spec, ch.columns(spec)
        with pytest.raises(ExportError, match=what):
            xch.chain_code(est, xc.model_code(est), s)


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc not installed (Debian: apt-get install gcc-arm-none-eabi)")
def test_cortex_m4_build_single_precision_only(tmp_path):
    s = xch.ChainSettings(DatasetConfig(), 1000.0, "test")
    est = chain_model("AccGyrMagGRDeEKFqIMUf", settings=s)
    write_c(est, tmp_path, s)
    rep = xb.object_report(tmp_path, shutil.which("arm-none-eabi-gcc"), xb.PEDANTIC + xb.CORTEX_M4)
    assert rep["double_helpers"] == []  # no software double arithmetic on the single-precision FPU
    assert rep["mutable_globals"] == []
    assert rep["model"]["rodata"] >= 4 * est.n_params
    assert rep["chain"]["text"] > 0
    assert not {"malloc", "free", "calloc"} & set(rep["undefined"])


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc not installed (Debian: apt-get install gcc-arm-none-eabi)")
def test_cortex_m4_forward_instructions_and_cycles(tmp_path):
    arm = shutil.which("arm-none-eabi-gcc")
    rows = []
    for arch, hidden in (("cfnn1", 8), ("cfnn1", 18), ("ftdnn", 10), ("cfnn2", 15), ("cfnn2", 34)):
        est = task_model(arch, hidden, const_col=3 if arch == "cfnn1" else None)
        m, _ = write_c(est, tmp_path / f"{arch}{hidden}", chain=False)
        c = xb.m4_forward_cost(tmp_path / f"{arch}{hidden}", arm)
        assert 0 < c["static_instructions"] < c["instructions"] < c["cycles"] and c["calls"] == 0
        # a multiply-add costs at least its vmul + vadd and a weight load: more than 1 cycle per FLOP
        assert m.flops_executed < c["cycles"] < 8 * m.flops_executed
        rows.append((m.flops_executed, c["instructions"], c["cycles"]))
    rows.sort()
    assert [r[1] for r in rows] == sorted(r[1] for r in rows)  # grows with the network
    assert [r[2] for r in rows] == sorted(r[2] for r in rows)
    assert rows[-1][2] > 5 * rows[0][2]  # CFNN2H34 against CFNN1H8
    # the plain loops call libm's expf once per neuron (and memcpy for the bias): callees not counted
    est = task_model("cfnn2", 15)
    xb.write_files(xc.model_code(est, vectorised=False).files, tmp_path / "plain")
    assert xb.m4_forward_cost(tmp_path / "plain", arm)["calls"] >= 2 * 15


# --- end to end: dataset file -> trained model -> export CLI -----------------------------------


def _db_scenario(name, seconds, seed):
    rec, q, a = synthetic_marg(int(seconds * 1000), 1000.0, seed, rate_amp_rads=0.5, acc_amp_mps2=1.0,
                               q0_wxyz=[1.0, 0, 0, 0])
    return synthetic_scenario(name, rec, q, a)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 3-scenario database, its dataset (Butterworth, 100 Hz, GRD only) and a CFNN2 trained 3 epochs on it."""
    from margnet.dataset import Dataset
    from margnet.nn import FastConfig, TrainConfig, fit

    d = tmp_path_factory.mktemp("e2e")
    write_database(d / "db.h5", [_db_scenario(f"{i:03d}_syn", s, i) for i, s in enumerate((30, 4, 4))],
                   config={"test": True}, seed=0, earth_field_uT=(0.0, 21.0, -44.0))
    cfg = DatasetConfig(rate_hz=100.0, antialias="butter", filters=["GRD"], imuf_window=10)
    build_dataset(d / "db.h5", d / "ds.h5", cfg)
    ds = Dataset.open(d / "ds.h5")
    spec = "AccGyrMagGRDeIMUf"
    tcfg = TrainConfig(arch="cfnn2", hidden=6, fast=FastConfig(epochs=3))
    est, _ = fit(ds.arrays(spec, "all"), None, tcfg, seed=0, spec=spec, columns=ch.columns(spec),
                 dataset={"path": str(d / "ds.h5")})
    est.save(d / "model.safetensors")
    return d, ds, est


@needs_gcc
def test_chain_reproduces_the_dataset_file(trained, tmp_path):
    d, ds, est = trained
    s = xch.settings_for(est)  # found through the model's dataset record
    assert (s.factor, s.dataset.antialias, s.dataset.imuf_window) == (10, "butter", 10)
    write_c(est, tmp_path, s)
    from margnet.io.database import open_database

    with open_database(d / "db.h5") as db:
        scn = db.load("000_syn")
    lib = xv.ChainLib(tmp_path, 16)
    try:
        out, inputs, _ = lib.run(scn.marg.gyr_rads, scn.marg.acc_mps2, scn.marg.mag_uT)
    finally:
        lib.close()
    X, _, _ = ds.arrays(est.spec, ["000_syn"])  # what the network saw in training
    assert inputs.shape == X.shape == (3000, 16)
    assert np.max(np.abs(inputs - X), axis=0).max() < 2e-3
    assert xv.compare(out, est.predict(X)) <= xch.CHAIN_RTOL


@needs_gcc
def test_export_cli(trained, tmp_path, capsys):
    d, _, est = trained
    out = tmp_path / "c"
    rc = main(["export", str(d / "model.safetensors"), "--c", str(out), "--onnx", str(tmp_path / "m.onnx"),
               "--json", str(tmp_path / "s.json"), "--iterations", "2000", "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0, text
    lines = dict(line.split(" ", 1) for line in text.splitlines() if " " in line)
    assert int(lines["parameters"]) == est.n_params
    assert int(lines["weight_bytes"]) == 4 * est.n_params
    assert int(lines["flops"]) == xc.model_code(est).flops
    assert int(lines["state_bytes"]) == int(lines["chain_state_bytes_compiled"])
    assert float(lines["chain_max_rel_err"]) <= 1e-4 and float(lines["onnx_max_rel_err"]) <= 1e-6
    assert float(lines["forward_ns"]) > 0 and float(lines["ekf_ns"]) > 0
    for f in (xc.MODEL_H, xc.MODEL_C, xch.CHAIN_H, xch.CHAIN_C, xch.FILTERS_H, xch.FILTERS_C):
        assert (out / f).is_file()
    summ = json.loads((tmp_path / "s.json").read_text())
    assert summ["chain"]["settings_source"].startswith("dataset")
    assert summ["chain"]["decimation"] == 10 and summ["host_objects"]["mutable_globals"] == []


def test_export_cli_errors(trained, tmp_path, capsys):
    d, _, est = trained
    assert main(["export", str(tmp_path / "nope.safetensors"), "--c", str(tmp_path / "c")]) == 2
    assert "model file not found" in capsys.readouterr().err
    est2 = task_model("cfnn1", 3)
    est2.spec, est2.columns = "AccGyrMagVQFeIMUf", ch.columns("AccGyrMagVQFeIMUf")
    est2.save(tmp_path / "vqf.safetensors")
    assert main(["export", str(tmp_path / "vqf.safetensors"), "--c", str(tmp_path / "c"), "--no-verify",
                 "--no-bench"]) == 2
    err = capsys.readouterr().err
    assert "VQFe" in err and "--no-chain" in err and len(err.strip().splitlines()) == 1
    assert main(["export", str(tmp_path / "vqf.safetensors"), "--c", str(tmp_path / "c2"), "--no-chain",
                 "--no-verify", "--no-bench", "--quiet"]) == 0
    assert (tmp_path / "c2" / xc.MODEL_C).is_file() and not (tmp_path / "c2" / xch.CHAIN_C).exists()
    capsys.readouterr()
    if shutil.which("gcc"):  # without the chain the EKF is still timed in the same build
        assert main(["export", str(tmp_path / "vqf.safetensors"), "--c", str(tmp_path / "c3"), "--no-chain",
                     "--iterations", "1000", "--quiet"]) == 0
        keys = {line.split(" ")[0] for line in capsys.readouterr().out.splitlines()}
        assert {"forward_ns", "ekf_ns", "grd_ns", "selftest_max_rel_err"} <= keys and "chain_raw_ns" not in keys
        assert not (tmp_path / "c3" / xch.FILTERS_C).exists()
