"""Levenberg-Marquardt training with MATLAB ``trainlm`` semantics (paper §2.9).

Per epoch, with ``e = t - y`` the errors in target units over all N training samples and
K outputs (``Ne = N K`` values), ``J = de/d(theta)`` (sign aside) and MSE performance:

* ``jj = J^T J / Ne``, ``je = J^T e / Ne`` (MATLAB normalises both by the number of
  errors when the performance is ``mse``), ``gradient = 2 ||je||``;
* inner loop: ``dx = (jj + mu I)^-1 je`` (plain ``mu I`` as MATLAB, not Marquardt's
  ``mu diag(jj)``); accept when the training MSE drops (and the system was not
  singular), then ``mu = max(mu * mu_dec, 1e-20)``; else ``mu *= mu_inc`` and retry
  while ``mu <= mu_max``;
* after the step: validation check — a lower validation MSE stores the weights and
  resets the failure count, a higher one increments it (equal changes nothing);
* stop tests at the top of each epoch, in MATLAB's order: goal, max epochs, max time,
  min gradient, ``mu >= mu_max``, ``val_fail >= max_fail``; the best-validation weights
  are returned.

``jj`` and ``je`` are accumulated over the training split in chunks of ``chunk``
samples, so memory is ``O(chunk K P + P^2)`` whatever N. On the CPU they come by default
from the Kronecker factors of the Jacobian rows (:mod:`margnet.nn.jtj`, ``LMConfig.jtj``),
chunk products in ``LMConfig.jtj_dtype`` accumulated in float64; the dense reference builds
the full Jacobian and uses BLAS ``dsyrk`` (half the FLOPs of a general product; networks of
>= 1024 parameters), else ``torch.addmm`` (CUDA). Solves are Cholesky factorisations
(``torch.linalg.cholesky_ex``) in float64.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch
from scipy.linalg.blas import dsyrk

from margnet.core.errors import ConfigError
from margnet.nn import _torchnet as tn
from margnet.nn.configs import LMConfig
from margnet.nn.jtj import FactoredJTJ
from margnet.nn.models import Network


class _Data:
    """One split on the training device: processed inputs, processed targets."""

    def __init__(self, U, T, device):
        self.U = torch.as_tensor(np.ascontiguousarray(U), dtype=torch.float64, device=device)
        self.T = torch.as_tensor(np.ascontiguousarray(T), dtype=torch.float64, device=device)

    @property
    def n(self) -> int:
        return int(self.U.shape[0])


class LMTrainer:
    """Levenberg-Marquardt on one network; see the module docstring for the algorithm.

    Parameters
    ----------
    net : initialised network (not modified; the result holds the trained vector)
    out_gain : (K,) mapminmax gains of the outputs; errors are measured in target units
        ``(t - y) / gain`` as MATLAB's ``mse`` with ``normalization = 'none'``
    train, val : ``(U, T)`` processed inputs / targets; ``val`` may be None
    """

    def __init__(self, net: Network, out_gain: np.ndarray, train, val=None, cfg: LMConfig | None = None):
        self.cfg = cfg or LMConfig()
        self.device = tn.resolve_device(self.cfg.device)
        self.net = net
        self.shapes = net.shapes
        self.n_params = net.n_params
        self.w = torch.as_tensor(1.0 / np.asarray(out_gain, dtype=np.float64), device=self.device)
        k = self.cfg.subsample
        # delays are embedded upstream, so a strided subset keeps every sample's history
        self.train = _Data(*(a[::k] for a in train), self.device)
        self.val = None if val is None else _Data(*val, self.device)
        K = net.n_out
        mode = self.cfg.jtj if self.cfg.jtj != "auto" else ("dense" if self.device.type == "cuda" else "factored")
        # chunk sizes measured best on the paper-scale CFNN2H34 epoch (docs/nn.md): the factored
        # path's GEMMs run over the samples, so a longer chunk is a longer inner dimension
        self.chunk = self.cfg.chunk or (16384 if self.device.type == "cuda" else 4096 if mode == "factored" else 2048)
        if mode == "factored" and self.device.type != "cpu":
            raise ConfigError("lm: jtj 'factored' runs on the CPU only (use jtj 'dense' or 'auto' on CUDA)")
        self.factored = None
        if mode == "factored":
            self.factored = FactoredJTJ(net.arch, self.shapes, self.w.cpu().numpy(), np.dtype(self.cfg.jtj_dtype))
            self._U = self.train.U.numpy()
            self._T = self.train.T.numpy()
        else:
            self._J = torch.empty((self.chunk, K, self.n_params), dtype=torch.float64, device=self.device)

    # -- building blocks (public so tests can check them against closed forms) --------------

    def perf(self, x: torch.Tensor, data: _Data) -> float:
        """MSE in target units of parameter vector ``x`` on ``data``."""
        P = tn.unflatten(x, self.shapes)
        sse = torch.zeros((), dtype=torch.float64, device=self.device)
        with torch.no_grad():
            for s in range(0, data.n, 65536):
                y = tn.forward(self.net.arch, P, data.U[s:s + 65536])
                sse += (((data.T[s:s + 65536] - y) * self.w) ** 2).sum()
        return float(sse) / (data.n * self.net.n_out)

    def jejj(self, x: torch.Tensor):
        """``(perf, je, jj, gradient)`` at ``x`` over the training split (normalised by Ne)."""
        if self.factored is not None:
            return self._jejj_factored(x)
        P = tn.unflatten(x, self.shapes)
        n_p, d = self.n_params, self.train
        # dsyrk pays off for large P; below ~1000 parameters OpenBLAS's threading overhead
        # exceeded the saved FLOPs (measured), so small nets use a plain product
        cpu = self.device.type == "cpu" and n_p >= 1024
        JJ = np.zeros((n_p, n_p), order="F") if cpu else torch.zeros((n_p, n_p), dtype=torch.float64,
                                                                      device=self.device)
        JE = torch.zeros(n_p, dtype=torch.float64, device=self.device)
        sse = torch.zeros((), dtype=torch.float64, device=self.device)
        with torch.no_grad():
            for s in range(0, d.n, self.chunk):
                U, T = d.U[s:s + self.chunk], d.T[s:s + self.chunk]
                y, J = tn.jacobian(self.net.arch, P, self.shapes, U, self.w, self._J)
                e = ((T - y) * self.w).reshape(-1)
                JE += J.T @ e
                sse += e @ e
                if cpu:
                    # J is C-ordered (rows, P): its transpose is a Fortran (P, rows) matrix A
                    # and J^T J = A A^T, which dsyrk accumulates into the upper triangle.
                    JJ = dsyrk(1.0, J.numpy().T, beta=1.0, c=JJ, trans=0, lower=0, overwrite_c=1)
                else:
                    JJ.addmm_(J.T, J)
        ne = d.n * self.net.n_out
        if cpu:
            JJ = np.triu(JJ)
            JJ = JJ + np.triu(JJ, 1).T
            JJ = torch.from_numpy(JJ)
        JJ = JJ / ne
        JE = JE / ne
        return float(sse) / ne, JE, JJ, 2.0 * float(torch.linalg.vector_norm(JE))

    def _jejj_factored(self, x: torch.Tensor):
        f, d = self.factored, self.train
        P = {k: v.numpy() for k, v in tn.unflatten(x.cpu(), self.shapes).items()}
        acc = f.start(P)
        for s in range(0, d.n, self.chunk):
            f.chunk(P, self._U[s:s + self.chunk], self._T[s:s + self.chunk], acc)
        sse, je, jj = f.finish(acc)
        ne = d.n * self.net.n_out
        JE = torch.from_numpy(je / ne)
        return sse / ne, JE, torch.from_numpy(jj / ne), 2.0 * float(torch.linalg.vector_norm(JE))

    def step(self, jj: torch.Tensor, je: torch.Tensor, mu: float):
        """Solve ``(jj + mu I) dx = je``; returns ``(dx, ok)``, ``ok`` False if not positive definite.

        MATLAB's backslash flags a singular / badly conditioned system and ``trainlm`` then
        treats the step as failed (raises mu); a failed Cholesky factorisation plays that role.
        """
        A = jj.clone()
        A.diagonal().add_(mu)
        L, info = torch.linalg.cholesky_ex(A)
        if int(info) != 0:
            return None, False
        dx = torch.cholesky_solve(je.unsqueeze(1), L).squeeze(1)
        return dx, bool(torch.isfinite(dx).all())

    # -- the training loop --------------------------------------------------------------------

    def run(self, callback: Callable[[dict, torch.Tensor], None] | None = None) -> tn.TrainResult:
        """Train; ``callback(record, x)`` is called at every epoch's stop check (x: current vector)."""
        threads = torch.get_num_threads()
        if self.device.type == "cpu":
            torch.set_num_threads(1)  # leave the cores to OpenBLAS (see LMConfig)
        try:
            return self._run(callback)
        finally:
            torch.set_num_threads(threads)

    def _run(self, callback) -> tn.TrainResult:
        cfg = self.cfg
        t0 = time.perf_counter()
        x = torch.as_tensor(self.net.get_flat(), dtype=torch.float64, device=self.device).clone()
        perf, je, jj, grad = self.jejj(x)
        vperf = self.perf(x, self.val) if self.val is not None else float("nan")
        best_x, best_v, best_p, best_epoch, val_fail = x.clone(), vperf, perf, 0, 0
        mu = cfg.mu
        history: list[dict] = []
        stopped = ""
        epoch = 0
        for epoch in range(cfg.epochs + 1):
            now = time.perf_counter() - t0
            rec = {"epoch": epoch, "perf": perf, "vperf": vperf, "mu": mu, "gradient": grad,
                   "val_fail": val_fail, "time_s": now}
            history.append(rec)
            if callback is not None:
                callback(rec, x)
            if perf <= cfg.goal:
                stopped = "performance goal met"
            elif epoch == cfg.epochs:
                stopped = "maximum epoch reached"
            elif cfg.max_time_s is not None and now >= cfg.max_time_s:
                stopped = "maximum time elapsed"
            elif grad <= cfg.min_grad:
                stopped = "minimum gradient reached"
            elif mu >= cfg.mu_max:
                stopped = "maximum mu reached"
            elif val_fail >= cfg.max_fail:
                stopped = "validation stop"
            if stopped:
                break
            while mu <= cfg.mu_max:
                dx, ok = self.step(jj, je, mu)
                if ok:
                    x2 = x + dx
                    perf2 = self.perf(x2, self.train)
                    if perf2 < perf:
                        x = x2
                        mu = max(mu * cfg.mu_dec, 1e-20)
                        break
                mu *= cfg.mu_inc
            perf, je, jj, grad = self.jejj(x)
            if self.val is not None:
                vperf = self.perf(x, self.val)
                if vperf < best_v:
                    best_x, best_v, best_epoch, val_fail = x.clone(), vperf, epoch + 1, 0
                elif vperf > best_v:
                    val_fail += 1
                best_p = min(best_p, perf)
            elif perf < best_p:
                best_x, best_p, best_epoch = x.clone(), perf, epoch + 1
        return tn.TrainResult(flat=best_x.cpu().numpy().astype(np.float64), epochs=epoch, stopped=stopped,
                              best_epoch=best_epoch, wall_s=time.perf_counter() - t0, history=history)


def train_lm(net: Network, out_gain, train, val=None, cfg: LMConfig | None = None,
             callback: Callable[[dict, torch.Tensor], None] | None = None) -> tn.TrainResult:
    """Train ``net`` with :class:`LMTrainer`; returns the best-validation parameters."""
    return LMTrainer(net, out_gain, train, val, cfg).run(callback)
