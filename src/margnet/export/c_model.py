"""C99 export of a trained network: ``margnet_model.h`` / ``margnet_model.c`` (paper §4).

``void margnet_forward(const float in[MARGNET_N_IN], float out[MARGNET_N_OUT])``: ``in`` is
raw channels in the model's column order (SI units, delay-major for the FTDNN: ``MARGNET_N_TAPS``
samples ``[x(t), x(t-1), ...]``), ``out`` is m/s^2, world ENU. Input scaling
(``removeconstantrows`` + ``mapminmax``) and output reverse scaling are written out as the
model file defines them (:mod:`margnet.nn.modelfile`); weights are ``static const float``;
activations stay on the stack; no allocation, no global state, no library call.

The exported loops are written for gcc's vectoriser at plain ``-O2``: every layer's neuron count is
padded with zero-weight lanes to a multiple of :data:`LANES`, each statement adds :data:`UNROLL`
source terms to all lanes (weights stored transposed, ``margnet_IW1_T[j][i]``, so the lanes are
consecutive floats), and the logistic is ``margnet_logsig`` (``templates/model_logsig.c``: a
polynomial exp with bit operations, no libm call in the loop). Each neuron still adds bias, then
its terms in the model file's order, as the plain loops (``vectorised=False``, libm ``expf``) do.

FLOPs are counted from the emitted source (:func:`margnet.export.flops.count_flops`).
:func:`model_code` also returns the self-test vectors that ``margnet_selftest.c`` checks.
Text: ``templates/margnet_model.h``, ``margnet_model.c``, ``margnet_selftest.c``; the layer
loops are emitted here, line by line, from the weights' shapes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from margnet.core.provenance import code_version
from margnet.export.csource import ExportError, c_array, flit, render, render_lines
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
    flops : counted from ``margnet_forward`` (:func:`margnet.export.flops.count_flops`) in its plain
        (scalar, unpadded) form: the network's arithmetic
    flops_executed : counted from the exported ``margnet_forward``: zero-weight lanes included
    flops_paper, flops_lean : :func:`margnet.nn.flops_per_sample` in its two conventions
    test_in, test_out : self-test vectors (float32 inputs (K, n_in), float64 Python outputs (K, 3))
    widths : neurons per layer as computed (padded to :data:`LANES` when ``vectorised``)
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
    flops_executed: int = 0
    widths: list[int] = field(default_factory=list)
    vectorised: bool = True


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


#: Neuron counts are padded with zero-weight lanes to a multiple of this (4 floats: one SSE / NEON
#: vector), so that every loop over a layer's neurons has a trip count the vectoriser of gcc -O2
#: (the "very cheap" cost model: no epilogue loop, no versioning) accepts.
LANES = 4
#: Source terms added per statement of the vectorised forward pass (``z = z + w_j x_j + w_j+1 x_j+1
#: + ...``, left to right: the order of a plain per-neuron dot product), 4 sums per load/store of ``z``.
UNROLL = 4


def _padded(n: int) -> int:
    return -(-n // LANES) * LANES


def _layer_terms(m: int, arch, sizes: list[int], nu: int) -> list[tuple[str, str, int]]:
    """Sources of layer ``m``: (weight name, source vector, its length), in the model file's order."""
    has_in, prev = layer_sources(arch, m)
    return ([(f"margnet_IW{m}", "u", nu)] if has_in else []) + \
        [(f"margnet_LW{m}_{l}", f"a{l}", sizes[l - 1]) for l in prev]


def _scalar_layer(m: int, S: int, acc: str, srcs) -> list[str]:
    """One layer as the plain loops: bias, then source by source ``a[i] += W_T[j][i] * v[j]``."""
    body = [f"    for (int i = 0; i < {S}; ++i) {{", f"        {acc}[i] = margnet_b{m}[i];", "    }"]
    for W, v, n in srcs:
        body += [f"    for (int j = 0; j < {n}; ++j) {{", f"        for (int i = 0; i < {S}; ++i) {{",
                 f"            {acc}[i] += {W}_T[j][i] * {v}[j];", "        }", "    }"]
    return body


