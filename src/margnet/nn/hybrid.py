"""The default estimator: a filter's world-frame acceleration, bias-handled and causally corrected.

``HybridEstimator`` is the product's default model (``margnet train DATASET --out MODEL``
without ``--arch``); it is used like :class:`margnet.nn.Estimator` (``spec``, ``columns``,
``n_in``, ``predict(X, seg)``, ``save``, ``load``) and :meth:`margnet.nn.Estimator.load` returns
one for its model files. Per scenario segment, everything causal (sample ``k`` uses samples
``<= k``), at the NN rate ``rate_hz``:

* **base** ``a0``: the base filter's acceleration after the causal bias handler
  (:func:`margnet.features.bias.bias_correct`: hover / pre-flight calibration when the record
  starts still, else nothing); the base is one of ``GRDa``, ``EKFa``, ``VQFa`` or, without a
  magnetometer (``no_mag``, or a dataset without ``Mag``), ``GRD6a``, ``EKF6a``, ``VQF6a``, chosen
  on validation by default (``base="auto"``, :func:`base_candidates`; ``GRDa`` on the simulator's
  datasets); its attitude is :func:`margnet.features.channels.quat_token` of it;
* **linear path**, per axis ``j``: ``a_j = a0_j + w_j . [a0_j, EMA_tau1(a0_j), ..., EMA_tau4(a0_j)]``
  (``taus_s`` 0.25, 1, 4, 16 s; ``W`` is (3, 5): 15 weights, no intercept, every feature zero-mean).
  It undoes the filter's tilt-following of sustained accelerations (an error ~ ``-LP(a)``);
* **CFNN part** (optional, only when its validation gain passes the gate): a CFNN2 (sigmoid
  hidden layers, cascade links, linear output) on standardised world-frame / quaternion inputs
  (the EMA bank, the body z axis in the world from the base quaternion, the world-frame gyro and
  the 1-s EMA of its magnitude per axis, IMUf, the other filters' accelerations minus the base's),
  added with the output gain ``gain``;
* **Z with a barometer**: the Z filter's acceleration (``EKFa``; ``EKF6a`` for a 6-axis base),
  bias-handled, fused with ``Baro`` by the 3-state Kalman filter, returning its effective
  acceleration with the correction low-passed (:func:`margnet.features.bias.baro_fuse_z`,
  ``output="effective"``);
* **per-axis fallback**: an axis marked ``"fallback"`` outputs the bias-handled base ``a0_j``.

Model file (one ``.safetensors``, float64 tensors, no pickle; :mod:`margnet.nn.modelfile`):
``lin_W`` (3, K) and, with the CFNN part, ``nn_mu``, ``nn_sd`` (d,) (standardisation),
``IW1`` (H, d), ``b1``, ``IW2`` (H, d), ``LW2_1`` (H, H), ``b2``, ``IW3`` (3, d), ``LW3_1``,
``LW3_2`` (3, H), ``b3`` (3,). The ``"margnet"`` JSON entry holds ``estimator`` (kind, base, z,
gain, axes, fallback, bias, baro, taus_s, cfnn, selection), ``spec``, ``columns``, ``n_in``,
``rate_hz``, ``tensors``, ``parameters``, ``flops_per_sample``, ``dataset``, ``training``,
``metrics``, ``code_version``. The trainer is :mod:`margnet.nn.hybrid_train`, the file checks
:mod:`margnet.nn.hybrid_file`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import ConfigError, DataError, ModelFileError, check_finite
from margnet.core.frames import quat_to_matrix
from margnet.features import channels as ch
from margnet.features.bias import BaroConfig, BiasConfig, baro_fuse_z, bias_correct, lowpass

KIND = "hybrid"
AXES = ("X", "Y", "Z")
#: The 9-axis filters' accelerations, in the order ``base = "auto"`` prefers them on ties.
FILTER_ACC9 = ("GRDa", "EKFa", "VQFa")
#: The magnetometer-free (6-axis) filters' accelerations, same order.
FILTER_ACC6 = ("GRD6a", "EKF6a", "VQF6a")
#: Every filter acceleration a hybrid model may read as its base, Z filter or CFNN input.
FILTER_ACC = FILTER_ACC9 + FILTER_ACC6
#: Parameter and FLOP budget of the default estimator (the paper's CFNN2H34: 2567 / 5449).
BUDGET_PARAMETERS = 2567
BUDGET_FLOPS = 5500
CFNN_TENSORS = ("nn_mu", "nn_sd", "IW1", "b1", "IW2", "LW2_1", "b2", "IW3", "LW3_1", "LW3_2", "b3")


@dataclass
class HybridBaroConfig(BaroConfig):
    """:class:`~margnet.features.bias.BaroConfig` with the default estimator's defaults: the effective
    acceleration (correction low-passed at 1 s) and a faster bias random walk (FINDINGS "baroEffLP")."""

    q_bias: float = 1e-4
    output: Literal["bias", "effective"] = "effective"
    lp_tau_s: float = 1.0


def _baro_default() -> BaroConfig:
    return HybridBaroConfig()


@dataclass
class HybridConfig:
    """Settings of the default estimator and its trainer (strict keys: :func:`margnet.core.config.from_dict`).

    Attributes
    ----------
    base : filter acceleration token of the base (``GRDa``, ``EKFa``, ``VQFa``, ``GRD6a``, ``EKF6a``,
        ``VQF6a``), or ``"auto"``: among the filters the dataset carries (the 9-axis ones when it has
        ``Mag``, else -- and always with ``no_mag`` -- the 6-axis ones), the one whose closed-form ridge
        start scores best on validation (:func:`base_candidates`, ``nn.hybrid_train``)
    z_filter : filter acceleration of the barometric Z path; ``"auto"``: the EKF of the base's kind
        (``EKFa`` for a 9-axis base, ``EKF6a`` for a 6-axis one)
    no_mag : read no magnetometer channel at all (``Mag`` and the 9-axis filters): 6-axis bases,
        Z filter and CFNN inputs only (``margnet train --no-mag``)
    taus_s : EMA time constants of the linear path's bank (s)
    hidden : CFNN2 neurons per hidden layer (0: linear path only)
    use_baro : fuse ``Baro`` into Z where the dataset has it
    bias : the bias handler (:class:`~margnet.features.bias.BiasConfig`)
    baro : the barometric Kalman filter (:class:`~margnet.features.bias.BaroConfig`)
    ridge : ridge penalty of the linear path's closed-form start, per training sample
    epochs : Adam epochs (fixed; the best validation checkpoint is kept)
    eval_every : epochs between validation checkpoints
    lr : Adam learning rate (cosine schedule to 0 over ``epochs``)
    chunk_s, min_chunk_s : length of the training chunks, shortest kept (s)
    batch_chunks : chunks per Adam step
    lam, box_s : weight of the low-frequency loss, and its box-mean windows (s)
    gains : output gains of the CFNN part tried on validation
    gate : a gain > 0 must lower the validation score by this fraction relative to gain 0
    """

    base: Literal["auto", "GRDa", "EKFa", "VQFa", "GRD6a", "EKF6a", "VQF6a"] = "auto"
    z_filter: Literal["auto", "EKFa", "GRDa", "VQFa", "EKF6a", "GRD6a", "VQF6a"] = "auto"
    no_mag: bool = False
    taus_s: tuple[float, ...] = (0.25, 1.0, 4.0, 16.0)
    hidden: int = 12
    use_baro: bool = True
    bias: BiasConfig = field(default_factory=BiasConfig)
    baro: HybridBaroConfig = field(default_factory=HybridBaroConfig)
    ridge: float = 1e-3
    epochs: int = 40
    eval_every: int = 4
    lr: float = 3e-3
    chunk_s: float = 20.0
    min_chunk_s: float = 5.0
    batch_chunks: int = 8
    lam: float = 1.0
    box_s: tuple[float, ...] = (1.0, 4.0)
    gains: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
    gate: float = 0.05

    def __post_init__(self):
        if not self.taus_s or any(not (np.isfinite(t) and t > 0) for t in self.taus_s):
            raise ConfigError(f"hybrid taus_s must be positive, got {self.taus_s!r}")
        for k in ("hidden", "epochs", "eval_every", "batch_chunks"):
            v = getattr(self, k)
            if not isinstance(v, int) or v < (0 if k == "hidden" else 1):
                raise ConfigError(f"hybrid {k} must be an integer >= {0 if k == 'hidden' else 1}, got {v!r}")
        for k in ("lr", "chunk_s", "min_chunk_s"):
            if not (np.isfinite(getattr(self, k)) and getattr(self, k) > 0):
                raise ConfigError(f"hybrid {k} must be positive, got {getattr(self, k)!r}")
        for k in ("ridge", "lam"):
            if not (np.isfinite(getattr(self, k)) and getattr(self, k) >= 0):
                raise ConfigError(f"hybrid {k} must be >= 0, got {getattr(self, k)!r}")
        if not (0 <= self.gate < 1):
            raise ConfigError(f"hybrid gate must be in [0, 1), got {self.gate!r}")
        if not self.gains or any(not (0 <= g <= 1) for g in self.gains) or 0.0 not in self.gains:
            raise ConfigError(f"hybrid gains must lie in [0, 1] and include 0, got {self.gains!r}")
        if any(not (np.isfinite(b) and b > 0) for b in self.box_s):
            raise ConfigError(f"hybrid box_s must be positive, got {self.box_s!r}")
        if self.no_mag:
            bad = [t for t in (self.base, self.z_filter) if t != "auto" and ch.needs_mag(t)]
            if bad:
                raise ConfigError(f"hybrid no_mag: {bad[0]} needs a magnetometer; use a 6-axis filter "
                                  f"({', '.join(FILTER_ACC6)}) or 'auto'")
        b = "GRDa" if self.base == "auto" else self.base
        worst = Plan(b, z_filter_for(b, self.z_filter), tuple(self.taus_s), True,
                     tuple(a for a in family(b) if a != b))
        p, f = budget(worst, self.hidden)
        if p > BUDGET_PARAMETERS or f > BUDGET_FLOPS:
            raise ConfigError(f"hybrid hidden={self.hidden} needs {p} parameters / {f} FLOPs per sample, over "
                              f"the budget of {BUDGET_PARAMETERS} / {BUDGET_FLOPS}")


@dataclass(frozen=True)
class Plan:
    """Which channels a hybrid model reads and how (derived from a spec and a config)."""

    base: str
    z_filter: str
    taus_s: tuple[float, ...]
    baro: bool
    others: tuple[str, ...]  # filter accelerations whose difference to the base feeds the CFNN

    @property
    def k(self) -> int:
        return 1 + len(self.taus_s)

    def tokens(self, cfnn: bool) -> list[str]:
        """Channel tokens in spec order."""
        toks = ["Acc", "Gyr"] + (["IMUf"] if cfnn else []) + [ch.quat_token(self.base), self.base]
        if self.baro:
            toks += [ch.quat_token(self.z_filter), self.z_filter]
        if cfnn:
            toks += list(self.others)
        if self.baro:
            toks.append("Baro")
        return list(dict.fromkeys(toks))

    def nn_inputs(self) -> list[str]:
        """Names of the CFNN inputs, in order."""
        bank = ["a0"] + [f"ema{t:g}s" for t in self.taus_s]
        names = [f"{b}_{ax}" for b in bank for ax in AXES]
        names += [f"zb_{ax}" for ax in AXES] + [f"wg_{ax}" for ax in AXES] + [f"wgabs1s_{ax}" for ax in AXES]
        names += list(ch.TOKENS["IMUf"])
        names += [f"{o}-{self.base}_{ax}" for o in self.others for ax in AXES]
        return names


def six_axis(token: str) -> bool:
    """True for a 6-axis (magnetometer-free) filter token such as ``GRD6a``."""
    f = ch.filter_of(token)
    return f is not None and f.endswith("6")


def family(token: str) -> tuple[str, ...]:
    """The filter accelerations of ``token``'s kind: :data:`FILTER_ACC6` for a 6-axis one, else :data:`FILTER_ACC9`."""
    return FILTER_ACC6 if six_axis(token) else FILTER_ACC9


