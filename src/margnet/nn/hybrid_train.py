"""Training of the default estimator (:class:`~margnet.nn.hybrid.HybridEstimator`), selected by position error.

:func:`fit_hybrid` takes the train and validation :class:`~margnet.core.records.ChannelTable` and a
**validation score** callable, injected by the caller (the network layer does not integrate
trajectories; :func:`margnet.real.default.train_default` builds it from
:mod:`margnet.metrics`): ``score(pred) -> (H, 3)`` median position errors (m) per horizon and
axis of a prediction on the validation rows. Everything is relative to the bias-handled base
filter: per axis ``s_j = mean_h err_j(h) / err_base_j(h)`` (1.0 = no gain).

Steps (seeded, deterministic: same inputs and seeds -> same model bytes):

1. the base: ``cfg.base``, or for ``"auto"`` every base the table carries
   (:func:`~margnet.nn.hybrid.base_candidates`: 9-axis filters with ``Mag``, else or with ``no_mag``
   6-axis ones), each taken through steps 2-4 (cheap: closed forms and one validation score each);
   the candidate whose start point (with its per-axis fallback and Z choice) has the lowest mean
   over horizons and axes of its error relative to the best candidate's is trained, the others'
   scores are recorded (``selection["base"]``);
2. causal features per scenario (:func:`margnet.nn.hybrid.derive`), CFNN inputs standardised
   on the training split;
3. the start point: per axis, ridge regression of ``target - a0`` on the EMA bank (no intercept);
   with ``init`` (fine-tuning, ``margnet train --init MODEL``) the model's base, taus, Z filter,
   bias / baro settings, CFNN (gain, standardisation) and, per axis, its linear weights -- unless
   on that axis the ridge solution on the new training data scores better on the new validation
   split (a row that does not transfer restarts there; ``selection["start"]``);
4. Z: where the dataset has ``Baro``, the barometric Z is used when it beats both the
   bias-handled base and the start point's Z on validation; otherwise Z is learned like X and Y;
5. per seed: Adam (cosine learning rate, a fixed number of epochs) on chunks of ``chunk_s``,
   loss ``MSE + lam * sum_w MSE(box_w mean of the error)``, linear path and CFNN2 jointly (a fresh
   CFNN's output layer starts at zero, so training starts at the start point); snapshots at the
   start and every ``eval_every`` epochs;
6. every snapshot with every output gain of the CFNN part in ``gains`` is scored on validation
   (mean over the learned axes); the best candidate with gain 0 (the linear path) is kept unless
   the best with a gain > 0 beats it by ``gate`` (5 %) (:func:`select_candidate`): this picks the
   early-stopping epoch and the gain; per-axis fallback: an axis whose score is not below 1
   outputs the bias-handled base (a CFNN all of whose axes fall back is dropped: gain 0);
7. among seeds: the lowest mean per-axis score (fallback axes count 1.0).
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import ConfigError, DataError, check_finite
from margnet.core.records import ChannelTable
from margnet.features import channels as ch
from margnet.nn.hybrid import (
    AXES,
    Derived,
    HybridConfig,
    HybridEstimator,
    Plan,
    base_candidates,
    combine,
    derive,
    plan_for,
    segments,
    split_columns,
)

#: ``score(pred (N_val, 3)) -> (H, 3)`` median position errors (m) per horizon and axis.
ScoreFn = Callable[[np.ndarray], np.ndarray]
ALL = {ax: "corrected" for ax in AXES}


@dataclass
class SeedRun:
    """One seed's selected model and how it was chosen (validation scores relative to the base)."""

    seed: int
    model: HybridEstimator
    score: float
    axis_scores: list[float]
    gain: float
    best_epoch: int
    scores: list[list]  # [epoch, gain, per-axis scores] of every candidate
    wall_s: float

    def summary(self) -> dict:
        return {"seed": self.seed, "score": self.score, "axis_scores": self.axis_scores, "gain": self.gain,
                "axes": dict(self.model.axes), "best_epoch": self.best_epoch,
                "candidates": self.scores,
                "wall_s": self.wall_s}


@dataclass
class HybridFit:
    """All seeds' runs; ``model`` is the best's (lowest validation score, earlier seed on ties)."""

    runs: list[SeedRun]
    best: SeedRun
    selection: dict
    wall_s: float
    extra: dict = field(default_factory=dict)

    @property
    def model(self) -> HybridEstimator:
        return self.best.model

    @property
    def seeds(self) -> list[int]:
        return [r.seed for r in self.runs]


