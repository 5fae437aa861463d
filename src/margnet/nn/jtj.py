"""``J^T J`` and ``J^T e`` of the shallow networks from their Kronecker factors (numpy, CPU).

The Levenberg-Marquardt epoch is dominated by ``J^T J`` over ``N K`` Jacobian rows and
``P`` parameters: ``N K P^2 / 2`` multiply-adds as a symmetric rank-k update. But a row
of ``J`` is not arbitrary. For the weight ``W_m[i, j]`` of layer ``m`` (``j`` runs over the
layer's sources ``s_m = [u, a_l..., 1]``: network input, earlier layers' outputs, bias)

    J[(b, k), (m, i, j)] = delta_m[b, k, i] * s_m[b, j]

with ``delta_m[b, k, i]`` the derivative of weighted output ``k`` of sample ``b`` with
respect to neuron ``i``'s net input (back-propagation). So the block of ``J^T J`` between
layers ``m`` and ``n`` is

    sum_b T_mn[b, i, i'] * S_mn[b, j, j'],   T_mn = sum_k delta_m[b,k,i] delta_n[b,k,i'],
                                               S_mn = s_m[b, j] s_n[b, j'],

i.e. one matrix product ``T^T S`` of shape ``(S_m S_n) x N x (n_m n_n)`` instead of
``N K`` rows of length ``P``. Within one layer (``m = n``) both factors are symmetric in
their own index pair, so only ``i <= i'`` and ``j <= j'`` are formed (about a quarter of the
block). The output layer is linear with ``delta[b, k, u] = w_k [k = u]``: its block with
itself is ``w_u^2 sum_b s s^T`` on the diagonal ``u = u'`` only, and with hidden layer ``m``
``T[b, i, u] = w_u delta_m[b, u, i]``. For CFNN2H34 on 16 inputs this is about 4.5x fewer
multiply-adds than the dense symmetric update (docs/nn.md has the count and the timing).

The products run in ``dtype`` (float32 for speed: BLAS ``sgemm`` runs at about twice the
``dgemm`` rate) over chunks of samples and are accumulated in float64 across chunks, so
the rounding error is that of one chunk's product, not of all ``N`` samples. The result is
``J^T J`` of :func:`margnet.nn._torchnet.jacobian` (same row weighting) to that rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import torch

from margnet.nn import _torchnet as tn
from margnet.nn.models import Architecture, layer_sources


@dataclass(frozen=True)
class _Layer:
    """Layer ``m``'s parameters as a grid: ``idx[i, j]`` = flat position of ``W_m[i, j]``."""

    m: int
    size: int
    idx: np.ndarray  # (size, n_src) int64
    sources: tuple[str, ...]  # "u", "a1", "a2", ..., "1" in column order


def _layers(arch: Architecture, shapes: dict[str, tuple[int, ...]]) -> list[_Layer]:
    """Per layer, the flat index of every (neuron, source column) pair.

    The flat order (:func:`margnet.nn.models.tensor_shapes`) is per layer ``IW{m}``,
    ``LW{m}_{l}`` (l ascending), ``b{m}``, each row-major; the source columns are in the same
    order, so column ``j`` of the grid is column ``j`` of ``[u, a_l..., 1]``.
    """
    base, i = {}, 0
    for k, s in shapes.items():
        base[k] = i
        i += int(np.prod(s))
    out = []
    for m in range(1, len(arch.hidden) + 2):
        has_in, prev = layer_sources(arch, m)
        names = ([f"IW{m}"] if has_in else []) + [f"LW{m}_{l}" for l in prev]
        size = shapes[f"b{m}"][0]
        cols = []
        for name in names:
            w = shapes[name][1]
            cols.append(base[name] + np.arange(size)[:, None] * w + np.arange(w)[None, :])
        cols.append(base[f"b{m}"] + np.arange(size)[:, None])
        srcs = (("u",) if has_in else ()) + tuple(f"a{l}" for l in prev) + ("1",)
        out.append(_Layer(m, size, np.concatenate(cols, axis=1).astype(np.int64), srcs))
    return out


@numba.njit(cache=True)
def _outer(a, c, out, sym):
    """``out[b, p] = sum_k a[b, k, i] c[b, k, j]`` over pairs ``p = (i, j)``, row-major.

    ``sym``: ``a`` is ``c`` and only ``i <= j`` is formed (the order of ``np.triu_indices``).
    The innermost loop runs over contiguous ``j``, so it vectorises; sums are in ``out``'s
    dtype, i.e. the dtype of the block product that consumes them.
    """
    B, K, n1 = a.shape
    n2 = c.shape[2]
    for b in range(B):
        p = 0
        for i in range(n1):
            j0 = i if sym else 0
            if K == 1:
                a0 = a[b, 0, i]
                for j in range(j0, n2):
                    out[b, p + j - j0] = a0 * c[b, 0, j]
            elif K == 3:  # the three outputs in one pass (same order of the sum as below)
                a0, a1, a2 = a[b, 0, i], a[b, 1, i], a[b, 2, i]
                for j in range(j0, n2):
                    out[b, p + j - j0] = a0 * c[b, 0, j] + a1 * c[b, 1, j] + a2 * c[b, 2, j]
            else:
                ai = a[b, 0, i]
                for j in range(j0, n2):
                    out[b, p + j - j0] = ai * c[b, 0, j]
                for k in range(1, K):
                    ai = a[b, k, i]
                    for j in range(j0, n2):
                        out[b, p + j - j0] += ai * c[b, k, j]
            p += n2 - j0
    return out