def z_filter_for(base: str, z_filter: str = "auto") -> str:
    """The barometric Z path's filter: ``z_filter``, or for ``"auto"`` the EKF of the base's kind."""
    if z_filter != "auto":
        return z_filter
    return "EKF6a" if six_axis(base) else "EKFa"


NO_SIX_AXIS = ("the dataset has no 6-axis filter channels (EKF6a, GRD6a, VQF6a with their quaternions); build "
               "one with: margnet dataset build DB --filters EKF,GRD,VQF,EKF6,GRD6,VQF6 (or margnet dataset "
               "from-logs ... --filters EKF6,GRD6,VQF6)")


def base_candidates(tokens, cfg: HybridConfig) -> list[str]:
    """Bases the dataset (channel ``tokens``) allows: ``[cfg.base]``, or for ``"auto"`` every filter of the
    kind it carries (9-axis with ``Mag``, else -- and with ``no_mag`` -- 6-axis) with its quaternion, in
    :data:`FILTER_ACC9` / :data:`FILTER_ACC6` order. DataError when there is none."""
    toks = set(tokens)

    def have(b):
        return b in toks and ch.quat_token(b) in toks

    if cfg.base != "auto":
        return [cfg.base]
    six = [b for b in FILTER_ACC6 if have(b)]
    if cfg.no_mag:
        if not six:
            raise DataError(f"--no-mag: {NO_SIX_AXIS} (has {' '.join(tokens)})")
        return six
    nine = [b for b in FILTER_ACC9 if have(b)]
    out = nine if ("Mag" in toks and nine) else (six or nine)
    if not out:
        raise DataError("the default estimator needs a filter's acceleration and quaternion (GRDa + GRDq, ..., "
                        f"or a 6-axis GRD6a + GRD6q, ...), the dataset has {' '.join(tokens)}")
    return out