def ridge_weights(bank: np.ndarray, resid: np.ndarray, ridge: float) -> np.ndarray:
    """Per-axis ridge regression (no intercept): ``W[j] = (Z'Z + ridge N I)^-1 Z' resid_j``, ``Z = bank[:, j]``."""
    n, _, k = bank.shape
    W = np.zeros((3, k))
    for j in range(3):
        Z = bank[:, j, :]
        W[j] = np.linalg.solve(Z.T @ Z + ridge * n * np.eye(k), Z.T @ resid[:, j])
    return W


def select_candidate(scores: dict[tuple[int, float], float], gate: float) -> tuple[int, float]:
    """``(epoch, gain)`` of the selected snapshot, from validation scores keyed by ``(epoch, gain)`` (lower is better).

    The best gain-0 candidate (the linear path alone) is kept unless the best candidate with a
    gain > 0 beats it by the fraction ``gate``; ties go to the earlier epoch and the smaller gain.
    ``scores`` must hold at least one gain-0 candidate.
    """
    keys = sorted(scores)
    zero = [k for k in keys if k[1] == 0]
    if not zero:
        raise ConfigError("candidate scores hold no gain-0 entry")
    best0 = min(zero, key=lambda k: scores[k])
    more = [k for k in keys if k[1] > 0]
    if more:
        best = min(more, key=lambda k: scores[k])
        if scores[best] <= (1.0 - gate) * scores[best0]:
            return int(best[0]), float(best[1])
    return int(best0[0]), 0.0


def _check_table(t, name: str) -> ChannelTable:
    if not isinstance(t, ChannelTable) or not t.spec or not t.rate_hz:
        raise DataError(f"{name}: the default estimator needs a ChannelTable with its spec and rate "
                        "(Dataset.table(spec, split))")
    if ch.skipped(t.spec):
        raise DataError(f"{name}: spec {t.spec!r} skips columns; the default estimator reads whole channels")
    check_finite(f"{name} inputs", t.X)
    check_finite(f"{name} targets", t.Y)
    return t


def _features(t: ChannelTable, plan, cfg: HybridConfig, cfnn: bool) -> list[Derived]:
    return [derive(split_columns(t.X[sl], t.spec), plan, float(t.rate_hz), cfg.bias, cfg.baro, cfnn)
            for sl in segments(t.seg, t.n)]


