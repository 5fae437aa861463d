"""ONNX export of a trained network, checked with onnxruntime.

The graph is built with the ``onnx.helper`` API straight from the model file's arrays,
not with ``torch.onnx``: the network is a handful of MatMul / Add / Sigmoid nodes, so the
helper API gives exactly the graph of :mod:`margnet.nn.modelfile` (scaling included)
with no torch import and no tracing, and the same model gives the same bytes.

Graph (opset :data:`OPSET`)::

    in  [N, n_ch * n_taps]   raw channels, delay-major (as the C export's margnet_forward)
    u   = (Gather(in, kept columns) - xmin) * gain + ymin          mapminmax (+ removeconstantrows)
    a_m = Sigmoid(u @ IW_m^T + sum_l a_l @ LW_m_l^T + b_m)           logsig = Sigmoid
    y   = u @ IW_L^T + sum_l a_l @ LW_L_l^T + b_L                    linear output layer
    out = (y - ymin) * inv_gain + xmin   [N, 3]                      m/s^2, world ENU

``dtype="float32"`` (default, what an inference runtime uses) or ``"float64"``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from margnet.core.provenance import atomic_path, code_version
from margnet.export.c_model import _reference_forward
from margnet.export.csource import ExportError
from margnet.nn.estimator import Estimator
from margnet.nn.models import layer_sources

#: ONNX operator set of the exported graph (every node used exists unchanged since opset 13).
OPSET = 17
#: Relative tolerance of onnxruntime against Python (max |onnx - py| / max |py|).
ONNX_RTOL = 1e-6


def onnx_model(est: Estimator, dtype: str = "float32"):
    """The network of ``est`` as an ``onnx.ModelProto`` (checked with ``onnx.checker``)."""
    import onnx  # lazy: heavy, only the ONNX export needs it
    from onnx import TensorProto, helper, numpy_helper  # lazy: heavy, only the ONNX export needs it

    if dtype not in ("float32", "float64"):
        raise ExportError(f"ONNX dtype must be float32 or float64, got {dtype!r}")
    np_t = np.float32 if dtype == "float32" else np.float64
    elem = TensorProto.FLOAT if dtype == "float32" else TensorProto.DOUBLE
    net, s_in, s_out = est.net, est.in_scale, est.out_scale
    arch = net.arch
    n_ch, taps = est.n_in, len(arch.delays)
    n_in = n_ch * taps
    inits, nodes = [], []

    def const(name: str, value) -> str:
        inits.append(numpy_helper.from_array(np.asarray(value, dtype=np_t), name))
        return name

    def node(op: str, ins: list[str], out: str, **attrs) -> str:
        nodes.append(helper.make_node(op, ins, [out], name=out, **attrs))
        return out

    # removeconstantrows over every tap: one Gather of the kept columns of the flat input
    idx = np.concatenate([t * n_ch + np.asarray(s_in.keep, dtype=np.int64) for t in range(taps)])
    u = "in"
    if idx.size != n_in or np.any(idx != np.arange(n_in)):
        inits.append(numpy_helper.from_array(idx, "keep_index"))
        u = node("Gather", ["in", "keep_index"], "in_kept", axis=1)
    if s_in.enabled:
        u = node("Sub", [u, const("in_xmin", np.tile(s_in.xmin, taps))], "in_shift")
        u = node("Mul", [u, const("in_gain", np.tile(s_in.gain, taps))], "in_scaled")
        u = node("Add", [u, const("in_ymin", np.array(s_in.ymin))], "u")
    acts: dict[int, str] = {}
    L = net.n_layers
    for m in range(1, L + 1):
        has_in, prev = layer_sources(arch, m)
        terms = []
        if has_in:
            terms.append(node("MatMul", [u, const(f"IW{m}_T", net.params[f"IW{m}"].T)], f"z{m}_in"))
        for l in prev:
            terms.append(node("MatMul", [acts[l], const(f"LW{m}_{l}_T", net.params[f"LW{m}_{l}"].T)],
                              f"z{m}_from{l}"))
        z = terms[0]
        for k, t in enumerate(terms[1:]):
            z = node("Add", [z, t], f"z{m}_sum{k}")
        z = node("Add", [z, const(f"b{m}", net.params[f"b{m}"])], f"z{m}")
        if m < L:
            acts[m] = node("Sigmoid", [z], f"a{m}")
        else:
            y = z
    if s_out.enabled:
        y = node("Sub", [y, const("out_ymin", np.array(s_out.ymin))], "out_shift")
        y = node("Mul", [y, const("out_inv_gain", 1.0 / s_out.gain)], "out_scaled")
        y = node("Add", [y, const("out_xmin", s_out.xmin)], "out")
    else:
        y = node("Identity", [y], "out")
    graph = helper.make_graph(
        nodes, f"margnet_{arch.label}",
        [helper.make_tensor_value_info("in", elem, ["N", n_in])],
        [helper.make_tensor_value_info("out", elem, ["N", net.n_out])],
        initializer=inits,
        doc_string=f"{arch.label} on {est.spec or 'unknown spec'}: raw channels (delay-major) -> "
                   "external acceleration m/s^2 world ENU",
    )
    model = helper.make_model(graph, producer_name="margnet", producer_version=code_version(),
                              opset_imports=[helper.make_opsetid("", OPSET)])
    # the oldest IR version that carries this opset, so older runtimes load it too
    model.ir_version = 8
    cols = est.columns or []
    helper.set_model_props(model, {
        "spec": est.spec or "", "columns": ",".join(cols), "n_taps": str(taps), "arch": arch.label,
        "parameters": str(net.n_params), "output": "acceleration m/s2 world ENU [X, Y, Z]",
        "code_version": code_version(),
    })
    try:
        onnx.checker.check_model(model, full_check=True)
    except Exception as e:  # onnx raises ValidationError and friends
        raise ExportError(f"generated ONNX graph does not validate: {str(e).splitlines()[0]}") from None
    return model


def write_onnx(est: Estimator, path: str | Path, dtype: str = "float32") -> Path:
    """Write the ONNX file atomically; returns its path."""
    model = onnx_model(est, dtype)
    data = model.SerializeToString(deterministic=True)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def check_onnx(est: Estimator, path: str | Path, X: np.ndarray) -> float:
    """onnxruntime on delay-major inputs ``X`` (K, n_in) against Python (float64); returns the relative error.

    The error is ``max |onnx - py| / max |py|`` over all rows and outputs; the inputs are
    rounded to the graph's dtype first, so only the arithmetic is compared.
    """
    import onnxruntime as ort  # lazy: heavy, only the ONNX check needs it

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    dt = np.float32 if inp.type == "tensor(float)" else np.float64
    Xd = np.ascontiguousarray(X, dtype=dt)
    got = sess.run(None, {inp.name: Xd})[0].astype(np.float64)
    ref = _reference_forward(est, Xd.astype(np.float64))
    scale = float(np.max(np.abs(ref)))
    return float(np.max(np.abs(got - ref)) / scale)