def plan_for(tokens, cfg: HybridConfig, base: str | None = None) -> Plan:
    """The plan a dataset with channel ``tokens`` allows for ``base`` (default: ``cfg.base``, or the first
    of :func:`base_candidates` for ``"auto"``); DataError naming what the base needs."""
    base = base or base_candidates(tokens, cfg)[0]
    if cfg.no_mag and ch.needs_mag(base):
        raise ConfigError(f"--no-mag: the base {base} needs a magnetometer (use one of {', '.join(FILTER_ACC6)})")
    toks = set(tokens)
    need = ["Acc", "Gyr", ch.quat_token(base), base]
    if cfg.hidden:
        need.append("IMUf")
    missing = [t for t in need if t not in toks]
    if missing:
        extra = f"; {NO_SIX_AXIS}" if cfg.no_mag and six_axis(missing[0]) else ""
        raise DataError(f"the default estimator needs channel {missing[0]!r} (has {' '.join(tokens)}){extra}")
    zf = z_filter_for(base, cfg.z_filter)
    baro = (cfg.use_baro and {"Baro", zf, ch.quat_token(zf)} <= toks
            and not (cfg.no_mag and ch.needs_mag(zf)))
    others = tuple(a for a in family(base) if a != base and a in toks)
    return Plan(base, zf, tuple(float(t) for t in cfg.taus_s), baro, others)


