"""One Adam epoch of a shallow network as a single compiled loop (numba, CPU, one thread).

The networks are small (CFNN2H34: 2567 parameters, ~1.6 M multiply-adds per mini-batch of
256), so a torch training step is dominated by per-operation overhead, not arithmetic:
autograd needs ~40 tensor operations per step, the hand-written backward pass of
:class:`margnet.nn._torchnet.StackedNet` ~25. Here the whole epoch -- gather, forward,
backward, Adam -- is one call with loops the compiler vectorises (docs/nn.md has the
timings). The layout is :class:`StackedNet`'s: activations side by side in a source buffer
``S = [u | a_1 | ...]``, each layer one product over a contiguous slice of ``S`` with its
weights stacked source-major, parameters in that stacked order. The update is
``torch.optim.Adam``'s (betas 0.9 / 0.999, eps 1e-8, bias-corrected, no weight decay) in
the dtype of the arrays.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def adam_epoch(theta, grad, m, v, step, U, T, w2, perm, batch, lr, layers, n_in, width):
    """Run one epoch of mini-batch Adam in place; returns the step counter after it.

    Parameters
    ----------
    theta, grad, m, v : (P,) stacked parameters, gradient buffer, Adam moments (same dtype)
    step : Adam steps done so far
    U, T : (N, n_in), (N, K) processed inputs and targets
    w2 : (K,) squared output weights (errors in target units: ``((T - y) w)^2``)
    perm : (N,) int64 sample order of this epoch (from the caller's torch generator)
    batch : mini-batch size; lr : learning rate of this epoch
    layers : (L, 8) int64 rows ``(lo, hi, dst_lo, dst_hi, W offset, b offset, n_src, size)``,
        ``dst_hi = 0`` for the output layer
    n_in, width : network inputs; width of the source buffer

    The products go to BLAS through ``np.dot`` (a loop nest ran 3x slower than sgemm at these
    sizes); the buffers are column-major so that every layer's source slice ``S[:, lo:hi]`` is
    itself a contiguous matrix.
    """
    dt = theta.dtype
    b1, b2, eps = 0.9, 0.999, 1e-8
    N, K = T.shape[0], T.shape[1]
    L = layers.shape[0]
    for s0 in range(0, N, batch):
        B = min(batch, N - s0)
        S = np.empty((width, B), dtype=dt).T  # (B, width), column-major
        dS = np.zeros((width, B), dtype=dt).T
        for j in range(n_in):
            for r in range(B):
                S[r, j] = U[perm[s0 + r], j]
        y = np.empty((K, B), dtype=dt).T
        # forward
        for li in range(L):
            lo, hi, d0, d1, w0, bo, ns, sz = layers[li]
            W = theta[w0:w0 + ns * sz].reshape((ns, sz))
            bias = theta[bo:bo + sz]
            if d1 > 0:
                z = S[:, d0:d1]
                z[:, :] = np.dot(np.asfortranarray(S[:, lo:hi]), W)
                for i in range(sz):
                    for r in range(B):
                        z[r, i] = 1.0 / (1.0 + np.exp(-(z[r, i] + bias[i])))
            else:
                y[:, :] = np.dot(np.asfortranarray(S[:, lo:hi]), W)
                for i in range(sz):
                    for r in range(B):
                        y[r, i] += bias[i]
        # d loss / d y for loss = mean over B*K of ((y - T) w)^2
        c = 2.0 / (B * K)
        for q in range(K):
            for r in range(B):
                y[r, q] = (y[r, q] - T[perm[s0 + r], q]) * w2[q] * c
        dz = y
        for li in range(L - 1, -1, -1):
            lo, hi, d0, d1, w0, bo, ns, sz = layers[li]
            W = theta[w0:w0 + ns * sz].reshape((ns, sz))
            if d1 > 0:
                dz = np.empty((sz, B), dtype=dt).T
                for i in range(sz):
                    for r in range(B):
                        a = S[r, d0 + i]
                        dz[r, i] = dS[r, d0 + i] * a * (1.0 - a)
            grad[w0:w0 + ns * sz] = np.dot(np.asfortranarray(S[:, lo:hi]).T, np.asfortranarray(dz)).ravel()
            for i in range(sz):
                acc = 0.0
                for r in range(B):
                    acc += dz[r, i]
                grad[bo + i] = acc
            c0 = max(lo, n_in)  # the inputs need no gradient
            if c0 < hi:
                dS[:, c0:hi] += np.dot(np.asfortranarray(dz), np.ascontiguousarray(W[c0 - lo:]).T)
        # Adam, as torch.optim.Adam's single-tensor update
        step += 1
        bc1 = 1.0 - b1 ** step
        bc2s = np.sqrt(1.0 - b2 ** step)
        for p in range(theta.shape[0]):
            g = grad[p]
            m[p] += (g - m[p]) * (1.0 - b1)
            v[p] = v[p] * b2 + (1.0 - b2) * g * g
            theta[p] -= (lr / bc1) * m[p] / (np.sqrt(v[p]) / bc2s + eps)
    return step


def layer_table(sn) -> np.ndarray:
    """The ``layers`` argument of :func:`adam_epoch` from a :class:`StackedNet`."""
    return np.asarray(sn.layers, dtype=np.int64)
