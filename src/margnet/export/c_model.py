"""C99 export of a trained network: ``margnet_model.h`` / ``margnet_model.c`` (paper §4).

``void margnet_forward(const float in[MARGNET_N_IN], float out[MARGNET_N_OUT])``: ``in`` is
raw channels in the model's column order (SI units, delay-major for the FTDNN: ``MARGNET_N_TAPS``
samples ``[x(t), x(t-1), ...]``), ``out`` is m/s^2, world ENU. Input scaling
(``removeconstantrows`` + ``mapminmax``) and output reverse scaling are written out as the
model file defines them (:mod:`margnet.nn.modelfile`); weights are ``static const float``;
activations stay on the stack; no allocation, no global state, only ``expf`` from libm.

FLOPs are counted from the emitted source (:func:`margnet.export.flops.count_flops`).
:func:`model_code` also returns the self-test vectors that ``margnet_selftest.c`` checks.
Text: ``templates/margnet_model.h``, ``margnet_model.c``, ``margnet_selftest.c``; the layer
loops are emitted here, line by line, from the weights' shapes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from margnet.core.provenance import code_version
from margnet.export.csource import ExportError, c_array, flit, render
from margnet.export.flops import count_flops
from margnet.features import channels as ch
from margnet.nn.estimator import Estimator
from margnet.nn.flops import flops_per_sample
from margnet.nn.models import layer_sources

MODEL_H = "margnet_model.h"
MODEL_C = "margnet_model.c"
SELFTEST_C = "margnet_selftest.c"

#: Relative tolerance of the C network against Python (max |c - py| / max |py|), float32.
NET_RTOL = 1e-5
#: Paper figures for CFNN2H34 on 16 inputs (§4).
PAPER = {"parameters": 2567, "flops": 5449, "weight_bytes": 10300, "ekf_speedup": 0.20}

# one-line descriptions of the channel tokens, for the header's channel table
TOKEN_DOC = {
    "Acc": "accelerometer, body FLU", "Gyr": "gyroscope, body FLU", "Mag": "magnetometer, body FLU",
    "EKFe": "EKF Euler ZYX [roll, pitch, yaw]", "GRDe": "GRD Euler ZYX [roll, pitch, yaw]",
    "VQFe": "VQF Euler ZYX", "ANGe": "true Euler ZYX", "EKFq": "EKF quaternion body->ENU, w >= 0",
    "GRDq": "GRD quaternion body->ENU, w >= 0", "VQFq": "VQF quaternion", "ANGq": "true quaternion",
    "EKFa": "EKF external acceleration, world ENU (eq. 7)", "GRDa": "GRD external acceleration, world ENU",
    "VQFa": "VQF external acceleration", "IMUf": "IMU features (Table 5)",
}


# --- the generated network -----------------------------------------------------------------


@dataclass
class CModel:
    """Generated network sources and their figures.

    Attributes
    ----------
    files : file name -> text (``margnet_model.h``, ``margnet_model.c``, ``margnet_selftest.c``)
    n_ch, n_taps, n_in : raw channels, delay taps, ``n_ch * n_taps`` (``MARGNET_N_IN``)
    parameters : weights + biases; weight_bytes : ``4 * parameters`` (float32)
    const_bytes : every ``static const`` byte of ``margnet_model.c`` (weights, scaling, keep table)
    flops : counted from ``margnet_forward`` (:func:`margnet.export.flops.count_flops`)
    flops_paper, flops_lean : :func:`margnet.nn.flops_per_sample` in its two conventions
    test_in, test_out : self-test vectors (float32 inputs (K, n_in), float64 Python outputs (K, 3))
    """

    files: dict[str, str]
    n_ch: int
    n_taps: int
    n_in: int
    parameters: int
    weight_bytes: int
    const_bytes: int
    flops: int
    flops_paper: int
    flops_lean: int
    stack_bytes: int
    test_in: np.ndarray
    test_out: np.ndarray
    columns: list[str] = field(default_factory=list)


def _columns(est: Estimator) -> list[str]:
    if est.columns is not None:
        return list(est.columns)
    if est.spec:
        return ch.columns(est.spec)
    return [f"x{i}" for i in range(est.n_in)]


def _channel_table(est: Estimator, cols: list[str]) -> list[str]:
    """Header comment lines: one per element of ``in``, with unit and meaning."""
    lines = []
    taps = est.arch.delays
    kept = set(int(k) for k in est.in_scale.keep)
    for t, d in enumerate(taps):
        for j, c in enumerate(cols):
            tok = ch.COLUMN_INDEX.get(c, (None, 0))[0]
            unit = ch.UNITS.get(tok, "?") if tok else "?"
            if tok == "IMUf":
                unit = unit.split(",")[ch.TOKENS["IMUf"].index(c)]
            what = TOKEN_DOC.get(tok, "")
            when = "x(t)" if d == 0 else f"x(t-{d})"
            note = "" if j in kept else "  (constant in training: ignored)"
            lines.append(f" *   in[{t * len(cols) + j:3d}]  {c:<9s} {unit:<6s} {when:<7s} {what}{note}")
    return lines


def _test_vectors(est: Estimator, k: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Inputs spread over the training range of every channel (float32) and Python's float64 outputs."""
    rng = np.random.default_rng(seed)
    s = est.in_scale
    n_ch, taps = est.n_in, len(est.arch.delays)
    lo = np.zeros(n_ch)
    hi = np.ones(n_ch)
    lo[s.keep], hi[s.keep] = s.xmin, s.xmax
    if s.enabled is False:
        lo[:], hi[:] = -1.0, 1.0
    # 10 % beyond the range on both sides: extrapolation must match too
    span = hi - lo
    X = rng.uniform(lo - 0.1 * span, hi + 0.1 * span, size=(k * taps, n_ch)).astype(np.float32)
    # rows t*taps .. t*taps+taps-1 are the taps of vector t; x(t) first
    Xin = X.reshape(k, taps * n_ch)
    ref = _reference_forward(est, Xin.astype(np.float64))
    return Xin, ref