def budget(plan: Plan, hidden: int) -> tuple[int, int]:
    """(parameters, FLOPs per sample) of a model with this plan and a CFNN of ``hidden`` (0: none)."""
    d = len(plan.nn_inputs())
    return n_parameters(plan.k, d, hidden), sum(flops_breakdown(plan, d, hidden, True).values())


def n_parameters(k: int, d: int, hidden: int) -> int:
    """Weights of the linear path (3 k) plus the CFNN2's weights and biases (standardisation excluded)."""
    h = hidden
    return 3 * k + ((h * d + h) + (h * (d + h) + h) + (3 * (d + 2 * h) + 3) if h else 0)


def flops_breakdown(plan: Plan, d: int, hidden: int, baro: bool) -> dict[str, int]:
    """FLOPs per sample of each stage, the paper's convention (2 per weight, 1 per bias, 4 per sigmoid).

    The orientation filters are not counted (as the paper's count of its network does not count
    them). Low-pass: 3 per channel (``y += a (x - y)``); norm of a 3-vector: 6 (3 mul, 2 add, sqrt);
    quaternion to rotation matrix: 30; 3x3 matrix-vector product: 15.
    """
    k = plan.k
    out = {
        # detector: 3 + 3 low-passed channels and their norms, the deviation's 3 squares, low-pass,
        # sum and sqrt, 3 comparisons; body-fixed bias: R(q) and R b, then the subtraction
        "bias_handler": (9 + 6) + (9 + 6 + 2) + (3 + 3 + 9 + 2 + 1) + 3 + 30 + 15 + 3,
        "ema_bank": 3 * 3 * len(plan.taus_s),
        "linear_path": 3 * (2 * k + 1),
    }
    if baro and plan.baro:
        # bias handler of the Z filter (as above), KF predict (state 8, P: 2 3x3 products + Q 3),
        # update (S 1, gains 3, state 6, P 18), effective acceleration 2, low-passed correction 3 + 1
        out["baro_kf"] = out["bias_handler"] + (8 + 2 * 45 + 3) + (1 + 3 + 6 + 18) + 2 + 4
    if hidden:
        h = hidden
        out["cfnn_inputs"] = 15 + (3 + 9) + 3 * len(plan.others) + 2 * d  # R gyr, |.| EMA, differences, standardise
        out["cfnn"] = (2 * h * d + h + 4 * h) + (2 * h * (d + h) + h + 4 * h) + (2 * 3 * (d + 2 * h) + 3) + 2 * 3
    return out


