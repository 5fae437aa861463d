"""C99 export of the default estimator (:class:`margnet.nn.hybrid.HybridEstimator`): raw MARG samples in,
true acceleration out, as the paper chain (:mod:`margnet.export.chain`) does for the networks.

``int margnet_hybrid_step(margnet_hybrid_state *s, const float gyr[3], const float acc[3],
const float mag[3], float baro_m, float acc_world_out[3])`` runs at the raw sensor rate and does,
one sample at a time, what the dataset build (:func:`margnet.dataset.process_scenario`) and
:meth:`HybridEstimator.predict <margnet.nn.hybrid.HybridEstimator.predict>` do on a record:

1. non-finite components held at their last finite value (``MARGNET_HYBRID_HELD``); the barometer
   relative to its first finite sample;
2. anti-aliased decimation by ``D`` (block mean or causal Butterworth, as the dataset; the barometer
   through the same filter);
3. at the NN rate: GRD and/or EKF (``margnet_filters.c``), eq. 7 world-frame acceleration, the
   stillness detector and the bias handler of :mod:`margnet.features.bias` (initial-still-run
   calibration as a running sum frozen when the run ends, ZUPT, body- or world-fixed bias), the EMA
   bank and the per-axis linear correction, the optional CFNN residual (network from
   :func:`margnet.export.c_model.model_code`, ``margnet_model.c``), the barometric Kalman Z, the
   fallback axes; returns ``MARGNET_HYBRID_NEW`` (+ ``MARGNET_HYBRID_CALIBRATED`` once the bias is
   known).

All state is in ``margnet_hybrid_state`` (``int32_t`` / ``float`` members only, no padding:
:attr:`CHybrid.state_bytes`); no allocation, no global variable. The C text is in
``templates/margnet_hybrid.*`` and the ``hybrid_*.c`` fragments; only the per-model parts
(constants, state fields, the calls of the stages this model uses) are emitted here.
FLOPs are counted from the emitted leaf functions (:func:`margnet.export.flops.count_flops`).
:mod:`margnet.export.hybrid_verify` runs the C against Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import exp

import numpy as np

from margnet.core.frames import GRAVITY_MPS2
from margnet.core.provenance import code_version
from margnet.export.c_model import CModel, model_code
from margnet.export.chain import ChainSettings, filter_constants, filters_files
from margnet.export.csource import ExportError, c_array, flit, render, render_lines
from margnet.export.flops import count_flops
from margnet.features.imuf import antialias_sos
from margnet.nn.estimator import Estimator
from margnet.nn.hybrid import AXES, HybridEstimator
from margnet.nn.models import Network, architecture
from margnet.nn.scaling import MinMax

HYBRID_H = "margnet_hybrid.h"
HYBRID_C = "margnet_hybrid.c"
#: C against Python over the 30-s check (float32 vs float64): max |c - py| / max |py| ...
HYBRID_RTOL = 1e-3
#: ... and max |c - py| in m/s^2.
HYBRID_ATOL = 5e-3

#: Filter accelerations the onboard code computes (margnet_filters.c).
SUPPORTED = ("GRDa", "EKFa")
_CFNN_PARAMS = ("IW1", "b1", "IW2", "LW2_1", "b2", "IW3", "LW3_1", "LW3_2", "b3")


@dataclass
class CHybrid:
    """Generated sources and figures of a hybrid export (``files``: name -> text).

    ``flop_calls`` lists ``(stage, C function, FLOPs per call, calls per NN-rate sample)`` of every
    counted leaf function (steady state: after the initial still run); ``flops`` sums them per stage
    with the keys of :meth:`HybridEstimator.flops_breakdown`.
    """

    files: dict[str, str]
    state_fields: list[tuple[str, str, int]]
    settings: ChainSettings
    uses: dict
    flop_calls: list[tuple[str, str, int, int]]
    model: CModel | None
    calibration: dict

    @property
    def state_bytes(self) -> int:
        """``sizeof(margnet_hybrid_state)``: every member is 4 bytes wide, so no padding exists."""
        return 4 * sum(n for _, _, n in self.state_fields)

    @property
    def flops(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for stage, _fn, f, calls in self.flop_calls:
            out[stage] = out.get(stage, 0) + f * calls
        return out

    @property
    def flops_total(self) -> int:
        return int(sum(self.flops.values()))


def _filter_name(token: str) -> str:
    return token[:3].lower()


def hybrid_uses(est: HybridEstimator) -> dict:
    """What the C estimator computes for ``est``: filters, bias handler, barometer, CFNN, the Z handler.

    Raises
    ------
    ExportError
        When the model needs a filter the onboard code does not have (VQF).
    """
    plan = est.plan
    baro = bool(plan.baro) and est.axes["Z"] != "fallback"
    cfnn = est.cfnn is not None and est.gain > 0
    others = tuple(plan.others) if cfnn else ()
    need = [plan.base] + ([plan.z_filter] if baro else []) + list(others)
    bad = [t for t in need if t not in SUPPORTED]
    if bad:
        t = bad[0]
        role = "its base filter" if t == plan.base else "its barometric Z" if baro and t == plan.z_filter \
            else "a CFNN input"
        why = ("VQF has no C implementation (a C++ library)" if t.startswith("VQF") else
               "the magnetometer-free (6-axis) filters have no C implementation" if "6" in t else
               "it has no C implementation")
        raise ExportError(f"the default estimator reads {t} ({role}); {why}, so this model has no onboard export: "
                          f"train it on a dataset of the C filters ({', '.join(SUPPORTED)}; margnet dataset build "
                          "DB --filters EKF,GRD ...)")
    filters = [f for f in ("grd", "ekf") if any(_filter_name(t) == f for t in need)]
    return {"filters": filters, "base": _filter_name(plan.base), "bias": est.bias.mode != "off",
            "frame": est.bias.frame, "zupt": est.bias.mode == "zupt", "baro": baro,
            "z": _filter_name(plan.z_filter) if baro else None,
            "z_shared": baro and plan.z_filter == plan.base, "cfnn": cfnn,
            "others": [_filter_name(o) for o in others], "fallback": [ax for ax in AXES if est.axes[ax] == "fallback"]}


def calibration_constants(est: HybridEstimator) -> dict:
    """The bias handler's sample counts, as :func:`margnet.features.bias.bias_correct` rounds them."""
    cfg, rate = est.bias, est.rate_hz
    need = max(1, round(cfg.min_still_s * rate))
    settle = round(cfg.settle_s * rate)
    lag = round(2 * cfg.tau_s * rate)
    skip_min = min(settle, need // 4)
    return {"need": need, "settle": settle, "lag": lag, "skip_min": skip_min, "early": settle - skip_min}


def cfnn_network(est: HybridEstimator) -> Estimator:
    """The CFNN part as a network :class:`~margnet.nn.estimator.Estimator` on standardised inputs (no
    mapminmax), so that :func:`~margnet.export.c_model.model_code` writes its ``margnet_forward``."""
    names = est.plan.nn_inputs()
    d = len(names)
    net = Network(architecture("cfnn2", est.hidden), d, 3, {k: est.cfnn[k] for k in _CFNN_PARAMS})

    def identity(n: int) -> MinMax:
        return MinMax(n, np.arange(n), np.zeros(n), np.full(n, 2.0), 0.0, 2.0, False)

    return Estimator(net, identity(d), identity(3), None, names)


#: the names the shared decimation templates (templates/decimate_*.c) take in the hybrid chain
DECIMATE_NAMES = {"n_raw": "MARGNET_HYBRID_N_RAW", "decimation": "MARGNET_HYBRID_DECIMATION"}


def _alpha(tau_s: float, rate_hz: float) -> float:
    """Coefficient of :func:`margnet.features.bias.lowpass`."""
    return 1.0 - exp(-1.0 / (tau_s * rate_hz))


def _const(name: str, value) -> str:
    return f"static const float {name} = {flit(value)};"


def _filter_constants(fc, rate: float, filters: list[str]) -> list[str]:
    """GRD / EKF settings structs, as :func:`margnet.export.chain.chain_code` writes them."""
    return [line for block in filter_constants(fc, rate, filters) for line in block]


def _bias_words(cal: dict) -> int:
    """32-bit words of ``margnet_hybrid_bias``: 4 counters, the ring, the early samples, sum, comp, b."""
    return 4 + 3 * (cal["lag"] + 1) + 3 * max(1, cal["early"]) + 9


def hybrid_code(est: HybridEstimator, settings: ChainSettings, source: str | None = None) -> CHybrid:
    """Generate ``margnet_filters.[ch]``, ``margnet_hybrid.[ch]`` (and ``margnet_model.[ch]`` +
    ``margnet_selftest.c`` for the CFNN part) for ``est`` (see the module docstring).

    Raises
    ------
    ExportError
        A model rate that differs from the settings' NN rate, or a filter without C code (VQF).
    """
    if not isinstance(est, HybridEstimator):
        raise ExportError("hybrid_code needs the default estimator (margnet.nn.hybrid.HybridEstimator)")
    rate = float(est.rate_hz)
    if abs(settings.rate_hz - rate) > 1e-9 * rate:
        raise ExportError(f"the model runs at {rate:g} Hz but the chain settings ({settings.source}) give "
                          f"{settings.raw_rate_hz:g} Hz / {settings.factor} = {settings.rate_hz:g} Hz; pass the "
                          "model's dataset (--dataset), its config (--config) or the raw rate (--raw-rate)")
    for name, t in est.tensors().items():
        if not np.all(np.isfinite(t)):
            raise ExportError(f"tensor {name} holds non-finite values")
    use = hybrid_uses(est)
    cfg, D = settings.dataset, settings.factor
    method = "none" if D == 1 else cfg.antialias
    n_raw = 10 if use["baro"] else 9
    cal = calibration_constants(est)
    taus = est.plan.taus_s
    n_tau = len(taus)
    fb = use["base"]
    cm = model_code(cfnn_network(est), source=f"the CFNN part of {source or 'a default estimator'}") \
        if use["cfnn"] else None

    # ---- state --------------------------------------------------------------------------------
    fields: list[tuple[str, str, int]] = [("int32_t", "count", 1), ("int32_t", "k", 1),
                                          ("float", "hold[MARGNET_HYBRID_N_RAW]", n_raw)]
    ns = 0
    if method == "block":
        fields.append(("float", "sum[MARGNET_HYBRID_N_RAW]", n_raw))
    elif method == "butter":
        sos = antialias_sos(D, cfg.butter_order, cfg.butter_cutoff)
        ns = sos.shape[0]
        fields += [("int32_t", "started", 1), ("float", "x0[MARGNET_HYBRID_N_RAW]", n_raw),
                   ("float", f"z[MARGNET_HYBRID_N_RAW][{ns}][2]", n_raw * ns * 2)]
    if use["baro"]:
        fields += [("int32_t", "baro_ref_set", 1), ("float", "baro_ref", 1)]
    for f in use["filters"]:
        fields.append((f"margnet_{f}", f, 5 if f == "grd" else 2 + 7 + 49 + 3))
    handlers = []  # (state name, filter, output array)
    if use["bias"]:
        fields += [("float", "det_g[3]", 3), ("float", "det_a[3]", 3), ("float", "det_v[3]", 3),
                   ("int32_t", "still", 1)]
        handlers.append(("bias_base", fb, "a0"))
        if use["baro"] and not use["z_shared"]:
            handlers.append(("bias_z", use["z"], "az"))
        fields += [("margnet_hybrid_bias", h, _bias_words(cal)) for h, _, _ in handlers]
    fields.append(("float", "ema[MARGNET_HYBRID_N_TAU][3]", 3 * n_tau))
    if use["baro"]:
        fields += [("float", "kx[3]", 3), ("float", "kP[3][3]", 9), ("float", "kv_prev", 1), ("float", "ku_prev", 1),
                   ("float", "kc_lp", 1)]
    W = int(cfg.imuf_window)
    if use["cfnn"]:
        fields += [("float", "wg_lp[3]", 3), ("int32_t", "imuf_started", 1), ("int32_t", "imuf_k", 1),
                   ("float", f"imuf_s[{W}]", W), ("float", f"imuf_d[{W}]", W), ("float", "imuf_prev[3]", 3)]
    fields.append(("float", "a0[3]", 3))

    sizes = [f"#define MARGNET_HYBRID_N_TAU {n_tau}  /* EMA time constants of the linear path */"]
    if use["bias"]:
        sizes += [f"#define MARGNET_HYBRID_RING {cal['lag'] + 1}  /* detector lag + 1 samples */",
                  f"#define MARGNET_HYBRID_EARLY {max(1, cal['early'])}  /* settle-window candidates */"]
    ver = code_version()
    b = est.bias
    bias_note = ("off" if not use["bias"] else
                 f"{b.mode}, {b.frame}-fixed bias; still when |LP(gyr)| < {b.gyr_thr_rads:g} rad/s, "
                 f"||LP(acc)| - g| < {b.acc_thr_mps2:g} m/s^2, std < {b.std_thr_mps2:g} m/s^2 (tau {b.tau_s:g} s)")
    z_note = (f"{est.plan.z_filter} + barometer Kalman filter ({est.baro.output})" if use["baro"] else
              "from the base filter (no barometer)" if est.axes["Z"] == "fallback" or not est.plan.baro
              else "learned")
    header = render(
        HYBRID_H, version=ver, label=est.label, spec=est.spec, source=settings.source,
        raw_rate=f"{settings.raw_rate_hz:g}",
        baro_note="read by this model" if use["baro"] else "ignored by this model: pass any value",
        method=method, decimation=D, nn_rate=f"{rate:g}", filters=", ".join(f.upper() for f in use["filters"]),
        bias_note=bias_note, z_note=z_note,
        axes_note=", ".join(f"{ax} {est.axes[ax]}" for ax in AXES),
        raw_rate_literal=flit(settings.raw_rate_hz), nn_rate_literal=flit(rate), n_raw=n_raw,
        uses_baro=int(use["baro"]), sizes=sizes,
        bias_type=render_lines("hybrid_bias_type.h") if use["bias"] else [],
        fields=[f"    {t} {n};" for t, n, _ in fields])

    # ---- constants ----------------------------------------------------------------------------
    consts = _filter_constants(cfg.filter_config, rate, use["filters"]) + [""]
    if method == "butter":
        consts += [f"/* anti-alias Butterworth (order {cfg.butter_order}, -3 dB at {cfg.butter_cutoff:g} of the "
                   "output Nyquist): second-order sections [b0 b1 b2 a0 a1 a2], scipy.signal */",
                   c_array("aa_sos", sos).rstrip("\n"), ""]
    if use["bias"]:
        consts += ["/* bias handler (estimator.bias): detector low-pass, thresholds, sample counts */",
                   _const("hyb_det_a", _alpha(b.tau_s, rate)), _const("hyb_gravity", GRAVITY_MPS2),
                   _const("hyb_gyr_thr", b.gyr_thr_rads), _const("hyb_acc_thr", b.acc_thr_mps2),
                   _const("hyb_std_thr", b.std_thr_mps2),
                   f"#define HYB_NEED {cal['need']}  /* min_still_s */",
                   f"#define HYB_SETTLE {cal['settle']}  /* settle_s */",
                   f"#define HYB_LAG {cal['lag']}  /* 2 tau_s */",
                   f"#define HYB_SKIP_MIN {cal['skip_min']}  /* min(settle, need / 4) */",
                   f"#define HYB_EARLY_USED {int(cal['early'] > 0)}",
                   f"#define HYB_ZUPT {int(use['zupt'])}"]
        consts += [_const("hyb_zupt_a", _alpha(b.tau_bias_s, rate)), ""]
    consts += ["/* linear path: EMA coefficients and the weights W (lin_W, 3 x (1 + MARGNET_HYBRID_N_TAU)) */",
               c_array("hyb_ema_a", np.array([_alpha(t, rate) for t in taus])).rstrip("\n"),
               c_array("hyb_lin_w", est.W).rstrip("\n"), ""]
    if use["baro"]:
        bc = est.baro
        dt = 1.0 / rate
        F = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
        q_a = bc.sigma_acc_mps2 ** 2
        consts += ["/* barometric Kalman filter (estimator.baro) */",
                   _const("hyb_dt", dt), _const("hyb_hdt2", 0.5 * dt * dt),
                   _const("hyb_baro_r", bc.sigma_baro_m ** 2),
                   c_array("hyb_baro_F", F).rstrip("\n"),
                   c_array("hyb_baro_Q", np.array([0.25 * dt ** 4 * q_a, dt * dt * q_a, bc.q_bias * dt])).rstrip("\n")]
        if bc.output == "effective":
            consts += [_const("hyb_nn_rate", rate),
                       _const("hyb_baro_lp_a", _alpha(bc.lp_tau_s, rate) if bc.lp_tau_s > 0 else 1.0)]
        consts.append("")
    if use["cfnn"]:
        k3 = 3 * est.plan.k
        consts += [f"/* CFNN part: standardisation (nn_mu, 1 / nn_sd), output gain, input layout ({k3} bank values, "
                   "R e_z, R w, EMA |R w|, IMUf, differences) */",
                   c_array("hyb_nn_mu", est.cfnn["nn_mu"]).rstrip("\n"),
                   c_array("hyb_nn_inv_sd", 1.0 / est.cfnn["nn_sd"]).rstrip("\n"),
                   _const("hyb_gain", est.gain), _const("hyb_wg_a", _alpha(1.0, rate)),
                   f"#define HYB_X_ZB {k3}", f"#define HYB_X_IMUF {k3 + 9}", f"#define HYB_X_OTHER {k3 + 13}", ""]

    # ---- functions, init, step body -----------------------------------------------------------
    funcs: list[str] = []
    if use["cfnn"]:
        funcs += render_lines("hybrid_imuf_glue.c") + render_lines("chain_imuf.c", window=W) + [""]
    rotation = use["cfnn"] or (use["bias"] and use["frame"] == "body")
    if use["bias"]:
        funcs += render_lines("hybrid_detect.c")
    if rotation:
        funcs += render_lines("hybrid_rotation.c")
    if use["bias"]:
        funcs += render_lines("hybrid_bias.c") + render_lines(f"hybrid_bias_{use['frame']}.c")
    funcs += render_lines("hybrid_linear.c")
    if use["cfnn"]:
        if use["others"]:
            funcs += render_lines("hybrid_diff3.c") + [""]
        funcs += render_lines("hybrid_cfnn.c")
    if use["baro"]:
        out_frag = "hybrid_baro_effective.c" if est.baro.output == "effective" else "hybrid_baro_bias.c"
        funcs += render_lines("hybrid_baro.c", output=render_lines(out_frag))

    init = ["    s->started = 0;"] if method == "butter" else []
    init += [f"    margnet_{f}_reset(&s->{f}{', &ekf_cfg' if f == 'ekf' else ''});" for f in use["filters"]]
    if use["baro"]:
        init += ["    s->baro_ref_set = 0;", "    s->baro_ref = 0.0f;"]
    if use["bias"]:
        init.append("    s->still = 0;")
        init += [f"    hyb_bias_reset(&s->{h});" for h, _, _ in handlers]
    if use["cfnn"]:
        init += ["    s->imuf_started = 0;", "    s->imuf_k = 0;"]

    local_vars = [f"    float q_{f}[4], a_{f}[3];" for f in use["filters"]]
    rot_filters = ([fb] if rotation else []) + [f for h, f, _ in handlers if h == "bias_z" and use["frame"] == "body"]
    local_vars += [f"    float R_{f}[3][3];" for f in dict.fromkeys(rot_filters)]
    if use["baro"] and not use["z_shared"]:
        local_vars.append("    float az[3];")
    if use["cfnn"]:
        local_vars.append("    float nn_x[MARGNET_N_IN];")

    body: list[str] = []
    for f in use["filters"]:
        body += [f"    margnet_{f}_update(&s->{f}, &{f}_cfg, gyr_d, acc_d, mag_d, q_{f});",
                 f"    margnet_external_acc(q_{f}, acc_d, a_{f});"]
    calls: list[tuple[str, str, int]] = []  # (stage, function, calls per sample)

    def handler(name: str, f: str, out: str, stage: str, rotate: bool) -> None:
        if rotate:
            body.append(f"    hyb_rotation(q_{f}, R_{f});")
            calls.append((stage if use["bias"] and use["frame"] == "body" else "cfnn_inputs", "hyb_rotation", 1))
        if not use["bias"]:
            body.extend(f"    {out}[{j}] = a_{f}[{j}];" for j in range(3))
            return
        if use["frame"] == "body":
            body.append(f"    hyb_bias_body(&s->{name}, s->still, s->k, R_{f}, a_{f}, {out});")
            calls.append((stage, "hyb_unbias_body", 1))
            if use["zupt"]:
                calls.append((stage, "hyb_to_body", 1))
        else:
            body.append(f"    hyb_bias_world(&s->{name}, s->still, s->k, a_{f}, {out});")
            calls.append((stage, "hyb_unbias_world", 1))
        if use["zupt"]:
            calls.append((stage, "hyb_zupt_avg", 1))

    if use["bias"]:
        body.append("    hyb_detect_stage(s, acc_d, gyr_d);")
        calls.append(("bias_handler", "hyb_detect", 1))
    handler("bias_base", fb, "a0", "bias_handler", rotation)
    body.append("    hyb_linear_stage(s, a0, out);")
    calls += [("ema_bank", "hyb_ema", 1), ("linear_path", "hyb_linear", 1)]
    if use["cfnn"]:
        body.append("    imuf_update(s, acc_d, gyr_d, nn_x + HYB_X_IMUF);")
        for i, o in enumerate(use["others"]):
            body.append(f"    hyb_diff3(a_{o}, a_{fb}, nn_x + HYB_X_OTHER + {3 * i});")
        body.append(f"    hyb_cfnn_stage(s, R_{fb}, gyr_d, a0, nn_x, out);")
        calls += [("cfnn_inputs", "hyb_cfnn_inputs", 1), ("cfnn_inputs", "hyb_standardise", 1),
                  ("cfnn", "margnet_forward", 1), ("cfnn", "hyb_cfnn_add", 1)]
        if use["others"]:
            calls.append(("cfnn_inputs", "hyb_diff3", len(use["others"])))
    if use["baro"]:
        az = "a0"
        if not use["z_shared"]:
            az = "az"
            handler("bias_z", use["z"], "az", "baro_kf", use["bias"] and use["frame"] == "body")
        body.append(f"    hyb_baro_stage(s, {az}[2], dec[9], out);")
        calls += [("baro_kf", "hyb_baro_predict", 1), ("baro_kf", "hyb_baro_update", 1),
                  ("baro_kf", "hyb_baro_effective" if est.baro.output == "effective" else "hyb_baro_unbias", 1)]
    for j, ax in enumerate(AXES):
        if est.axes[ax] == "fallback":
            body.append(f"    out[{j}] = a0[{j}];  /* {ax} falls back to the bias-handled base filter */")
    calibrated = ["    if (s->bias_base.have) {", "        flags |= MARGNET_HYBRID_CALIBRATED;", "    }"] \
        if use["bias"] else []

    if method == "block":
        decimation = render_lines("decimate_block.c", **DECIMATE_NAMES)
    elif method == "butter":
        decimation = render_lines("decimate_butter.c", sections=ns, **DECIMATE_NAMES)
    else:
        decimation = render_lines("decimate_none.c", n_raw=DECIMATE_NAMES["n_raw"])
    includes = ['#include "margnet_model.h"'] if use["cfnn"] else []
    csrc = render(HYBRID_C, version=ver, includes=includes, constants=consts, functions=funcs,
                  init_per_channel=["        s->sum[c] = 0.0f;"] if method == "block" else [], init=init,
                  locals=local_vars, baro_in=render_lines("hybrid_baro_in.c") if use["baro"] else
                  ["    (void)baro_m; /* this model does not read the barometer */"],
                  decimation=decimation, body=body, calibrated=calibrated)

    defines = {"MARGNET_HYBRID_N_TAU": n_tau, "MARGNET_N_IN": len(est.plan.nn_inputs())}
    flop_calls = []
    for stage, fn, n in calls:
        f = cm.flops if fn == "margnet_forward" else count_flops(csrc, fn, defines)
        flop_calls.append((stage, fn, int(f), int(n)))
    files = {**filters_files(), HYBRID_H: header, HYBRID_C: csrc}
    if cm is not None:
        files.update(cm.files)
    return CHybrid(files=files, state_fields=fields, settings=settings, uses=use, flop_calls=flop_calls, model=cm,
                   calibration=cal)
