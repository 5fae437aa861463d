"""Reading a default-estimator model file: every metadata entry checked against the tensors.

:meth:`margnet.nn.hybrid.HybridEstimator.from_file` calls :func:`check_file`; any mismatch is one
:class:`~margnet.core.errors.ModelFileError` line. Files of every earlier version load (a base among
``GRDa``, ``EKFa``, ``VQFa``; the 6-axis ``GRD6a``, ``EKF6a``, ``VQF6a`` since ``--no-mag``).
"""

from __future__ import annotations

import numpy as np

from margnet.core.config import from_dict
from margnet.core.errors import ConfigError, ModelFileError
from margnet.features import channels as ch
from margnet.features.bias import BaroConfig, BiasConfig
from margnet.nn.hybrid import AXES, CFNN_TENSORS, FILTER_ACC, KIND, HybridEstimator, Plan, _baro_default, z_filter_for


def check_file(cls, tensors: dict, meta: dict) -> HybridEstimator:
    """The estimator a hybrid model file's ``tensors`` and ``meta`` describe (``cls(...)``); ModelFileError on
    any disagreement (the caller adds the path and turns garbled entries into one line)."""
    e = meta["estimator"]
    if e.get("kind") != KIND:
        raise ModelFileError(f"estimator kind {e.get('kind')!r} is not {KIND!r}")
    base, z = e["base"], e["z"]
    if base not in FILTER_ACC:
        raise ModelFileError(f"estimator base {base!r} is not one of {', '.join(FILTER_ACC)}")
    baro_on = z != "learned"
    z_filter = z.split("+")[0] if baro_on else z_filter_for(base)
    if baro_on and (z_filter not in FILTER_ACC or z != f"{z_filter}+baro"):
        raise ModelFileError(f"estimator z {z!r} is neither 'learned' nor '<filter>+baro'")
    axes = {ax: e["axes"][ax] for ax in AXES}
    if set(e["axes"]) != set(AXES) or any(v not in ("corrected", "fallback") for v in axes.values()):
        raise ModelFileError(f"estimator axes {e['axes']} must map X, Y, Z to corrected or fallback")
    if bool(e["fallback"]) != all(v == "fallback" for v in axes.values()):
        raise ModelFileError(f"estimator fallback {e['fallback']} disagrees with its axes {axes}")
    gain = float(e["gain"])
    if not 0 <= gain <= 1:
        raise ModelFileError(f"estimator gain {gain} is outside [0, 1]")
    bias = from_dict(BiasConfig, e["bias"], "estimator.bias")
    baro = from_dict(BaroConfig, e["baro"], "estimator.baro") if baro_on else _baro_default()
    taus = tuple(float(t) for t in e["taus_s"])
    if not taus or any(not (np.isfinite(t) and t > 0) for t in taus):
        raise ModelFileError(f"estimator taus_s {taus} must be positive")
    others = tuple(e["others"])
    if any(o not in FILTER_ACC or o == base for o in others):
        raise ModelFileError(f"estimator others {others} must be filter accelerations other than {base}")
    plan = Plan(base, z_filter, taus, baro_on, others)
    spec = meta["spec"]
    try:
        cols = ch.columns(spec)
    except ConfigError as err:
        raise ModelFileError(f"model channel spec is invalid ({err})") from None
    cfnn_meta = e.get("cfnn")
    want_toks = plan.tokens(cfnn_meta is not None)
    if ch.parse(spec) != want_toks or ch.skipped(spec):
        raise ModelFileError(f"spec {spec!r} is not the one the estimator reads ({''.join(want_toks)})")
    if meta.get("columns") != cols or int(meta["n_in"]) != len(cols):
        raise ModelFileError(f"metadata columns / n_in do not match the spec {spec!r}")
    rate = float(meta["rate_hz"])
    if not (np.isfinite(rate) and rate > 0):
        raise ModelFileError(f"rate_hz {rate} must be positive")
    d = len(plan.nn_inputs())
    expected = {"lin_W": (3, plan.k)}
    h = 0
    if cfnn_meta is not None:
        h = int(cfnn_meta["hidden"])
        if h < 1 or list(cfnn_meta["inputs"]) != plan.nn_inputs():
            raise ModelFileError("estimator cfnn entry does not match the plan's inputs")
        expected.update({"nn_mu": (d,), "nn_sd": (d,), "IW1": (h, d), "b1": (h,), "IW2": (h, d), "LW2_1": (h, h),
                         "b2": (h,), "IW3": (3, d), "LW3_1": (3, h), "LW3_2": (3, h), "b3": (3,)})
    if set(tensors) != set(expected):
        raise ModelFileError(f"tensors {sorted(tensors)} do not match the estimator (expected {sorted(expected)})")
    declared = {k: tuple(v) for k, v in meta.get("tensors", {}).items()}
    for k, shape in expected.items():
        t = tensors[k]
        if tuple(t.shape) != shape or declared.get(k) != shape:
            raise ModelFileError(f"tensor {k} has shape {tuple(t.shape)} (metadata {declared.get(k)}), "
                                 f"the estimator needs {shape}")
        if t.dtype != np.float64:
            raise ModelFileError(f"tensor {k} is {t.dtype}, expected float64")
        if not np.all(np.isfinite(t)):
            raise ModelFileError(f"tensor {k} holds non-finite values")
    if cfnn_meta is not None and np.any(tensors["nn_sd"] <= 0):
        raise ModelFileError("tensor nn_sd must be positive")
    cfnn = None if cfnn_meta is None else {k: tensors[k] for k in CFNN_TENSORS}
    known = {"estimator", "spec", "columns", "n_in", "n_out", "outputs", "output_unit", "rate_hz", "parameters",
             "flops_per_sample", "flops", "format", "tensors"}
    rest = {k: v for k, v in meta.items() if k not in known}
    rest["selection"] = e.get("selection", {})
    est = cls(spec, rate, plan, tensors["lin_W"], cfnn, gain, axes, bias, baro, rest)
    if int(meta["parameters"]) != est.n_params:
        raise ModelFileError(f"metadata says {meta['parameters']} parameters, tensors hold {est.n_params}")
    return est