# ---------------------------------------------------------------------------------------------- features


@dataclass
class Derived:
    """Causal features of one scenario segment (N samples)."""

    a0: np.ndarray  # (N, 3) bias-handled base acceleration
    bank: np.ndarray  # (N, 3, K) [a0_j, EMA(a0_j), ...] per axis
    nn: np.ndarray | None  # (N, d) raw CFNN inputs
    z_baro: np.ndarray | None  # (N,) barometric Z


def ema_bank(x, taus_s, rate_hz: float) -> np.ndarray:
    """``[x, EMA_tau1(x), ...]`` along a new last axis: (N, ...) -> (N, ..., 1 + len(taus_s))."""
    x = np.asarray(x, dtype=np.float64)
    return np.stack([x] + [lowpass(x, t, rate_hz) for t in taus_s], axis=-1)


def derive(chans: dict[str, np.ndarray], plan: Plan, rate_hz: float, bias: BiasConfig, baro: BaroConfig,
           cfnn: bool) -> Derived:
    """Features of one continuous segment from its channels (token -> (N, k) array)."""
    acc, gyr = chans["Acc"], chans["Gyr"]
    qb = chans[ch.quat_token(plan.base)]
    a0 = bias_correct(chans[plan.base], qb, acc, gyr, rate_hz, bias)[0]
    bank = ema_bank(a0, plan.taus_s, rate_hz)
    nn = None
    if cfnn:
        R = quat_to_matrix(qb)
        wg = np.einsum("nij,nj->ni", R, gyr)
        cols = [bank.transpose(0, 2, 1).reshape(len(a0), -1), R[:, :, 2], wg, lowpass(np.abs(wg), 1.0, rate_hz),
                chans["IMUf"]] + [chans[o] - chans[plan.base] for o in plan.others]
        nn = np.concatenate(cols, axis=1)
    zb = None
    if plan.baro:
        za = bias_correct(chans[plan.z_filter], chans[ch.quat_token(plan.z_filter)], acc, gyr, rate_hz,
                          bias)[0][:, 2]
        zb = baro_fuse_z(za, chans["Baro"][:, 0], rate_hz, baro)[0]
    return Derived(a0, bank, nn, zb)


def segments(seg, n: int) -> list[slice]:
    """Contiguous runs of equal ``seg`` (one run when ``seg`` is None)."""
    if seg is None:
        return [slice(0, n)]
    s = np.asarray(seg)
    if s.shape != (n,):
        raise DataError(f"seg has shape {s.shape}, expected ({n},)")
    edges = np.concatenate([[0], np.flatnonzero(s[1:] != s[:-1]) + 1, [n]])
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def split_columns(X: np.ndarray, spec: str) -> dict[str, np.ndarray]:
    """Token -> its columns of ``X`` (laid out as ``channels.columns(spec)``)."""
    out, col = {}, 0
    for tok, keep in ch.selection(spec):
        out[tok] = X[:, col:col + len(keep)]
        col += len(keep)
    return out


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * z))


