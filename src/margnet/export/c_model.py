"""C99 export of a trained network: ``margnet_model.h`` / ``margnet_model.c`` (paper §4).

The generated code is plain C99 for microcontrollers:

* weights, biases and scaling constants are ``static const float`` arrays (flash /
  ``.rodata``), printed with the shortest decimal that round-trips the float32 value;
* ``void margnet_forward(const float in[MARGNET_N_IN], float out[MARGNET_N_OUT])`` keeps
  its activations on the stack (a few hundred bytes), allocates nothing, touches no
  global state, and calls ``expf`` only (libm);
* the input scaling (``removeconstantrows`` + ``mapminmax``) and the output reverse
  scaling are part of it, written out as the model file defines them
  (:mod:`margnet.nn.modelfile`), so ``in`` is raw channels in the model's column order
  (the header lists them with units) and ``out`` is m/s^2, world ENU.

The FTDNN's delay line is not state of the forward pass: ``in`` holds ``MARGNET_N_TAPS``
raw samples, delay-major (``[x(t), x(t-1), ...]``, each with all ``MARGNET_N_CH``
channels); the onboard chain (:mod:`margnet.export.chain`) keeps the history.

FLOPs are counted from the emitted source (:func:`count_flops`), not from a formula:
every arithmetic operator and ``expf`` call in ``margnet_forward`` times the trip counts
of the loops around it. :func:`model_code` also returns the test vectors (inputs and
float64 outputs from Python) that the self-test program ``margnet_selftest.c`` checks.

Building and timing helpers (``gcc``) live here too: :func:`find_cc`, :func:`compile_c`,
:func:`run_selftest`, :func:`measure`.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from margnet.core.errors import MargnetError
from margnet.core.provenance import code_version, write_text_atomic
from margnet.features import channels as ch
from margnet.nn.estimator import Estimator
from margnet.nn.flops import flops_per_sample
from margnet.nn.models import layer_sources

MODEL_H = "margnet_model.h"
MODEL_C = "margnet_model.c"
SELFTEST_C = "margnet_selftest.c"

#: The flags the issue prescribes; every test build uses them (plus :data:`PEDANTIC`).
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")
#: Extra warnings the generated code is also clean under: strict ISO C99, no silent
#: float -> double promotion (software double on a Cortex-M4), no implicit conversions.
PEDANTIC = ("-pedantic", "-Wdouble-promotion", "-Wconversion", "-Wshadow", "-Wstrict-prototypes")
#: Target flags of the Cortex-M4 build (single-precision FPU, hard-float ABI).
CORTEX_M4 = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")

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


class ExportError(MargnetError):
    """A model that cannot be exported as asked, or a C build that failed."""


# --- literals and arrays ---------------------------------------------------------------


def flit(v) -> str:
    """C float literal of ``float32(v)``: shortest decimal that parses back to the same float32."""
    x = np.float32(v)
    if not np.isfinite(x):
        raise ExportError(f"cannot export the non-finite constant {v!r}")
    s = np.format_float_scientific(x, unique=True, trim="0", exp_digits=2)
    return s + "f"


def dlit(v) -> str:
    """C double literal that parses back to the same float64 (Python's shortest repr)."""
    x = float(v)
    if not np.isfinite(x):
        raise ExportError(f"cannot export the non-finite constant {v!r}")
    r = repr(x)
    return r if any(c in r for c in ".e") else r + ".0"


def c_array(name: str, a: np.ndarray, ctype: str = "float", per_line: int = 6, indent: str = "    ") -> str:
    """``static const <ctype> name[...] = {...};`` for a 1-D or 2-D array (row-major)."""
    a = np.asarray(a)
    fmt = {"float": flit, "double": dlit}.get(ctype, lambda v: str(int(v)))
    dims = "".join(f"[{n}]" for n in a.shape)

    def row(vals, ind: str) -> str:
        items = [fmt(v) for v in vals]
        lines = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
        return (",\n" + ind).join(lines)

    if a.ndim == 1:
        body = f"{{\n{indent}{row(a, indent)}\n}}"
    elif a.ndim == 2:
        rows = [f"{indent}{{ {row(r, indent + indent)} }}" for r in a]
        body = "{\n" + ",\n".join(rows) + "\n}"
    else:
        raise ValueError("only 1-D and 2-D arrays are emitted")
    return f"static const {ctype} {name}{dims} = {body};\n"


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
    flops : counted from ``margnet_forward`` (:func:`count_flops`)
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
    head = [
        f"/* {MODEL_H}: {label} network exported by margnet {ver}",
        f" * from {source or 'a margnet model'} (spec {est.spec or 'unknown'}).",
        " *",
        " * void margnet_forward(const float in[MARGNET_N_IN], float out[MARGNET_N_OUT]);",
        " *   in  : raw channels (SI units, as the dataset stores them), delay-major:",
        " *         in[t * MARGNET_N_CH + c] = channel c of the sample t steps ago.",
        " *   out : true external acceleration [X, Y, Z], m/s^2, world ENU (gravity removed).",
        " * Pure function: no global state, no allocation; needs expf from libm.",
        " *",
        " * Channel order of in[]:",
        *_channel_table(est, cols),
        " */",
        "#ifndef MARGNET_MODEL_H",
        "#define MARGNET_MODEL_H",
        "",
        f"#define MARGNET_N_CH {n_ch}      /* raw channels per sample */",
        f"#define MARGNET_N_TAPS {taps}    /* samples per input (delay line x(t), x(t-1), ...) */",
        f"#define MARGNET_N_IN {n_in}      /* MARGNET_N_CH * MARGNET_N_TAPS */",
        f"#define MARGNET_N_OUT {net.n_out}",
        f"#define MARGNET_N_PARAMS {net.n_params}   /* weights + biases */",
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
        "void margnet_forward(const float in[MARGNET_N_IN], float out[MARGNET_N_OUT]);",
        "",
        "#ifdef __cplusplus",
        "}",
        "#endif",
        "",
        "#endif /* MARGNET_MODEL_H */",
        "",
    ]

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

    src_lines = [
        f"/* {MODEL_C}: {label} weights and forward pass, generated by margnet {ver}; do not edit.",
        " * Tensor names follow MATLAB (IW{m}: input weight of layer m, LW{m}_{l}: layer l -> m, b{m}: bias);",
        " * the arrays are the model file's float64 tensors rounded to float32. */",
        f'#include "{MODEL_H}"',
        "#include <math.h>",
        "",
        *[c.rstrip("\n") for c in consts],
        "",
        *body,
        "",
    ]
    header = "\n".join(head)
    source_c = "\n".join(src_lines)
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
    k = test_in.shape[0]
    return "\n".join([
        f"/* {SELFTEST_C}: checks margnet_forward against {k} vectors computed by margnet in Python",
        " * (float64). Prints 'max_rel_err E' (max |c - py| / max |py| over all vectors and outputs)",
        f" * and exits with 1 when E > {NET_RTOL:g}. Build: cc -std=c99 -O2 {SELFTEST_C} {MODEL_C} -lm */",
        "#include <math.h>",
        "#include <stdio.h>",
        f'#include "{MODEL_H}"',
        "",
        c_array("test_in", test_in, per_line=6).rstrip("\n"),
        c_array("test_out", test_out, "double", per_line=4).rstrip("\n"),
        "",
        "int main(void)",
        "{",
        "    float out[MARGNET_N_OUT];",
        "    double err = 0.0, scale = 0.0;",
        f"    for (int k = 0; k < {k}; ++k) {{",
        "        margnet_forward(test_in[k], out);",
        "        for (int i = 0; i < MARGNET_N_OUT; ++i) {",
        "            double d = fabs((double)out[i] - test_out[k][i]);",
        "            double r = fabs(test_out[k][i]);",
        "            if (!(d <= err)) err = d;  /* also catches NaN */",
        "            if (r > scale) scale = r;",
        "        }",
        "    }",
        "    err = err / scale;",
        '    printf("max_rel_err %.3e\\n", err);',
        f"    return err <= {NET_RTOL!r} ? 0 : 1;",
        "}",
        "",
    ])


# --- FLOPs counted from the emitted source ---------------------------------------------

_TOKEN_RE = re.compile(r"""
    (?P<num>(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?[fFuUlL]*)
  | (?P<id>[A-Za-z_]\w*)
  | (?P<op>\+\+|--|\+=|-=|\*=|/=|==|!=|<=|>=|&&|\|\||->|[-+*/=<>!(){}\[\];,?:&|%.~^])
  | (?P<ws>\s+)
""", re.VERBOSE)
#: libm calls counted as one FLOP each (the paper counts exp as one).
MATH_CALLS = {"expf", "sqrtf", "atan2f", "fabsf", "exp", "sqrt"}
_UNARY_AFTER = {None, "(", "=", ",", "+=", "-=", "*=", "/=", "+", "-", "*", "/", "return", "?", ":", "[", "{", ";"}


def _tokens(src: str) -> list[str]:
    src = re.sub(r"/\*.*?\*/", " ", src, flags=re.S)
    src = re.sub(r"//[^\n]*", " ", src)
    src = re.sub(r"^\s*#[^\n]*", " ", src, flags=re.M)
    out, pos = [], 0
    while pos < len(src):
        m = _TOKEN_RE.match(src, pos)
        if m is None:
            raise ExportError(f"FLOP counter: cannot tokenise {src[pos:pos + 20]!r}")
        if m.lastgroup != "ws":
            out.append(m.group())
        pos = m.end()
    return out


def _ops_in_statement(toks: list[str]) -> int:
    """Floating-point operations of one expression statement (array subscripts excluded)."""
    flat, depth = [], 0
    for t in toks:  # drop subscripts: index arithmetic is integer work, not FLOPs
        if t == "[":
            depth += 1
            if depth == 1:
                flat.append("[]")
            continue
        if t == "]":
            depth -= 1
            continue
        if depth == 0:
            flat.append(t)
    n = 0
    prev = None
    for i, t in enumerate(flat):
        if t in ("+=", "-=", "*=", "/="):
            n += 1
        elif t in ("*", "/"):
            n += 1
        elif t in ("+", "-"):
            if prev in _UNARY_AFTER and t == "+":
                pass  # unary plus does nothing
            else:
                n += 1  # binary add/sub, or unary minus (a negation)
        elif t in ("++", "--", "%", "<<", ">>"):
            raise ExportError(f"FLOP counter: unexpected integer operator {t!r} outside a loop header")
        elif t in MATH_CALLS and i + 1 < len(flat) and flat[i + 1] == "(":
            n += 1
        prev = t
    return n


def count_flops(src: str, function: str, defines: dict[str, int] | None = None) -> int:
    """Floating-point operations of one call of ``function`` in C source ``src``.

    Counts, in the function's body, every ``+ - * /`` (binary, unary minus, compound
    assignment) and every call of :data:`MATH_CALLS` outside array subscripts, each times
    the trip counts of the enclosing ``for (int v = A; v < B; ++v)`` loops (``A``, ``B``
    integer literals or names in ``defines``). Loop headers are integer work and not
    counted. Anything else that would make the count ambiguous (``while``, ``if``, ``goto``,
    calls of other functions) raises :class:`ExportError`, so the count cannot silently
    be wrong for the code this module emits.
    """
    toks = _tokens(src)
    defines = dict(defines or {})
    try:
        i = next(k for k in range(len(toks) - 1) if toks[k] == function and toks[k + 1] == "(")
    except StopIteration:
        raise ExportError(f"FLOP counter: function {function!r} not found") from None
    while toks[i] != "{":
        if toks[i] == ";":  # a prototype: look further
            return count_flops(" ".join(toks[i + 1:]), function, defines)
        i += 1

    def value(t: str) -> int:
        if t.isdigit():
            return int(t)
        if t in defines:
            return int(defines[t])
        raise ExportError(f"FLOP counter: loop bound {t!r} is not an integer constant")

    def statement(i: int) -> tuple[int, int]:
        """Count the statement starting at token i; returns (flops, index after it)."""
        t = toks[i]
        if t == "{":
            total, i = 0, i + 1
            while toks[i] != "}":
                n, i = statement(i)
                total += n
            return total, i + 1
        if t == "for":
            # for ( int v = A ; v < B ; ++ v )
            hdr_end = i + 1
            depth = 0
            while True:
                if toks[hdr_end] == "(":
                    depth += 1
                elif toks[hdr_end] == ")":
                    depth -= 1
                    if depth == 0:
                        break
                hdr_end += 1
            hdr = toks[i + 2:hdr_end]
            try:
                s1 = hdr.index(";")
                s2 = hdr.index(";", s1 + 1)
            except ValueError:
                raise ExportError("FLOP counter: malformed for header") from None
            init, cond, step = hdr[:s1], hdr[s1 + 1:s2], hdr[s2 + 1:]
            if init[:1] == ["int"]:
                init = init[1:]
            if (len(init) != 3 or init[1] != "=" or len(cond) != 3 or cond[0] != init[0] or cond[1] != "<"
                    or step not in (["++", init[0]], [init[0], "++"])):
                raise ExportError(f"FLOP counter: loop {' '.join(hdr)!r} is not 'v = A; v < B; ++v'")
            trips = max(0, value(cond[2]) - value(init[2]))
            n, j = statement(hdr_end + 1)
            return trips * n, j
        if t in ("if", "while", "do", "goto", "switch", "return"):
            raise ExportError(f"FLOP counter: {t!r} in {function} makes the count data-dependent")
        j = i
        while toks[j] != ";":
            j += 1
        stmt = toks[i:j]
        for k in range(len(stmt) - 1):
            if (re.fullmatch(r"[A-Za-z_]\w*", stmt[k]) and stmt[k + 1] == "(" and stmt[k] not in MATH_CALLS
                    and (k == 0 or stmt[k - 1] not in ("float", "int"))):
                raise ExportError(f"FLOP counter: call of {stmt[k]!r} in {function} is not counted")
        return _ops_in_statement(stmt), j + 1

    n, _ = statement(i)
    return n


# --- building, self-test, timing -------------------------------------------------------------


def find_cc(name: str = "gcc") -> str | None:
    """Path of the C compiler ``name`` (or ``$CC``), None when absent."""
    return shutil.which(os.environ.get("CC", name)) if name == "gcc" else shutil.which(name)


def compile_c(sources, out: Path, include: Path | None = None, cc: str | None = None, flags=(),
              shared: bool = False, objects_only: bool = False, libs=("-lm",)) -> Path:
    """Compile ``sources`` with ``cc`` and :data:`STRICT_FLAGS` (+ ``flags``) into ``out``.

    ``shared`` builds a ``.so`` (``-shared -fPIC``) for ctypes; ``objects_only`` compiles
    one source to an object file (``-c``). Raises :class:`ExportError` with the compiler's
    first lines of output when it fails.
    """
    cc = cc or find_cc()
    if cc is None:
        raise ExportError("no C compiler found (gcc); install gcc or set CC")
    cmd = [cc, *STRICT_FLAGS, *flags]
    if include is not None:
        cmd.append(f"-I{include}")
    if shared:
        cmd += ["-shared", "-fPIC"]
    if objects_only:
        cmd.append("-c")
    cmd += [str(s) for s in sources]
    cmd += ["-o", str(out)]
    if not objects_only:
        cmd += list(libs)
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if p.returncode != 0:
        msg = " | ".join((p.stderr or p.stdout).strip().splitlines()[:4])
        raise ExportError(f"C build failed ({' '.join(cmd[:1] + list(STRICT_FLAGS))} ...): {msg}")
    return Path(out)


def write_files(files: dict[str, str], out_dir: str | Path) -> list[Path]:
    """Write generated files into ``out_dir`` atomically (each file appears whole or not at all)."""
    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise ExportError("C output path exists and is not a directory", d)
    paths = []
    for name, text in files.items():
        p = d / name
        write_text_atomic(p, text)
        paths.append(p)
    return paths


def run_selftest(c_dir: str | Path, cc: str | None = None, flags=PEDANTIC) -> float:
    """Build and run ``margnet_selftest.c`` from ``c_dir``; returns its max relative error.

    Raises :class:`ExportError` when the build fails or the error is above :data:`NET_RTOL`.
    """
    c_dir = Path(c_dir)
    with tempfile.TemporaryDirectory(prefix="margnet-selftest-") as tmp:
        exe = compile_c([c_dir / SELFTEST_C, c_dir / MODEL_C], Path(tmp) / "selftest", c_dir, cc, flags)
        p = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    m = re.search(r"max_rel_err (\S+)", p.stdout)
    if m is None:
        raise ExportError(f"self-test printed no result ({p.stdout.strip()[:80]!r}, exit {p.returncode})")
    err = float(m.group(1))
    if p.returncode != 0:
        raise ExportError(f"C network differs from Python: max relative error {err:.3e} > {NET_RTOL:g}")
    return err


def object_sizes(obj: Path, size_tool: str = "size") -> dict[str, int]:
    """Section sizes (bytes) of an object file from ``size -A``: text, rodata, data, bss."""
    p = subprocess.run([size_tool, "-A", str(obj)], capture_output=True, text=True, timeout=60)
    if p.returncode != 0:
        raise ExportError(f"{size_tool} failed on {obj}: {p.stderr.strip()[:120]}")
    out = {"text": 0, "rodata": 0, "data": 0, "bss": 0}
    for line in p.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[1].isdigit():
            name = parts[0]
            for key in out:
                if name == f".{key}" or name.startswith(f".{key}."):
                    out[key] += int(parts[1])
    return out


def measure(c_dir: str | Path, bench_source: str, cc: str | None = None, iterations: int = 200000,
            reps: int = 5, extra_files: dict[str, str] | None = None) -> dict[str, float]:
    """Compile the timing harness ``bench_source`` (with every ``.c`` of ``c_dir``) at -O2 and run it.

    ``extra_files`` (name -> text) are built with it without being exported (the filters when
    the chain is not written). The harness prints ``key value`` lines (ns per call, state
    bytes); they are returned as floats.
    """
    c_dir = Path(c_dir)
    with tempfile.TemporaryDirectory(prefix="margnet-bench-") as tmp:
        b = Path(tmp) / "margnet_bench.c"
        b.write_text(bench_source)
        srcs = [b] + sorted(p for p in c_dir.glob("*.c") if p.name != SELFTEST_C)
        for name, text in (extra_files or {}).items():
            (Path(tmp) / name).write_text(text)
            if name.endswith(".c") and not (c_dir / name).exists():
                srcs.append(Path(tmp) / name)
        exe = compile_c(srcs, Path(tmp) / "bench", c_dir, cc, (*PEDANTIC, f"-I{tmp}"))
        p = subprocess.run([str(exe), str(int(iterations)), str(int(reps))], capture_output=True, text=True,
                           timeout=300)
    if p.returncode != 0:
        raise ExportError(f"timing harness failed (exit {p.returncode}): {p.stderr.strip()[:160]}")
    res = {}
    for line in p.stdout.splitlines():
        k, _, v = line.partition(" ")
        if v:
            res[k] = float(v)
    return res


def _tool(cc: str, name: str) -> str | None:
    """Binutils ``name`` (``size``, ``nm``) of the toolchain of ``cc`` (arm-none-eabi-gcc -> arm-none-eabi-size)."""
    base = Path(cc).name
    prefix = base[: -len("gcc")] if base.endswith("gcc") else ""
    return shutil.which(prefix + name) or (shutil.which(name) if not prefix else None)


def object_report(c_dir: str | Path, cc: str | None = None, flags=PEDANTIC,
                  groups: dict[str, list[str]] | None = None) -> dict:
    """Compile every ``.c`` of ``c_dir`` (self-test excluded) to objects and measure them.

    Returns, per group of files (default ``model`` = margnet_model.c, ``chain`` = the rest):
    ``text``, ``rodata``, ``data``, ``bss`` bytes; plus ``mutable_globals`` (symbols in
    .data/.bss/common: must be none), ``double_helpers`` (software-double calls such as
    ``__aeabi_dmul``: none on a single-precision target) and ``undefined`` (external symbols).
    """
    c_dir = Path(c_dir)
    cc = cc or find_cc()
    if cc is None:
        raise ExportError("no C compiler found (gcc); install gcc or set CC")
    srcs = sorted(p.name for p in c_dir.glob("*.c") if p.name != SELFTEST_C)
    groups = groups or {"model": [n for n in srcs if n == MODEL_C], "chain": [n for n in srcs if n != MODEL_C]}
    size_tool, nm_tool = _tool(cc, "size"), _tool(cc, "nm")
    if size_tool is None or nm_tool is None:
        raise ExportError(f"binutils (size, nm) for {cc} not found")
    out: dict = {"cc": cc, "flags": list(STRICT_FLAGS) + list(flags)}
    undefined: set[str] = set()
    defined: set[str] = set()
    mutable: list[str] = []
    with tempfile.TemporaryDirectory(prefix="margnet-obj-") as tmp:
        for g, names in groups.items():
            tot = {"text": 0, "rodata": 0, "data": 0, "bss": 0}
            for n in names:
                obj = compile_c([c_dir / n], Path(tmp) / (n + ".o"), c_dir, cc, flags, objects_only=True)
                for k, v in object_sizes(obj, size_tool).items():
                    tot[k] += v
                p = subprocess.run([nm_tool, str(obj)], capture_output=True, text=True, timeout=60)
                for line in p.stdout.splitlines():
                    parts = line.split()
                    if len(parts) >= 2 and parts[-2] == "U":
                        undefined.add(parts[-1])
                    elif len(parts) == 3:
                        defined.add(parts[2])
                    if len(parts) == 3 and parts[1] in ("D", "d", "B", "b", "C", "G", "g", "S", "s"):
                        mutable.append(f"{n}:{parts[2]}")
            if names:
                out[g] = tot
    undefined -= defined
    out["undefined"] = sorted(undefined)
    out["mutable_globals"] = mutable
    out["double_helpers"] = sorted(s for s in undefined if re.match(r"__aeabi_(d|f2d|l2d|i2d|ui2d)", s)
                                   or re.match(r"__(add|sub|mul|div|extendsf)df", s))
    return out