def _product(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``A^T C`` over the sample axis, larger factor first (OpenBLAS ran a narrow second
    operand 2-8x faster than a narrow first one here)."""
    return A.T @ C if A.shape[1] >= C.shape[1] else (C.T @ A).T


def _tri_map(n: int) -> np.ndarray:
    """``(n, n)`` index of the pair ``(min(i, j), max(i, j))`` in ``np.triu_indices(n)`` order."""
    i, j = np.triu_indices(n)
    out = np.empty((n, n), dtype=np.int64)
    out[i, j] = np.arange(len(i))
    out[j, i] = np.arange(len(i))
    return out


class FactoredJTJ:
    """Accumulates ``J^T J``, ``J^T e`` and the SSE of one network at one weight vector.

    Parameters
    ----------
    arch, shapes : the network's architecture and :func:`tensor_shapes`
    out_weight : (K,) weight per output (``1 / gain``: errors in target units)
    dtype : numpy dtype of the chunk products (float32 or float64); accumulation is float64

    Use: ``acc = f.start(P)``, ``f.chunk(P, U, T, acc)`` per chunk of samples,
    ``sse, je, jj = f.finish(acc)``. The last hidden layer ``h = L - 1`` feeds only the output
    layer, so its ``delta[b, k, i] = w_k W[k, i] sigma'[b, i]`` (``W = LW{L}_{h}``) factors
    into a constant and ``sigma'``: its blocks are formed from ``sigma'`` alone and the
    constants applied in :meth:`finish`.
    """

    def __init__(self, arch: Architecture, shapes: dict[str, tuple[int, ...]], out_weight, dtype=np.float64):
        self.arch = arch
        self.shapes = shapes
        self.layers = {lay.m: lay for lay in _layers(arch, shapes)}
        self.w = np.asarray(out_weight, dtype=np.float64)
        self.dtype = np.dtype(dtype)
        self.n_params = int(sum(int(np.prod(s)) for s in shapes.values()))
        self.L = len(self.layers)
        self.h = self.L - 1
        self.blocks = [(m, n) for m in self.layers for n in self.layers if m <= n]

    def _shape(self, m: int, n: int) -> tuple[int, ...]:
        """Shape of block ``(m, n)``'s accumulator (see :meth:`chunk` for what it holds)."""
        L, h = self.L, self.h
        sm, sn = self.layers[m].size, self.layers[n].size
        nm, nn = self.layers[m].idx.shape[1], self.layers[n].idx.shape[1]
        if n == L:
            if m == L:
                return (nn, nn)
            if m == h:
                return (sm * nm, nn)
            return (sn, sm * nm, nn)
        if m == n:
            # sigma' pairs only for the last hidden layer: its constant is applied in finish
            return (sm * (sm + 1) // 2, nm * (nm + 1) // 2)
        return (sm * sn, nm * nn)

    # -- per chunk -------------------------------------------------------------------------

    def _forward(self, P: dict[str, np.ndarray], U: np.ndarray):
        """Outputs, hidden-layer deltas and per-layer sources of one chunk (numpy views of the
        torch forward / back-propagation the dense Jacobian uses)."""
        Pt = {k: torch.from_numpy(v) for k, v in P.items()}
        Ut = torch.from_numpy(np.ascontiguousarray(U))
        y, acts = tn.forward(self.arch, Pt, Ut, keep=True)
        delta = tn.hidden_deltas(self.arch, Pt, acts, torch.from_numpy(self.w))
        ones = np.ones((U.shape[0], 1))
        src = {}
        for m, lay in self.layers.items():
            parts = [U if s == "u" else ones if s == "1" else acts[int(s[1:])].numpy() for s in lay.sources]
            src[m] = np.concatenate(parts, axis=1)
        return y.numpy(), {m: d.numpy() for m, d in delta.items()}, {m: a.numpy() for m, a in acts.items()}, src

    def start(self, P: dict[str, np.ndarray]) -> dict:
        """Empty float64 accumulators and the constant factors of the last hidden layer at ``P``."""
        W = P[f"LW{self.L}_{self.h}"] * self.w[:, None]  # (K, S_h): w_k W[k, i]
        i, j = np.triu_indices(W.shape[1])
        return {"sse": 0.0,
                "blk": {b: np.zeros(self._shape(*b)) for b in self.blocks},
                "je": {m: np.zeros(lay.idx.shape) for m, lay in self.layers.items()},
                "c_hh": (W[:, i] * W[:, j]).sum(axis=0),  # sum_k w_k^2 W[k, i] W[k, i'], i <= i'
                "c_hL": W * self.w[:, None]}  # (K, S_h): w_u^2 W[u, i]

    def chunk(self, P: dict[str, np.ndarray], U: np.ndarray, T: np.ndarray, acc: dict) -> None:
        """Add one chunk's contributions to ``acc`` (from :meth:`start` at the same ``P``)."""
        y, delta, acts, src = self._forward(P, U)
        e = (T - y) * self.w  # (B, K) errors in target units
        acc["sse"] += float(np.einsum("bk,bk->", e, e))
        dt, L, h, w = self.dtype, self.L, self.h, self.w
        B = U.shape[0]
        # J^T e: sum_b (sum_k delta[b,k,i] e[b,k]) s[b,j]
        for m in self.layers:
            de = e * w if m == L else np.einsum("bki,bk->bi", delta[m], e)
            acc["je"][m] += de.T @ src[m]
        s3 = {m: np.ascontiguousarray(v, dtype=dt)[:, None, :] for m, v in src.items()}  # K = 1
        d3 = {m: np.ascontiguousarray(v, dtype=dt) for m, v in delta.items()}
        a = acts[h]
        sp = np.ascontiguousarray(a * (1.0 - a), dtype=dt)[:, None, :]  # sigma' of the last hidden layer
        for m, n in self.blocks:
            blk = acc["blk"][m, n]
            if n == L:
                # output layer: delta_L[b, k, u] = w_k [k = u], so its rows of J are the Jacobian
                # rows of output u times its sources s_L; the w_u factors are applied in finish
                if m == L:
                    blk += _product(s3[L][:, 0, :], s3[L][:, 0, :])
                elif m == h:  # sigma'[b, i] s_h[b, j] against s_L[b, j']
                    X = _outer(sp, s3[h], np.empty((B, blk.shape[0]), dt), False)
                    blk += _product(X, s3[L][:, 0, :])
                else:  # per output u: delta_m[b, u, i] s_m[b, j] against s_L[b, j']
                    for u in range(blk.shape[0]):
                        X = _outer(d3[m][:, u:u + 1, :], s3[m], np.empty((B, blk.shape[1]), dt), False)
                        blk[u] += _product(X, s3[L][:, 0, :])
                continue
            S = _outer(s3[m], s3[n], np.empty((B, blk.shape[1]), dt), m == n)
            if m == n == h:
                Tm = _outer(sp, sp, np.empty((B, blk.shape[0]), dt), True)
            else:
                Tm = _outer(d3[m], d3[n], np.empty((B, blk.shape[0]), dt), m == n)
            blk += _product(Tm, S)

    # -- assembly --------------------------------------------------------------------------

    def finish(self, acc: dict) -> tuple[float, np.ndarray, np.ndarray]:
        """``(sse, je, jj)`` as float64 arrays in the flat parameter order (not normalised)."""
        P, L, h = self.n_params, self.L, self.h
        jj = np.zeros((P, P))
        je = np.zeros(P)
        for m, lay in self.layers.items():
            je[lay.idx.ravel()] = acc["je"][m].ravel()
        for m, n in self.blocks:
            la, lb = self.layers[m], self.layers[n]
            G = acc["blk"][m, n]
            sa, sb, na, nb = la.size, lb.size, la.idx.shape[1], lb.idx.shape[1]
            if n == L:
                if m == L:  # diagonal blocks u = u': w_u^2 sum_b s s^T; zero between outputs
                    for u in range(sa):
                        jj[np.ix_(la.idx[u], la.idx[u])] = self.w[u] ** 2 * G
                    continue
                if m == h:  # w_u^2 W[u, i] * G[(i, j), j']
                    G = acc["c_hL"][:, :, None, None] * G.reshape(1, sa, na, nb)
                else:  # w_u * G[u, (i, j), j']
                    G = self.w[:, None, None, None] * G.reshape(sb, sa, na, nb)
                # G[u, i, j, j'] -> block[(i, j), (u, j')]
                full = G.transpose(1, 2, 0, 3).reshape(sa * na, sb * nb)
            elif m == n:
                if m == h:
                    G = G * acc["c_hh"][:, None]
                # block[i, j, i', j'] = G[pair(i, i'), pair(j, j')]
                pmap, qmap = _tri_map(sa), _tri_map(na)
                full = G[pmap[:, None, :, None], qmap[None, :, None, :]].reshape(sa * na, sa * na)
                jj[np.ix_(la.idx.ravel(), la.idx.ravel())] = full
                continue
            else:  # G[(i, i'), (j, j')] -> block[(i, j), (i', j')]
                full = G.reshape(sa, sb, na, nb).transpose(0, 2, 1, 3).reshape(sa * na, sb * nb)
            jj[np.ix_(la.idx.ravel(), lb.idx.ravel())] = full
            jj[np.ix_(lb.idx.ravel(), la.idx.ravel())] = full.T
        return acc["sse"], je, jj

    def multiply_adds_per_sample(self) -> int:
        """Multiply-adds per sample of the block products (the epoch's dominant cost)."""
        return int(sum(np.prod(self._shape(*b)) for b in self.blocks))