def cfnn_forward(p: dict[str, np.ndarray], u: np.ndarray) -> np.ndarray:
    """CFNN2 on standardised inputs ``u`` (N, d) -> (N, 3)."""
    h1 = _sigmoid(u @ p["IW1"].T + p["b1"])
    h2 = _sigmoid(u @ p["IW2"].T + h1 @ p["LW2_1"].T + p["b2"])
    return u @ p["IW3"].T + h1 @ p["LW3_1"].T + h2 @ p["LW3_2"].T + p["b3"]


def combine(d: Derived, W: np.ndarray, cfnn: dict | None, gain: float, axes: dict[str, str], z_baro: bool
            ) -> np.ndarray:
    """The output (N, 3) of one segment's features."""
    out = d.a0 + np.einsum("njk,jk->nj", d.bank, W)
    if cfnn is not None and gain:
        out = out + gain * cfnn_forward(cfnn, (d.nn - cfnn["nn_mu"]) / cfnn["nn_sd"])
    if z_baro:
        out[:, 2] = d.z_baro
    for j, ax in enumerate(AXES):
        if axes[ax] == "fallback":
            out[:, j] = d.a0[:, j]
    return out


# ---------------------------------------------------------------------------------------------- model


class HybridEstimator:
    """The default estimator (see the module docstring); duck-typed like :class:`margnet.nn.Estimator`.

    Parameters
    ----------
    spec : channel spec of the inputs (``columns(spec)`` in that order)
    rate_hz : NN rate (Hz) the causal filters run at
    plan : :class:`Plan` (base, Z filter, EMA taus, baro, CFNN filter differences)
    W : (3, K) linear-path weights
    cfnn : CFNN tensors (``CFNN_TENSORS``) or None
    gain : output gain of the CFNN part
    axes : ``{"X"|"Y"|"Z": "corrected"|"fallback"}``
    bias, baro : the bias handler and barometric filter settings
    meta : ``estimator.selection``, ``dataset``, ``training``, ``metrics``, ...
    """

    kind = KIND

    def __init__(self, spec: str, rate_hz: float, plan: Plan, W, cfnn: dict | None, gain: float,
                 axes: dict[str, str], bias: BiasConfig, baro: BaroConfig, meta: dict | None = None):
        self.spec = spec
        self.columns = ch.columns(spec)
        self.rate_hz = float(rate_hz)
        self.plan = plan
        self.W = np.asarray(W, dtype=np.float64)
        self.cfnn = None if cfnn is None else {k: np.asarray(v, dtype=np.float64) for k, v in cfnn.items()}
        self.gain = float(gain)
        self.axes = dict(axes)
        self.bias = bias
        self.baro = baro
        self.meta = dict(meta or {})
        self.path: Path | None = None

    # -- description -----------------------------------------------------------------------
    @property
    def n_in(self) -> int:
        return len(self.columns)

    @property
    def hidden(self) -> int:
        return 0 if self.cfnn is None else int(self.cfnn["b1"].shape[0])

    @property
    def z(self) -> str:
        return f"{self.plan.z_filter}+baro" if self.plan.baro else "learned"

    @property
    def fallback(self) -> bool:
        return all(v == "fallback" for v in self.axes.values())

    @property
    def n_params(self) -> int:
        return n_parameters(self.plan.k, len(self.plan.nn_inputs()), self.hidden)

    def flops_breakdown(self) -> dict[str, int]:
        return flops_breakdown(self.plan, len(self.plan.nn_inputs()), self.hidden, self.plan.baro)

    @property
    def flops(self) -> int:
        """FLOPs per sample (:func:`flops_breakdown`, filters excluded)."""
        return int(sum(self.flops_breakdown().values()))

    @property
    def label(self) -> str:
        nn = f" + {self.gain:g} x CFNN2H{self.hidden}" if self.cfnn is not None else ""
        return f"default estimator ({self.plan.base} + bias handling + linear causal correction{nn}; Z {self.z})"

    def estimator_entry(self) -> dict:
        """``meta["estimator"]``: what the model is and how it was chosen."""
        return {"kind": KIND, "base": self.plan.base, "z": self.z, "gain": self.gain, "axes": dict(self.axes),
                "fallback": self.fallback, "bias": to_dict(self.bias), "baro": to_dict(self.baro) if self.plan.baro
                else None, "taus_s": list(self.plan.taus_s), "others": list(self.plan.others),
                "cfnn": None if self.cfnn is None else {"hidden": self.hidden, "inputs": self.plan.nn_inputs(),
                                                         "activation": "logsig"},
                "selection": self.meta.get("selection", {})}

    def tensors(self) -> dict[str, np.ndarray]:
        t = {"lin_W": self.W}
        if self.cfnn is not None:
            t.update({k: self.cfnn[k] for k in CFNN_TENSORS})
        return t

    def metadata(self) -> dict:
        """The full JSON metadata written to the model file."""
        from margnet.core.provenance import code_version

        meta = {"estimator": self.estimator_entry(), "spec": self.spec, "columns": self.columns, "n_in": self.n_in,
                "n_out": 3, "outputs": list(AXES), "output_unit": "m/s2, world ENU", "rate_hz": self.rate_hz,
                "parameters": self.n_params, "flops_per_sample": self.flops, "flops": self.flops_breakdown()}
        for k, v in self.meta.items():
            if k != "selection":
                meta.setdefault(k, v)
        if not meta.get("code_version"):
            meta["code_version"] = code_version()
        return meta

    def check_columns(self, columns, source: str | Path | None = None) -> None:
        """Raise ModelFileError when ``columns`` (a dataset's) differ from the model's."""
        if list(columns) != self.columns:
            raise ModelFileError(f"model was trained on columns {self.columns} ({self.spec}), "
                                 f"but the data gives {list(columns)}", source)

    # -- inference -------------------------------------------------------------------------
    def features(self, X, seg=None) -> list[Derived]:
        """Per-segment features of raw inputs ``X`` (N, n_in)."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_in:
            raise DataError(f"model expects (N, {self.n_in}) inputs ({self.spec}), got shape {X.shape}")
        check_finite("model inputs", X)
        out = []
        for sl in segments(seg, X.shape[0]):
            out.append(derive(split_columns(X[sl], self.spec), self.plan, self.rate_hz, self.bias, self.baro,
                              self.cfnn is not None))
        return out

    def predict(self, X, seg=None, dtype=np.float64, batch: int | None = None) -> np.ndarray:
        """External acceleration (N, 3), m/s^2 world ENU; the causal filters restart where ``seg`` changes.

        ``dtype`` and ``batch`` are accepted for the network estimator's signature (computed in float64).
        """
        del batch
        parts = [combine(d, self.W, self.cfnn, self.gain, self.axes, self.plan.baro) for d in self.features(X, seg)]
        out = np.concatenate(parts) if parts else np.zeros((0, 3))
        return out.astype(dtype, copy=False)

    # -- files -----------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the model file (atomic; same model -> same bytes)."""
        from margnet.nn.modelfile import write_model_file

        return write_model_file(path, self.tensors(), self.metadata())

    @classmethod
    def load(cls, path: str | Path) -> HybridEstimator:
        from margnet.nn.modelfile import read_model_file

        tensors, meta = read_model_file(path)
        return cls.from_file(tensors, meta, path)

    @classmethod
    def from_file(cls, tensors: dict[str, np.ndarray], meta: dict, path=None) -> HybridEstimator:
        """Check a hybrid model file's metadata against its tensors; one ModelFileError line on any mismatch."""
        from margnet.nn.hybrid_file import check_file  # the checks of every entry

        try:
            est = check_file(cls, tensors, meta)
        except ModelFileError as e:
            raise ModelFileError(str(e), path) from None
        except (KeyError, TypeError, ValueError, AttributeError, ConfigError, DataError) as e:
            raise ModelFileError(f"hybrid model metadata lacks or garbles an entry ({type(e).__name__}: {e})",
                                 path) from None
        est.path = None if path is None else Path(path)
        return est
