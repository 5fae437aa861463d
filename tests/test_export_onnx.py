"""ONNX export checked with onnxruntime against the Python network."""

from __future__ import annotations

import hashlib

import numpy as np
import onnx
import onnxruntime as ort
import pytest

from _export_models import task_model
from _nn_synth import make_task
from margnet.cli import main
from margnet.export import c_model as xc
from margnet.export import onnx as xo
from margnet.nn.models import delay_embed

CASES = [("cfnn2", 34, None), ("cfnn1", 18, 7), ("ftdnn", 10, None)]


@pytest.mark.parametrize("arch,hidden,const_col", CASES)
def test_onnx_matches_python(tmp_path, arch, hidden, const_col):
    est = task_model(arch, hidden, const_col=const_col)
    X = xc.model_code(est, n_vectors=2000).test_in  # spread over (and 10 % beyond) the training ranges
    p32 = xo.write_onnx(est, tmp_path / "m32.onnx")
    p64 = xo.write_onnx(est, tmp_path / "m64.onnx", "float64")
    assert xo.check_onnx(est, p32, X) <= 1e-6
    assert xo.check_onnx(est, p64, X) <= 1e-12
    # the task's own inputs through Estimator.predict (fused weights), batch of any size
    Xt, _, seg = make_task(n_scenarios=3, samples=100, seed=9).arrays("test")
    Xin = delay_embed(Xt, seg, est.arch.delays)
    sess = ort.InferenceSession(str(p64), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"in": Xin})[0]
    assert got.shape == (Xt.shape[0], 3)
    np.testing.assert_allclose(got, est.predict(Xt, seg), rtol=0, atol=1e-12 * np.abs(got).max())
    one = sess.run(None, {"in": Xin[:1]})[0]
    np.testing.assert_allclose(one, got[:1], rtol=1e-14, atol=0)


def test_onnx_graph_is_valid_deterministic_and_described(tmp_path):
    est = task_model("cfnn2", 8, const_col=2)
    a = xo.write_onnx(est, tmp_path / "a.onnx")
    b = xo.write_onnx(est, tmp_path / "b.onnx")
    assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()
    m = onnx.load(str(a))
    onnx.checker.check_model(m, full_check=True)
    props = {p.key: p.value for p in m.metadata_props}
    assert props["spec"] == "AccGyrMagGRDeIMUf" and props["parameters"] == str(est.n_params)
    assert props["columns"].split(",")[0] == "AX"
    ops = [n.op_type for n in m.graph.node]
    assert ops.count("Sigmoid") == 2 and "Gather" in ops  # two logsig layers, the dropped column
    assert m.opset_import[0].version == xo.OPSET
    # weights stored once: the initializers hold exactly the parameters plus the scaling constants
    n_w = sum(int(np.prod(t.dims)) for t in m.graph.initializer if t.name.startswith(("IW", "LW", "b")))
    assert n_w == est.n_params


def test_onnx_wrong_graph_is_caught(tmp_path):
    est = task_model("cfnn1", 6)
    p = xo.write_onnx(est, tmp_path / "m.onnx")
    X = xc.model_code(est).test_in
    est.net.params["LW2_1"][1, 2] += 1e-3  # Python model changes, the file does not
    assert xo.check_onnx(est, p, X) > 1e-6


def test_onnx_cli(tmp_path, capsys):
    est = task_model("ftdnn", 5)
    est.save(tmp_path / "m.safetensors")
    assert main(["export", str(tmp_path / "m.safetensors"), "--onnx", str(tmp_path / "m.onnx"), "--quiet"]) == 0
    out = capsys.readouterr().out
    lines = dict(line.split(" ", 1) for line in out.splitlines() if " " in line)
    assert int(lines["parameters"]) == est.n_params and float(lines["onnx_max_rel_err"]) <= 1e-6
    assert (tmp_path / "m.onnx").is_file()
    assert main(["export", str(tmp_path / "m.safetensors"), "--onnx", str(tmp_path / "m.onnx"),
                 "--onnx-dtype", "float16"]) == 2
    capsys.readouterr()
    (tmp_path / "bad.safetensors").write_bytes(b"not a model")
    assert main(["export", str(tmp_path / "bad.safetensors"), "--onnx", str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert "bad.safetensors" in err and not (tmp_path / "x.onnx").exists()
