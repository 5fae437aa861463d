"""The fast trainer (default for sweeps): Adam, or subsampled LM, or L-BFGS.

Adam is the default: on the paper-scale dataset it ends at the test r(A) of LM on every
8th training sample in less time per network (figures over 5 seeds: docs/nn.md, Measured).
``method = "lm"`` runs :mod:`margnet.nn.lm` (``trainlm``) on every ``subsample``-th
training sample: the LM epoch cost scales with the samples, while 22 000 samples still
over-determine CFNN2H34's 2567 parameters 25 times.

Adam (``method = "adam"``): same objective as LM (MSE in target units, i.e. processed errors divided by the output
gains) and the same best-validation rule, but first-order steps on shuffled
mini-batches, in float32 by default. Per epoch: one pass over the shuffled training
split, then the validation MSE; a lower one stores the weights. The learning rate
follows a cosine from ``lr`` to ``lr_final`` over ``epochs`` and is cut by
``plateau_factor`` when the validation MSE has not improved for ``plateau`` epochs;
training stops after ``patience`` epochs without improvement, at ``epochs``, or at
``max_time_s``. ``method = "lbfgs"`` instead runs full-batch L-BFGS (float64, strong
Wolfe line search), evaluated for the comparison in docs/nn.md.

Everything random (the shuffles) comes from a ``torch.Generator`` seeded with ``seed``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import torch

from margnet.core.errors import ConfigError
from margnet.nn import _torchnet as tn
from margnet.nn import adam_cpu
from margnet.nn.configs import FastConfig, LMConfig
from margnet.nn.models import Network


def train_fast(net: Network, out_gain, train, val=None, cfg: FastConfig | None = None, seed: int = 0,
               callback: Callable[[dict, torch.Tensor], None] | None = None) -> tn.TrainResult:
    """Train ``net`` (not modified) on processed ``train = (U, T)``; returns the best-validation vector.

    ``out_gain`` are the output mapminmax gains; ``val = (U, T)`` or None (then the
    training MSE decides the best epoch and the stopping). ``callback(record, x)`` is called
    after every epoch with the current parameter vector.
    """
    cfg = cfg or FastConfig()
    if cfg.method == "lm":
        from margnet.nn.lm import train_lm  # lazy: pulls scipy BLAS, only method='lm' needs it

        lm_cfg = LMConfig(epochs=cfg.epochs, max_fail=cfg.patience_or_default, max_time_s=cfg.max_time_s,
                          device=cfg.device, subsample=cfg.subsample)
        return train_lm(net, out_gain, train, val, lm_cfg, callback=callback)
    threads = torch.get_num_threads()
    tn.set_threads(cfg.threads)
    try:
        return _train(net, out_gain, train, val, cfg, seed, callback)
    finally:
        torch.set_num_threads(threads)


class _Adam:
    """``torch.optim.Adam`` (betas 0.9 / 0.999, eps 1e-8, no weight decay), same update
    arithmetic, on the stacked parameters of :class:`~margnet.nn._torchnet.StackedNet` with a
    hand-written gradient: on the CPU a whole epoch is one compiled loop
    (:func:`margnet.nn.adam_cpu.adam_epoch`), on CUDA ~25 tensor operations per mini-batch."""

    def __init__(self, net: Network, x: torch.Tensor, batch: int, lr: float, data):
        self.sn = tn.StackedNet(net.arch, net.shapes, net.n_in)
        self.cpu = x.device.type == "cpu"
        self.perm = torch.as_tensor(self.sn.perm, device=x.device)
        self.inv = torch.as_tensor(self.sn.inv, device=x.device)
        self.theta = x[self.perm].clone()
        self.grad = torch.zeros_like(self.theta)
        self.m = torch.zeros_like(self.theta)
        self.v = torch.zeros_like(self.theta)
        self.U, self.T, w = data
        self.w = w
        if self.cpu:
            self.np = tuple(t.numpy() for t in (self.theta, self.grad, self.m, self.v, self.U, self.T))
            self.w2 = (w * w).numpy()
            self.table = adam_cpu.layer_table(self.sn)
        # work buffers of the torch-op steps (the CUDA path; tests run it on the CPU too)
        self.S = torch.empty((batch, self.sn.width), dtype=x.dtype, device=x.device)
        self.dS = torch.empty_like(self.S)
        self.t = 0

    def epoch(self, perm: torch.Tensor, batch: int, lr: float) -> None:
        """One pass over the training split in the order ``perm``."""
        if self.cpu:
            th, g, m, v, U, T = self.np
            self.t = adam_cpu.adam_epoch(th, g, m, v, self.t, U, T, self.w2, perm.numpy(), batch, lr,
                                         self.table, self.sn.n_in, self.sn.width)
            return
        perm = perm.to(self.theta.device)
        for i in range(0, perm.shape[0], batch):
            idx = perm[i:i + batch]
            self.step(self.U[idx], self.T[idx], self.w, lr)

    def step(self, U: torch.Tensor, T: torch.Tensor, w: torch.Tensor, lr: float, b1: float = 0.9,
             b2: float = 0.999, eps: float = 1e-8) -> None:
        """One mini-batch step with torch operations (the CUDA path; also a reference in tests)."""
        self.sn.loss_grad(self.theta, self.grad, U, T, w, self.S, self.dS)
        self.t += 1
        self.m.lerp_(self.grad, 1 - b1)
        self.v.mul_(b2).addcmul_(self.grad, self.grad, value=1 - b2)
        denom = (self.v.sqrt() / (1 - b2 ** self.t) ** 0.5).add_(eps)
        self.theta.addcdiv_(self.m, denom, value=-lr / (1 - b1 ** self.t))

    def flat(self) -> torch.Tensor:
        """The current parameters in the flat :func:`tensor_shapes` order."""
        return self.theta[self.inv]


def _train(net, out_gain, train, val, cfg, seed, callback) -> tn.TrainResult:
    device = tn.resolve_device("cpu" if cfg.device == "auto" else cfg.device)
    dtype = torch.float32 if cfg.dtype == "float32" else torch.float64
    if cfg.method == "lbfgs":
        dtype = torch.float64
    U, T = (torch.as_tensor(np.ascontiguousarray(a), dtype=dtype, device=device) for a in train)
    if val is not None:
        Uv, Tv = (torch.as_tensor(np.ascontiguousarray(a), dtype=dtype, device=device) for a in val)
    w = torch.as_tensor(1.0 / np.asarray(out_gain, dtype=np.float64), dtype=dtype, device=device)
    x = torch.as_tensor(net.get_flat(), dtype=dtype, device=device).clone().requires_grad_(True)
    shapes, arch = net.shapes, net.arch

    def mse(xv, Ua, Ta):
        with torch.no_grad():
            P = tn.unflatten(xv, shapes)
            s = 0.0
            for i in range(0, Ua.shape[0], 65536):
                e = (Ta[i:i + 65536] - tn.forward(arch, P, Ua[i:i + 65536])) * w
                s += float((e.double() ** 2).sum())
            return s / (Ua.shape[0] * Ta.shape[1])

    gen = torch.Generator(device="cpu").manual_seed(int(seed))
    t0 = time.perf_counter()
    best = x.detach().clone()
    perf = mse(x, U, T)
    vperf = mse(x, Uv, Tv) if val is not None else perf
    best_v, best_epoch, since, since_cut = vperf, 0, 0, 0
    history = [{"epoch": 0, "perf": perf, "vperf": vperf, "lr": cfg.lr, "time_s": 0.0}]
    if callback is not None:
        callback(history[-1], x.detach())
    stopped = "maximum epoch reached"
    epoch = 0
    if cfg.method == "adam":
        adam = _Adam(net, x.detach(), min(cfg.batch, U.shape[0]), cfg.lr, (U, T, w))
    elif cfg.method == "lbfgs":
        opt = torch.optim.LBFGS([x], lr=1.0, max_iter=20, history_size=20, line_search_fn="strong_wolfe")
    else:
        raise ConfigError(f"fast: unknown method {cfg.method!r} (valid: adam, lbfgs)")
    scale = 1.0
    N = U.shape[0]
    for epoch in range(1, cfg.epochs + 1):
        lr = (cfg.lr_final + 0.5 * (cfg.lr - cfg.lr_final) * (1 + math.cos(math.pi * (epoch - 1) / cfg.epochs)))
        lr *= scale
        if cfg.method == "adam":
            adam.epoch(torch.randperm(N, generator=gen), cfg.batch, lr)
            with torch.no_grad():
                x.copy_(adam.flat())
        else:
            def closure():
                opt.zero_grad(set_to_none=True)
                e = (T - tn.forward(arch, tn.unflatten(x, shapes), U)) * w
                loss = (e * e).mean()
                loss.backward()
                return loss
            opt.step(closure)
        perf = mse(x, U, T)
        vperf = mse(x, Uv, Tv) if val is not None else perf
        now = time.perf_counter() - t0
        if not math.isfinite(perf):
            stopped = "diverged (non-finite training MSE)"
            break
        if vperf < best_v:
            best, best_v, best_epoch, since, since_cut = x.detach().clone(), vperf, epoch, 0, 0
        else:
            since += 1
            since_cut += 1
            if since_cut >= cfg.plateau:
                scale *= cfg.plateau_factor
                since_cut = 0
        history.append({"epoch": epoch, "perf": perf, "vperf": vperf, "lr": lr, "time_s": now})
        if callback is not None:
            callback(history[-1], x.detach())
        if since >= cfg.patience_or_default:
            stopped = "validation stop"
            break
        if cfg.max_time_s is not None and now >= cfg.max_time_s:
            stopped = "maximum time elapsed"
            break
    return tn.TrainResult(flat=best.double().cpu().numpy(), epochs=epoch, stopped=stopped, best_epoch=best_epoch,
                          wall_s=time.perf_counter() - t0, history=history)