def _chunks(lengths: Sequence[int], rate: float, cfg: HybridConfig) -> list[np.ndarray]:
    """Sample indices (into the stacked training arrays) of every training chunk."""
    L, short = round(cfg.chunk_s * rate), round(cfg.min_chunk_s * rate)
    out, off = [], 0
    for n in lengths:
        for st in range(0, max(1, n - L // 2), L):
            stop = min(n, st + L)
            if stop - st >= short:
                out.append(np.arange(off + st, off + stop))
        off += n
    if not out:
        raise DataError(f"training split: no scenario of at least min_chunk_s = {cfg.min_chunk_s:g} s")
    return out


@dataclass
class _Start:
    """One base's causal features and its start point (the ridge solution, or the ``--init`` model's weights)."""

    plan: Plan
    f_tr: list[Derived]
    f_va: list[Derived]
    A0: np.ndarray
    B: np.ndarray
    W0: np.ndarray
    U: np.ndarray | None
    mu: np.ndarray | None
    sd: np.ndarray | None
    cfnn0: dict | None  # the init model's CFNN (standardisation included), else None
    gain0: float
    base_err: np.ndarray  # (H, 3) the bias-handled base's validation errors (m)
    s_start: np.ndarray  # (3,) the start point's per-axis score
    z_info: dict
    z_baro: bool
    start_err: np.ndarray  # (H, 3) the start point's errors with the per-axis fallback and the Z choice (m)
    origin: dict | None = None  # fine-tuning: per-axis scores of the init model's and the ridge's rows, the pick

    def predict(self, W, cfnn, gain, axes, zb) -> np.ndarray:
        return np.concatenate([combine(d, W, cfnn, gain, axes, zb) for d in self.f_va])


def _start(train: ChannelTable, validation: ChannelTable, errors, cfg: HybridConfig, plan: Plan,
           init: HybridEstimator | None) -> _Start:
    hidden = init.hidden if init is not None and init.cfnn is not None else cfg.hidden
    use_nn = hidden > 0
    f_tr, f_va = _features(train, plan, cfg, use_nn), _features(validation, plan, cfg, use_nn)
    A0, B = np.concatenate([d.a0 for d in f_tr]), np.concatenate([d.bank for d in f_tr])
    W0 = ridge_weights(B, train.Y - A0, cfg.ridge)
    cfnn0, gain0, mu, sd, U = None, 0.0, None, None, None
    if init is not None and init.cfnn is not None:
        cfnn0, gain0 = dict(init.cfnn), float(init.gain)
        mu, sd = cfnn0["nn_mu"], cfnn0["nn_sd"]
    if use_nn:
        U = np.concatenate([d.nn for d in f_tr])
        if mu is None:
            mu, sd = U.mean(axis=0), U.std(axis=0)
            sd = np.where(sd > 1e-9, sd, 1.0)
        U = (U - mu) / sd
    st = _Start(plan, f_tr, f_va, A0, B, W0, U, mu, sd, cfnn0, gain0, np.zeros((0, 3)), np.zeros(3), {}, False,
                np.zeros((0, 3)))
    st.base_err = np.maximum(errors(np.concatenate([d.a0 for d in f_va])), 1e-12)
    e0 = errors(st.predict(W0, cfnn0, gain0, ALL, False))
    st.s_start = (e0 / st.base_err).mean(axis=0)
    if init is not None:
        # fine-tuning: per axis, the model's weights, unless the ridge solution on the new training data
        # scores better there on the new validation (a row that does not transfer restarts from the ridge)
        W_i = np.array(init.W, dtype=np.float64)
        e_i = errors(st.predict(W_i, cfnn0, gain0, ALL, False))
        s_i = (e_i / st.base_err).mean(axis=0)
        pick = st.s_start < s_i
        st.origin = {"init": [float(v) for v in s_i], "ridge": [float(v) for v in st.s_start],
                     "start": ["ridge" if p else "init" for p in pick]}
        W0 = np.where(pick[:, None], W0, W_i)
        st.W0 = W0
        e0 = np.where(pick[None, :], e0, e_i)
        st.s_start = np.where(pick, st.s_start, s_i)
    st.z_info = {"start" if init is not None else "ridge": float(st.s_start[2])}
    best = np.where(st.s_start < 1.0, e0, st.base_err)
    if plan.baro:
        ez = errors(st.predict(W0, cfnn0, gain0, ALL, True))
        s_zb = float((ez[:, 2] / st.base_err[:, 2]).mean())
        st.z_info["baro"] = s_zb
        st.z_baro = s_zb < min(1.0, float(st.s_start[2]))
        if st.z_baro:
            best[:, 2] = ez[:, 2]
    st.z_info["chosen"] = f"{plan.z_filter}+baro" if st.z_baro else "learned"
    if not st.z_baro:
        st.plan = dataclasses.replace(plan, baro=False)
    st.start_err = best
    return st


def _choose(starts: list[_Start]) -> tuple[int, dict]:
    """Index of the best start and the per-candidate record: per horizon and axis, each candidate's start
    error over the smallest of all candidates'; a candidate's score is their mean (ties: the first)."""
    ref = np.maximum(np.min(np.stack([s.start_err for s in starts]), axis=0), 1e-12)
    scores = [float(np.mean(s.start_err / ref)) for s in starts]
    k = int(np.argmin(scores))
    cands = {s.plan.base: {"score": scores[i], "errors_m": s.start_err.tolist(),
                           "axis_scores": [float(v) for v in s.s_start], "z": s.z_info["chosen"]}
             for i, s in enumerate(starts)}
    return k, cands


def init_plan(init: HybridEstimator, tokens, cfg: HybridConfig) -> Plan:
    """The plan of a fine-tuning run from ``init`` on a dataset with channel ``tokens``: the model's base,
    EMA taus and Z filter; its CFNN inputs when it has a CFNN (a fresh CFNN reads the base's kind);
    ``Baro`` where the dataset has it. DataError naming a channel the model reads and the dataset lacks."""
    p = init.plan
    if cfg.no_mag:
        bad = [t for t in ch.parse(init.spec) + [p.base] if ch.needs_mag(t)]
        if bad:
            raise ConfigError(f"--no-mag: the --init model reads {bad[0]}, a magnetometer channel "
                              f"(its inputs {init.spec})")
    toks = set(tokens)
    need = ["Acc", "Gyr", ch.quat_token(p.base), p.base]
    if init.cfnn is not None:
        need += ["IMUf", *p.others]
    missing = [t for t in need if t not in toks]
    if missing:
        raise DataError(f"--init: the model reads channel {missing[0]!r} ({init.spec}), the dataset has "
                        f"{' '.join(tokens)}")
    base_plan = plan_for(tokens, dataclasses.replace(cfg, base=p.base, z_filter=p.z_filter, taus_s=p.taus_s,
                                                      hidden=0), p.base)
    others = p.others if init.cfnn is not None else base_plan.others
    return dataclasses.replace(base_plan, taus_s=tuple(p.taus_s), others=tuple(others))


def init_config(init: HybridEstimator, cfg: HybridConfig) -> HybridConfig:
    """``cfg`` with what a fine-tuning run keeps from ``init``: base, Z filter, EMA taus, bias and baro settings,
    and the CFNN size when it has one."""
    ch_ = {"base": init.plan.base, "z_filter": init.plan.z_filter, "taus_s": tuple(init.plan.taus_s),
           "bias": init.bias}
    if init.plan.baro:
        ch_["baro"] = init.baro
    if init.cfnn is not None:
        ch_["hidden"] = init.hidden
    return dataclasses.replace(cfg, **ch_)


def fit_hybrid(train: ChannelTable, validation: ChannelTable, score: ScoreFn, cfg: HybridConfig | None = None,
               seeds: Sequence[int] = (0, 1, 2), callback: Callable[[dict], None] | None = None,
               init: HybridEstimator | None = None) -> HybridFit:
    """Train and select the default estimator (module docstring).

    Parameters
    ----------
    train, validation : ChannelTable (``Dataset.table(spec, split)``) holding at least ``Acc``,
        ``Gyr``, a base filter's ``q`` and ``a`` (and ``IMUf`` with a CFNN); the other filters of the
        base's kind and ``Baro`` are used where present
    score : validation score callable (see :data:`ScoreFn`), on ``validation``'s rows
    cfg : :class:`~margnet.nn.hybrid.HybridConfig`; ``base="auto"`` tries every base the table carries
        (:func:`~margnet.nn.hybrid.base_candidates`) at its ridge start and trains the best
    seeds : seeds of the CFNN's initial weights and the chunk order (at least one)
    callback : called with ``{"seed", "epoch", "loss"}`` after every epoch (progress)
    init : fine-tuning: start from this model (its base, taus, Z filter, bias / baro settings, linear
        weights and CFNN) instead of the ridge solution; ``cfg`` gives the rest (epochs, lr, ...)

    Returns
    -------
    HybridFit
    """
    cfg = cfg or HybridConfig()
    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds must be distinct and at least one, got {seeds}")
    t0 = time.perf_counter()
    train, validation = _check_table(train, "training split"), _check_table(validation, "validation split")
    if validation.columns != train.columns:
        raise DataError(f"validation table has columns of {validation.spec!r}, the training table {train.spec!r}")
    rate = float(train.rate_hz)
    toks = ch.parse(train.spec)
    if init is not None:
        if abs(float(init.rate_hz) - rate) > 1e-9 * rate:
            raise DataError(f"--init: the model runs at {init.rate_hz:g} Hz, the dataset at {rate:g} Hz")
        cfg = init_config(init, cfg)
        if init.cfnn is None and "IMUf" not in toks:
            cfg = dataclasses.replace(cfg, hidden=0)  # no fresh CFNN without its IMUf input
        plans = [init_plan(init, toks, cfg)]
        mode = "init"
    else:
        plans = [plan_for(toks, cfg, b) for b in base_candidates(toks, cfg)]
        mode = "auto" if cfg.base == "auto" else "fixed"

    def errors(pred) -> np.ndarray:
        e = np.asarray(score(pred), dtype=np.float64)
        if e.ndim != 2 or e.shape[1] != 3 or not np.all(np.isfinite(e)):
            raise DataError(f"validation score must give finite (horizons, 3) errors, got shape {e.shape}")
        return e

    starts = [_start(train, validation, errors, cfg, p, init) for p in plans]
    k, cands = _choose(starts)
    st = starts[k]
    del starts
    plan, z_baro, z_info, base_err = st.plan, st.z_baro, st.z_info, st.base_err
    use_nn = st.U is not None

    def rel(pred) -> np.ndarray:
        return (errors(pred) / base_err).mean(axis=0)

    learned = [0, 1] if z_baro else [0, 1, 2]
    ctx = {"A0": st.A0, "B": st.B, "Y": train.Y, "U": st.U, "W0": st.W0, "nn0": st.cfnn0, "init": init is not None,
           "hidden": 0 if not use_nn else (init.hidden if st.cfnn0 is not None else cfg.hidden),
           "chunks": _chunks([len(d.a0) for d in st.f_tr], rate, cfg), "rate": rate}
    init_meta = None
    if init is not None:
        init_meta = {"model": None if init.path is None else str(init.path), "spec": init.spec,
                     "base": init.plan.base, "gain": init.gain, "axes": dict(init.axes),
                     "dataset": (init.meta.get("dataset") or {}).get("path")}
        if init.path is not None and init.path.is_file():
            init_meta["sha256"] = hashlib.sha256(init.path.read_bytes()).hexdigest()

    runs = []
    for seed in seeds:
        ts = time.perf_counter()
        snaps = _train_seed(ctx, cfg, seed, callback)
        gains = tuple(float(g) for g in cfg.gains) if use_nn else (0.0,)
        snap, per = {}, {}
        for ep, W, nn in snaps:
            if nn is not None:
                nn = dict(nn, nn_mu=st.mu, nn_sd=st.sd)
            snap[ep] = (W, nn)
            # at the ridge start the CFNN's output is zero; an init model's CFNN is not
            for g in gains if (ep > 0 or st.cfnn0 is not None) else (0.0,):
                per[(ep, g)] = rel(st.predict(W, nn, g, ALL, z_baro))
        best_ep, gain = select_candidate({k: float(np.mean(v[learned])) for k, v in per.items()}, cfg.gate)
        W, nn = snap[best_ep]
        s = per[(best_ep, gain)]
        axes, axis_scores = {}, []
        for j, ax in enumerate(AXES):
            if j == 2 and z_baro:
                axes[ax], sc = "corrected", z_info["baro"]
            else:
                axes[ax] = "corrected" if s[j] < 1.0 else "fallback"
                sc = float(s[j]) if axes[ax] == "corrected" else 1.0
            axis_scores.append(float(sc))
        if gain > 0 and all(axes[AXES[j]] == "fallback" for j in learned):
            gain = 0.0  # every axis the CFNN feeds falls back: the model need not read (or compute) it
        spec = "".join(plan.tokens(gain > 0))
        training = {"trainer": "adam", "config": to_dict(cfg), "seed": seed, "seeds": seeds, "epochs": cfg.epochs,
                    "best_epoch": int(best_ep), "samples": {"train": train.n, "validation": validation.n},
                    "chunks": len(ctx["chunks"])}
        if init_meta is not None:
            training["init"] = init_meta
        meta = {"training": training}
        if train.source is not None:
            meta["dataset"] = train.source.to_meta()
        model = HybridEstimator(spec, rate, plan, W, nn if gain > 0 else None, gain, axes, cfg.bias, cfg.baro, meta)
        runs.append(SeedRun(seed=seed, model=model, score=float(np.mean(axis_scores)), axis_scores=axis_scores,
                            gain=gain, best_epoch=int(best_ep),
                            scores=[[int(e), float(g), [float(v) for v in sv]] for (e, g), sv in per.items()],
                            wall_s=time.perf_counter() - ts))
    best = min(runs, key=lambda r: r.score)  # min keeps the first of equal scores: the earlier seed
    selection = {"score": "per axis: mean over the horizons of the median position error relative to the "
                          "bias-handled base filter (1.0 = no gain)",
                 "base_errors_m": base_err.tolist(), "ridge": [float(v) for v in st.s_start], "z": z_info,
                 "selected_seed": best.seed,
                 "seeds": {str(r.seed): {k: v for k, v in r.summary().items() if k != "wall_s"} for r in runs}}
    if st.origin is not None:
        selection.update(st.origin)  # "init", "ridge": per-axis scores of either start; "start": the pick
    if mode != "fixed":
        selection["base"] = {"mode": mode, "chosen": plan.base, "candidates": cands,
                             "score": "per candidate: mean over horizons and axes of its start point's validation "
                                      "position error (per-axis fallback, Z choice) over the smallest of all "
                                      "candidates' (1.0 = best everywhere)"}
    for r in runs:
        r.model.meta["selection"] = selection
    return HybridFit(runs=runs, best=best, selection=selection, wall_s=time.perf_counter() - t0)


def _train_seed(ctx: dict, cfg: HybridConfig, seed: int, callback) -> list[tuple[int, np.ndarray, dict | None]]:
    """Adam on the linear path (+ CFNN2); snapshots ``(epoch, W, cfnn tensors)`` at the checkpoints."""
    import torch  # lazy: keeps `import margnet.nn` torch-free

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(int(seed))
        rng = np.random.default_rng(int(seed))
        f32 = torch.float32
        A0, B, Y = (torch.tensor(ctx[k], dtype=f32) for k in ("A0", "B", "Y"))
        W = torch.nn.Parameter(torch.tensor(ctx["W0"], dtype=f32))
        params = [W]
        h = int(ctx["hidden"])
        nn0 = ctx.get("nn0")
        if h:
            U = torch.tensor(ctx["U"], dtype=f32)
            d = U.shape[1]
            l1, l2, lo = torch.nn.Linear(d, h), torch.nn.Linear(d + h, h), torch.nn.Linear(d + 2 * h, 3)
            if nn0 is None:  # a fresh CFNN starts with a zero output: training starts at the linear path
                torch.nn.init.zeros_(lo.weight)
                torch.nn.init.zeros_(lo.bias)
            else:  # fine-tuning: the init model's CFNN
                with torch.no_grad():
                    for lay, w, bias in ((l1, ("IW1",), "b1"), (l2, ("IW2", "LW2_1"), "b2"),
                                         (lo, ("IW3", "LW3_1", "LW3_2"), "b3")):
                        lay.weight.copy_(torch.tensor(np.concatenate([nn0[k] for k in w], axis=1), dtype=f32))
                        lay.bias.copy_(torch.tensor(nn0[bias], dtype=f32))
            params += [*l1.parameters(), *l2.parameters(), *lo.parameters()]

        def forward(idx):
            out = A0[idx] + (B[idx] * W).sum(-1)
            if h:
                u = U[idx]
                h1 = torch.sigmoid(l1(u))
                h2 = torch.sigmoid(l2(torch.cat([u, h1], 1)))
                out = out + lo(torch.cat([u, h1, h2], 1))
            return out

        def snapshot(ep):
            Wn = W.detach().double().numpy().copy()
            if not h:
                return ep, Wn, None
            w2, wo = l2.weight.detach().double().numpy(), lo.weight.detach().double().numpy()
            nn = {"IW1": l1.weight.detach().double().numpy().copy(), "b1": l1.bias.detach().double().numpy().copy(),
                  "IW2": w2[:, :d].copy(), "LW2_1": w2[:, d:].copy(), "b2": l2.bias.detach().double().numpy().copy(),
                  "IW3": wo[:, :d].copy(), "LW3_1": wo[:, d:d + h].copy(), "LW3_2": wo[:, d + h:].copy(),
                  "b3": lo.bias.detach().double().numpy().copy()}
            return ep, Wn, nn

        chunks = ctx["chunks"]
        boxes = [round(b * ctx["rate"]) for b in cfg.box_s]
        opt = torch.optim.Adam(params, lr=cfg.lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=cfg.epochs)
        snaps = [snapshot(0)]
        if ctx.get("init"):  # the init model itself, exactly (not its float32 copy)
            snaps = [(0, np.array(ctx["W0"], dtype=np.float64), None if nn0 is None else
                      {k: np.array(v, dtype=np.float64) for k, v in nn0.items() if k not in ("nn_mu", "nn_sd")})]
        nb = max(1, len(chunks) // cfg.batch_chunks)
        for ep in range(cfg.epochs):
            total = 0.0
            for b in np.array_split(rng.permutation(len(chunks)), nb):
                idx = torch.from_numpy(np.concatenate([chunks[i] for i in b]))
                e = forward(idx) - Y[idx]
                loss, off = 0.0, 0
                for i in b:
                    n = len(chunks[i])
                    ej = e[off:off + n]
                    off += n
                    li = (ej ** 2).mean()
                    c = torch.cat([torch.zeros(1, 3, dtype=f32), ej.cumsum(0)])
                    for w in boxes:
                        if w <= n:
                            li = li + cfg.lam * (((c[w:] - c[:-w]) / w) ** 2).mean()
                    loss = loss + li
                loss = loss / len(b)
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += float(loss.detach())
            sched.step()
            if callback is not None:
                callback({"seed": seed, "epoch": ep + 1, "loss": total / nb})
            if (ep + 1) % cfg.eval_every == 0 or ep + 1 == cfg.epochs:
                snaps.append(snapshot(ep + 1))
        return snaps
    finally:
        torch.set_num_threads(threads)


__all__ = ["HybridFit", "ScoreFn", "SeedRun", "fit_hybrid", "init_config", "init_plan", "ridge_weights",
           "select_candidate"]