def _vector_layers(arch, sizes: list[int], width: list[int], nu: int) -> list[str]:
    """All layers in statements of :data:`UNROLL` source terms over every (padded) neuron, source by
    source as each becomes available: the terms of ``u`` for every layer, then ``a1``'s logsig and its
    terms for every later layer, and so on. Each neuron still adds its bias, then its terms in the model
    file's order; the output layer's short sums (one vector: a chain of dependent additions) are
    interleaved with the wide hidden layer instead of waiting for it."""
    L = len(sizes)
    body: list[str] = []
    started: set[int] = set()

    def name(m: int) -> str:
        return f"a{m}" if m < L else "y"

    def stmt(m: int, W: str, v: str, j0, k: int, ind: str) -> None:
        acc, S = name(m), width[m - 1]
        start = f"{acc}[i]" if m in started else f"margnet_b{m}[i]"
        started.add(m)
        at = [f"{j0 + d}" if isinstance(j0, int) else f"{j0}{f' + {d}' if d else ''}" for d in range(k)]
        terms = " + ".join([start, *(f"{W}_T[{x}][i] * {v}[{x}]" for x in at)])
        body.extend([f"{ind}for (int i = 0; i < {S}; ++i) {{", f"{ind}    {acc}[i] = {terms};", f"{ind}}}"])

    def source(m: int, W: str, v: str, n: int) -> None:
        body.append(f"    /* layer {m} += {W[8:]} {v} */")
        full, j = n // UNROLL * UNROLL, 0
        if m not in started and full:  # the layer's first statement starts from the bias
            stmt(m, W, v, 0, UNROLL, "    ")
            j = UNROLL
        if full - j > UNROLL:
            body.append(f"    for (int j = {j}; j < {full}; j += {UNROLL}) {{")
            stmt(m, W, v, "j", UNROLL, "        ")
            body.append("    }")
        elif full - j == UNROLL:
            stmt(m, W, v, j, UNROLL, "    ")
        if n > full:
            stmt(m, W, v, full, n - full, "    ")

    for m in range(1, L + 1):
        if layer_sources(arch, m)[0]:
            source(m, f"margnet_IW{m}", "u", nu)
    for l in range(1, L):
        body += [f"    /* layer {l} complete: logsig */", f"    for (int i = 0; i < {width[l - 1]}; ++i) {{",
                 f"        a{l}[i] = margnet_logsig(a{l}[i]);", "    }"]
        for m in range(l + 1, L + 1):
            if l in layer_sources(arch, m)[1]:
                source(m, f"margnet_LW{m}_{l}", f"a{l}", sizes[l - 1])
    return body


def _forward(est: Estimator, vectorised: bool) -> tuple[list[str], list[int]]:
    """Body of ``margnet_forward`` and the (padded) neuron count of every layer."""
    net, s_in, s_out = est.net, est.in_scale, est.out_scale
    arch = net.arch
    n_ch, taps, nk = est.n_in, len(arch.delays), s_in.n_kept
    nu, L = nk * taps, net.n_layers
    sizes = [*arch.hidden, net.n_out]
    width = [_padded(S) for S in sizes] if vectorised else sizes
    body = ["void margnet_forward(const float in[MARGNET_N_IN], float out[MARGNET_N_OUT])", "{"]
    body.append(f"    float u[{nu}];  /* scaled network inputs: kept channels x taps */")
    pad_note = [f" + {w - S} zero-weight lane{'s' if w - S > 1 else ''}" if w > S else ""
                for S, w in zip(sizes, width, strict=True)]
    for m in range(1, L):
        body.append(f"    float a{m}[{width[m - 1]}];  /* layer {m} activations (logsig), {sizes[m - 1]} neurons"
                    f"{pad_note[m - 1]} */")
    body.append(f"    float y[{width[-1]}];  /* output layer sums{pad_note[-1]} */")
    body.append("")
    # input processing: removeconstantrows + mapminmax, per tap
    src = "in[t * MARGNET_N_CH + margnet_keep[j]]" if (s_in.enabled and nk != n_ch) else "in[t * MARGNET_N_CH + j]"
    if s_in.enabled:
        rhs = f"({src} - margnet_in_xmin[j]) * margnet_in_gain[j] + margnet_in_ymin"
        body.append("    /* mapminmax: u = (x - xmin) * (ymax - ymin) / (xmax - xmin) + ymin */")
    else:
        rhs = src
        body.append("    /* no input scaling (model trained with scaling disabled) */")
    body += [f"    for (int t = 0; t < {taps}; ++t) {{", f"        for (int j = 0; j < {nk}; ++j) {{",
             f"            u[t * {nk} + j] = {rhs};", "        }", "    }"]
    if vectorised:
        body.append(f"    /* z_m = b_m + IW_m u + LW_m_l a_l ...; {UNROLL} source terms per statement, all lanes */")
        body += _vector_layers(arch, sizes, width, nu)
    for m in range(1, L + 1) if not vectorised else ():
        srcs = _layer_terms(m, arch, sizes, nu)
        body.append(f"    /* layer {m} ({'logsig' if m < L else 'linear output'}): z = b{m}"
                    + "".join(f" + {W[8:]} {v}" for W, v, _ in srcs)
                    + "; source by source, so that the sums of the neurons are independent of each other"
                    " (each neuron adds its terms in order) */")
        body += _scalar_layer(m, sizes[m - 1], f"a{m}" if m < L else "y", srcs)
        if m < L:
            body += [f"    for (int i = 0; i < {sizes[m - 1]}; ++i) {{",
                     f"        a{m}[i] = 1.0f / (1.0f + expf(-a{m}[i]));", "    }"]
    body.append(f"    for (int i = 0; i < {net.n_out}; ++i) {{")
    if s_out.enabled:
        body.append("        /* reverse mapminmax: out = (y - ymin) * (xmax - xmin) / (ymax - ymin) + xmin */")
        body.append("        out[i] = (y[i] - margnet_out_ymin) * margnet_out_inv_gain[i] + margnet_out_xmin[i];")
    else:
        body.append("        out[i] = y[i];")
    body += ["    }", "}"]
    return body, width


