"""Torch forward pass and analytic per-output Jacobian of the shallow networks (internal).

Both trainers work on a flat float parameter vector laid out as
:func:`margnet.nn.models.tensor_shapes`; :func:`unflatten` gives views into it, so a
step on the vector is a step on the weights.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import torch

from margnet.core.errors import ConfigError
from margnet.nn.models import Architecture, layer_sources


def resolve_device(device: str) -> torch.device:
    """``"auto"`` -> CUDA when available else CPU; ``"cpu"``; ``"cuda"`` (must exist)."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device 'cuda' requested but torch sees no CUDA device")
    if device not in ("cpu", "cuda"):
        raise ConfigError(f"unknown device {device!r} (valid: auto, cpu, cuda)")
    return torch.device(device)


def set_threads(threads: int | None) -> None:
    """Fix torch's intra-op thread count (results are reproducible for a fixed count)."""
    if threads is not None:
        if threads < 1:
            raise ConfigError(f"threads must be >= 1, got {threads}")
        torch.set_num_threads(int(threads))


def default_threads() -> int:
    """Threads used when none are given: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def unflatten(x: torch.Tensor, shapes: dict[str, tuple[int, ...]]) -> dict[str, torch.Tensor]:
    """Name -> view of the flat vector ``x`` with the given shapes (no copies)."""
    out, i = {}, 0
    for k, s in shapes.items():
        n = int(np.prod(s))
        out[k] = x[i:i + n].view(s)
        i += n
    return out


def forward(arch: Architecture, P: dict[str, torch.Tensor], U: torch.Tensor, keep: bool = False):
    """Processed outputs (B, K) of the network; with ``keep`` also the hidden activations."""
    n_layers = len(arch.hidden) + 1
    acts: dict[int, torch.Tensor] = {}
    y = None
    for m in range(1, n_layers + 1):
        has_in, prev = layer_sources(arch, m)
        z = P[f"b{m}"]
        if has_in:
            z = torch.addmm(z, U, P[f"IW{m}"].T)
        for l in prev:
            z = torch.addmm(z, acts[l], P[f"LW{m}_{l}"].T)
        if m < n_layers:
            acts[m] = torch.sigmoid(z)
        else:
            y = z
    return (y, acts) if keep else y


def hidden_deltas(arch: Architecture, P: dict[str, torch.Tensor], acts: dict[int, torch.Tensor],
                  out_weight: torch.Tensor) -> dict[int, torch.Tensor]:
    """``delta[m][b, k, i] = d(w_k y_k[b]) / d(net input of neuron i of hidden layer m)``.

    Back-propagation of the weighted outputs; the output layer's own ``delta`` is
    ``w_k [k = i]`` (linear), applied here as ``w_k LW{L}_m[k, :]``.
    """
    n_layers = len(arch.hidden) + 1
    delta: dict[int, torch.Tensor] = {}
    for m in range(n_layers - 1, 0, -1):
        g = None
        for j in range(m + 1, n_layers + 1):
            if m in layer_sources(arch, j)[1]:
                W = P[f"LW{j}_{m}"]
                c = (out_weight[:, None] * W).unsqueeze(0) if j == n_layers else delta[j] @ W
                g = c if g is None else g + c
        a = acts[m]
        delta[m] = g * (a * (1.0 - a)).unsqueeze(1)
    return delta


def jacobian(arch: Architecture, P: dict[str, torch.Tensor], shapes: dict[str, tuple[int, ...]],
             U: torch.Tensor, out_weight: torch.Tensor, J: torch.Tensor | None = None):
    """Outputs and the Jacobian of the *weighted* outputs w.r.t. every parameter.

    Parameters
    ----------
    U : (B, n_in) processed inputs
    out_weight : (K,) factor per output (``1 / gain`` turns processed outputs into target
        units, so the Jacobian is that of the error in target units, as MATLAB's)
    J : optional preallocated (B, K, n_params) buffer

    Returns
    -------
    y : (B, K) processed outputs; J : (B * K, n_params), row ``b * K + k`` = d(w_k y_k[b]) / d theta
    """
    n_layers = len(arch.hidden) + 1
    y, acts = forward(arch, P, U, keep=True)
    B, K = y.shape
    n_params = sum(int(np.prod(s)) for s in shapes.values())
    delta = hidden_deltas(arch, P, acts, out_weight)
    delta[n_layers] = torch.diag_embed(out_weight).expand(B, K, K)
    if J is None or J.shape[0] < B:
        J = torch.empty((B, K, n_params), dtype=U.dtype, device=U.device)
    J = J[:B]
    i = 0
    for name, s in shapes.items():
        n = int(np.prod(s))
        m = int(name[1:].split("_")[0]) if name[0] == "b" else int(name[2:].split("_")[0])
        if name.startswith("b"):
            src = None
        elif name.startswith("IW"):
            src = U
        else:
            src = acts[int(name.split("_")[1])]
        blk = J[:, :, i:i + n]
        if src is None:
            blk.copy_(delta[m])
        else:
            torch.mul(delta[m].unsqueeze(-1), src[:, None, None, :], out=blk.view(B, K, s[0], s[1]))
        i += n
    return y, J.view(B * K, n_params)


@dataclass
class TrainResult:
    """What a trainer hands back.

    Attributes
    ----------
    flat : best parameters (float64, :func:`tensor_shapes` order)
    epochs : training epochs run
    stopped : why training stopped (MATLAB's wording for LM)
    best_epoch : epoch whose weights were kept (best validation performance)
    wall_s : wall time of the training loop, s
    history : one dict per epoch (epoch, perf, vperf, val_r, time_s, plus trainer fields)
    """

    flat: np.ndarray
    epochs: int
    stopped: str
    best_epoch: int
    wall_s: float
    history: list[dict] = field(default_factory=list)


class StackedNet:
    """The network as one GEMM per layer over a source buffer, with a hand-written backward pass.

    The activations live side by side in ``S = [u | a_1 | a_2 | ...]``; every layer's sources
    are one contiguous slice of ``S`` (a prefix for the cascade nets, the previous layer for
    the FTDNN), so layer ``m`` is ``z = S[:, lo:hi] @ W_m + b_m`` with ``W_m`` its input and
    layer weights stacked. The parameters are kept in that stacked order (``perm`` maps the
    flat :func:`tensor_shapes` order to it); element-wise optimisers such as Adam do the same
    arithmetic in either order. A training step is then ~15 tensor operations instead of
    autograd's graph over the per-weight products (about 3x faster per mini-batch, docs/nn.md).

    Parameters
    ----------
    arch : the architecture; shapes : its :func:`tensor_shapes`; n_in : network inputs
    """

    def __init__(self, arch: Architecture, shapes: dict[str, tuple[int, ...]], n_in: int):
        sizes = [*arch.hidden, shapes[f"b{len(arch.hidden) + 1}"][0]]
        offs = np.cumsum([n_in, *sizes])  # column where layer m's outputs start in S: offs[m - 1]
        base, i = {}, 0
        for k, s in shapes.items():
            base[k] = i
            i += int(np.prod(s))
        self.n_in, self.width = int(n_in), int(offs[-2])
        self.layers = []  # (lo, hi, dst_lo, dst_hi, W offset, b offset, n_src, size)
        perm, pos = [], 0
        for m, size in enumerate(sizes, start=1):
            has_in, prev = layer_sources(arch, m)
            names = ([f"IW{m}"] if has_in else []) + [f"LW{m}_{l}" for l in prev]
            lo = 0 if has_in else int(offs[prev[0] - 1])
            hi = int(offs[prev[-1]]) if prev else n_in
            n_src = hi - lo
            # W_m[j, i] = block[i, j]: source-major, neuron-minor
            for name in names:
                w = shapes[name][1]
                perm.append((base[name] + np.arange(size)[None, :] * w + np.arange(w)[:, None]).ravel())
            perm.append(base[f"b{m}"] + np.arange(size))
            dst = (int(offs[m - 1]), int(offs[m])) if m < len(sizes) else (0, 0)
            self.layers.append((lo, hi, *dst, pos, pos + n_src * size, n_src, size))
            pos += n_src * size + size
        self.perm = np.concatenate(perm)
        if sorted(self.perm.tolist()) != list(range(pos)):  # pragma: no cover - layout invariant
            raise ValueError("stacked layout is not a permutation of the flat parameters")
        self.inv = np.argsort(self.perm)

    def views(self, theta: torch.Tensor):
        """``[(W_m, b_m)]`` views into a stacked parameter (or gradient) vector."""
        return [(theta[w0:w0 + n * s].view(n, s), theta[b0:b0 + s]) for _, _, _, _, w0, b0, n, s in self.layers]

    def loss_grad(self, theta: torch.Tensor, grad: torch.Tensor, U: torch.Tensor, T: torch.Tensor,
                  w: torch.Tensor, S: torch.Tensor, dS: torch.Tensor) -> None:
        """Gradient of ``mean(((T - y) w)^2)`` over the batch into ``grad`` (stacked order).

        ``S``, ``dS`` are work buffers of at least (B, width) rows/columns.
        """
        B = U.shape[0]
        S, dS = S[:B], dS[:B]
        S[:, : self.n_in] = U
        P, G = self.views(theta), self.views(grad)
        y = None
        for (lo, hi, d0, d1, *_), (W, b) in zip(self.layers, P, strict=True):
            z = torch.addmm(b, S[:, lo:hi], W)
            if d1:
                torch.sigmoid(z, out=S[:, d0:d1])
            else:
                y = z
        dz = (y - T) * (w * w * (2.0 / (B * T.shape[1])))
        dS.zero_()
        for m in range(len(self.layers) - 1, -1, -1):
            lo, hi, d0, d1, *_ = self.layers[m]
            W, _ = P[m]
            gW, gb = G[m]
            if d1:
                a = S[:, d0:d1]
                dz = dS[:, d0:d1] * a * (1.0 - a)
            torch.mm(S[:, lo:hi].T, dz, out=gW)
            torch.sum(dz, 0, out=gb)
            c0 = max(lo, self.n_in)  # no gradient needed for the inputs
            if c0 < hi:
                dS[:, c0:hi].addmm_(dz, W[c0 - lo:].T)