def _reference_forward(est: Estimator, Xin: np.ndarray) -> np.ndarray:
    """Python forward (float64, explicit scale -> network -> unscale) on delay-major ``in`` rows."""
    n_ch, taps = est.n_in, len(est.arch.delays)
    X = Xin.reshape(-1, n_ch)
    U = est.in_scale.apply(X).reshape(Xin.shape[0], taps * est.in_scale.n_kept)
    return est.out_scale.reverse(est.net.forward(U))


def model_code(est: Estimator, n_vectors: int = 64, seed: int = 0, source: str | None = None,
               transposed: bool = True) -> CModel:
    """Generate the C99 network for ``est`` (see the module docstring).

    Parameters
    ----------
    est : the trained model (any of CFNN1 / CFNN2 / FTDNN)
    n_vectors : number of self-test vectors
    seed : seed of the self-test inputs
    source : model file name recorded in the header comment
    transposed : store weight matrices transposed (``margnet_IW1_T[j][i]``), so that the inner
        loop over neurons reads consecutive floats (SIMD on a host; no effect on the result)
    """
    net, s_in, s_out = est.net, est.in_scale, est.out_scale
    arch = net.arch
    cols = _columns(est)
    if len(cols) != est.n_in:
        raise ExportError(f"model lists {len(cols)} columns for {est.n_in} inputs")
    n_ch, taps = est.n_in, len(arch.delays)
    nk = s_in.n_kept
    nu = nk * taps
    n_in = n_ch * taps
    L = net.n_layers
    sizes = [*arch.hidden, net.n_out]
    P = net.params
    for k, v in P.items():
        if not np.all(np.isfinite(v)):
            raise ExportError(f"tensor {k} holds non-finite values")

    label = f"{arch.label}{'' if arch.name != 'ftdnn' else f' (taps {list(arch.delays)})'}"
    ver = code_version()
    header = render(MODEL_H, label=label, version=ver, source=source or "a margnet model",
                    spec=est.spec or "unknown", channel_table=_channel_table(est, cols), n_ch=n_ch, n_taps=taps,
                    n_in=n_in, n_out=net.n_out, n_params=net.n_params)

    consts: list[str] = []
    const_bytes = 0

    def emit(name, a, ctype="float"):
        nonlocal const_bytes
        consts.append(c_array(name, a, ctype))
        const_bytes += 4 * int(np.asarray(a).size)

    if s_in.enabled:
        if nk != n_ch:
            emit("margnet_keep", np.asarray(s_in.keep, dtype=np.int64), "int")
        emit("margnet_in_xmin", s_in.xmin)
        emit("margnet_in_gain", s_in.gain)
        consts.append(f"static const float margnet_in_ymin = {flit(s_in.ymin)};\n")
        const_bytes += 4
    if s_out.enabled:
        emit("margnet_out_xmin", s_out.xmin)
        emit("margnet_out_inv_gain", 1.0 / s_out.gain)
        consts.append(f"static const float margnet_out_ymin = {flit(s_out.ymin)};\n")
        const_bytes += 4
    for name in net.shapes:
        if transposed and not name.startswith("b"):
            emit(f"margnet_{name}_T", P[name].T)
        else:
            emit(f"margnet_{name}", P[name])

    body = ["void margnet_forward(const float in[MARGNET_N_IN], float out[MARGNET_N_OUT])", "{"]
    body.append(f"    float u[{nu}];  /* scaled network inputs: kept channels x taps */")
    for m in range(1, L):
        body.append(f"    float a{m}[{sizes[m - 1]}];  /* layer {m} activations (logsig) */")
    body.append("")
    # input processing: removeconstantrows + mapminmax, per tap
    src = "in[t * MARGNET_N_CH + margnet_keep[j]]" if (s_in.enabled and nk != n_ch) else "in[t * MARGNET_N_CH + j]"
    if s_in.enabled:
        rhs = f"({src} - margnet_in_xmin[j]) * margnet_in_gain[j] + margnet_in_ymin"
        body.append("    /* mapminmax: u = (x - xmin) * (ymax - ymin) / (xmax - xmin) + ymin */")
    else:
        rhs = src
        body.append("    /* no input scaling (model trained with scaling disabled) */")
    body += [f"    for (int t = 0; t < {taps}; ++t) {{",
             f"        for (int j = 0; j < {nk}; ++j) {{",
             f"            u[t * {nk} + j] = {rhs};",
             "        }", "    }"]
    for m in range(1, L + 1):
        has_in, prev = layer_sources(arch, m)
        S = sizes[m - 1]
        kind = "logsig" if m < L else "linear output"
        acc = f"a{m}" if m < L else "y"
        if m == L:
            body.append(f"    float y[{S}];  /* output layer sums */")
        body.append(f"    /* layer {m} ({kind}): z = b{m}"
                    + (f" + IW{m} u" if has_in else "") + "".join(f" + LW{m}_{l} a{l}" for l in prev)
                    + "; source by source, so that the sums of the neurons are independent of each other"
                    " (each neuron still adds its terms in order) */")
        body += [f"    for (int i = 0; i < {S}; ++i) {{", f"        {acc}[i] = margnet_b{m}[i];", "    }"]
        srcs = ([(f"margnet_IW{m}", "u", nu)] if has_in else []) + \
            [(f"margnet_LW{m}_{l}", f"a{l}", sizes[l - 1]) for l in prev]
        for W, v, n in srcs:
            if transposed:
                wij = f"{W}_T[j][i]"
            else:
                wij = f"{W}[i][j]"
            body += [f"    for (int j = 0; j < {n}; ++j) {{",
                     f"        for (int i = 0; i < {S}; ++i) {{",
                     f"            {acc}[i] += {wij} * {v}[j];", "        }", "    }"]
        body.append(f"    for (int i = 0; i < {S}; ++i) {{")
        if m < L:
            body.append(f"        a{m}[i] = 1.0f / (1.0f + expf(-a{m}[i]));")
        elif s_out.enabled:
            body.append("        /* reverse mapminmax: out = (y - ymin) * (xmax - xmin) / (ymax - ymin) + xmin */")
            body.append("        out[i] = (y[i] - margnet_out_ymin) * margnet_out_inv_gain[i] + margnet_out_xmin[i];")
        else:
            body.append("        out[i] = y[i];")
        body.append("    }")
    body.append("}")

    source_c = render(MODEL_C, label=label, version=ver, constants=[c.rstrip("\n") for c in consts], forward=body)
    test_in, test_out = _test_vectors(est, n_vectors, seed)
    files = {MODEL_H: header, MODEL_C: source_c, SELFTEST_C: _selftest_source(test_in, test_out)}
    flops = count_flops(source_c, "margnet_forward")
    stack = 4 * (nu + sum(arch.hidden) + net.n_out)  # u, the activations and the output sums
    return CModel(files=files, n_ch=n_ch, n_taps=taps, n_in=n_in, parameters=net.n_params,
                  weight_bytes=4 * net.n_params, const_bytes=const_bytes, flops=flops,
                  flops_paper=flops_per_sample(arch, nk, net.n_out, s_in.enabled, "paper"),
                  flops_lean=flops_per_sample(arch, nk, net.n_out, s_in.enabled, "lean"),
                  stack_bytes=stack, test_in=test_in, test_out=test_out, columns=cols)


def _selftest_source(test_in: np.ndarray, test_out: np.ndarray) -> str:
    """A stand-alone C99 program: runs margnet_forward on Python's vectors, prints the error, exit 1 if too big."""
    return render(SELFTEST_C, n_vectors=test_in.shape[0], rtol=f"{NET_RTOL:g}", rtol_literal=repr(NET_RTOL),
                  test_in=c_array("test_in", test_in, per_line=6).rstrip("\n"),
                  test_out=c_array("test_out", test_out, "double", per_line=4).rstrip("\n"))