def model_code(est: Estimator, n_vectors: int = 64, seed: int = 0, source: str | None = None,
               vectorised: bool = True) -> CModel:
    """Generate the C99 network for ``est`` (see the module docstring).

    Parameters
    ----------
    est : the trained model (any of CFNN1 / CFNN2 / FTDNN)
    n_vectors : number of self-test vectors
    seed : seed of the self-test inputs
    source : model file name recorded in the header comment
    vectorised : the exported form: neuron counts padded to :data:`LANES` with zero weights,
        :data:`UNROLL` terms per statement, ``margnet_logsig`` (no libm), so that gcc -O2 vectorises
        every loop over neurons. False gives the plain scalar loops with ``expf`` (the reference
        the FLOPs are counted on, and the timing baseline); both add each neuron's terms in the same order.
    """
    net, s_in, s_out = est.net, est.in_scale, est.out_scale
    arch = net.arch
    cols = _columns(est)
    if len(cols) != est.n_in:
        raise ExportError(f"model lists {len(cols)} columns for {est.n_in} inputs")
    n_ch, taps = est.n_in, len(arch.delays)
    nk = s_in.n_kept
    n_in = n_ch * taps
    P = net.params
    for k, v in P.items():
        if not np.all(np.isfinite(v)):
            raise ExportError(f"tensor {k} holds non-finite values")

    label = f"{arch.label}{'' if arch.name != 'ftdnn' else f' (taps {list(arch.delays)})'}"
    ver = code_version()
    header = render(MODEL_H, label=label, version=ver, source=source or "a margnet model",
                    spec=est.spec or "unknown", channel_table=_channel_table(est, cols), n_ch=n_ch, n_taps=taps,
                    n_in=n_in, n_out=net.n_out, n_params=net.n_params,
                    needs="no library call" if vectorised else "needs expf from libm")

    body, width = _forward(est, vectorised)
    scalar_body = body if not vectorised else _forward(est, False)[0]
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
        a = np.asarray(P[name])
        w = width[int(re.match(r"\D+(\d+)", name).group(1)) - 1]  # IW{m}, LW{m}_{l}, b{m}: layer m
        if name.startswith("b"):  # zero-weight lanes: bias 0 (their logsig 0.5 is never read)
            emit(f"margnet_{name}", np.pad(a, (0, w - a.shape[0])))
        else:
            emit(f"margnet_{name}_T", np.pad(a.T, ((0, 0), (0, w - a.shape[0]))))

    def source_c(forward: list[str], fast: bool) -> str:
        return render(MODEL_C, label=label, version=ver,
                      includes=["#include <stdint.h>", "#include <string.h>"] if fast else ["#include <math.h>"],
                      constants=[c.rstrip("\n") for c in consts],
                      helpers=[*render_lines("model_logsig.c"), ""] if fast else [], forward=forward)

    text = source_c(body, vectorised)
    test_in, test_out = _test_vectors(est, n_vectors, seed)
    files = {MODEL_H: header, MODEL_C: text, SELFTEST_C: _selftest_source(test_in, test_out)}
    # FLOPs of the network: counted on the plain loops (no padding lanes); flops_executed on what is exported
    flops = count_flops(source_c(scalar_body, False), "margnet_forward")
    stack = 4 * (nk * taps + sum(width))  # u, the activations and the output sums
    return CModel(files=files, n_ch=n_ch, n_taps=taps, n_in=n_in, parameters=net.n_params,
                  weight_bytes=4 * net.n_params, const_bytes=const_bytes, flops=flops,
                  flops_paper=flops_per_sample(arch, nk, net.n_out, s_in.enabled, "paper"),
                  flops_lean=flops_per_sample(arch, nk, net.n_out, s_in.enabled, "lean"),
                  stack_bytes=stack, test_in=test_in, test_out=test_out, columns=cols,
                  flops_executed=count_flops(text, "margnet_forward"), widths=width, vectorised=vectorised)


def _selftest_source(test_in: np.ndarray, test_out: np.ndarray) -> str:
    """A stand-alone C99 program: runs margnet_forward on Python's vectors, prints the error, exit 1 if too big."""
    return render(SELFTEST_C, n_vectors=test_in.shape[0], rtol=f"{NET_RTOL:g}", rtol_literal=repr(NET_RTOL),
                  test_in=c_array("test_in", test_in, per_line=6).rstrip("\n"),
                  test_out=c_array("test_out", test_out, "double", per_line=4).rstrip("\n"))
