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
def _logsig_column(z, bias, tmp, ni, fast):
    """``z[:] = logsig(z + bias)`` in place over one contiguous column of the source buffer.

    ``fast`` (float32 training): ``exp`` by Cody-Waite range reduction and the Cephes
    ``expf`` polynomial, ``2^n`` added to the exponent bits through an int32 view, in three
    loops the compiler vectorises (max relative error of the logistic ~1.5e-7, float32's own
    rounding; a scalar libm ``exp`` per neuron and sample was a third of the step's time).
    Otherwise (float64) the exact ``1 / (1 + exp(-x))``.
    """
    B = z.shape[0]
    if not fast:
        for r in range(B):
            z[r] = 1.0 / (1.0 + np.exp(-(z[r] + bias)))
        return
    one = np.float32(1.0)
    half = np.float32(0.5)
    l2e = np.float32(1.44269504088896341)
    c1 = np.float32(0.693359375)
    c2 = np.float32(-2.12194440e-4)
    lo = np.float32(-87.0)
    hi = np.float32(87.0)
    for r in range(B):
        x = -(z[r] + bias)
        x = min(max(x, lo), hi)
        n = np.floor(x * l2e + half)
        q = x - n * c1 - n * c2
        p = np.float32(1.9875691500e-4)
        p = p * q + np.float32(1.3981999507e-3)
        p = p * q + np.float32(8.3334519073e-3)
        p = p * q + np.float32(4.1665795894e-2)
        p = p * q + np.float32(1.6666665459e-1)
        p = p * q + np.float32(5.0000001201e-1)
        tmp[r] = p * q * q + q + one
        ni[r] = np.int32(n)
    bits = tmp.view(np.int32)
    for r in range(B):
        bits[r] += ni[r] << 23
    for r in range(B):
        z[r] = one / (one + tmp[r])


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

    The buffers are stored transposed (``St[j]`` = source column ``j`` over the batch), so the
    element-wise loops run over contiguous rows and vectorise; the products go to BLAS through
    ``np.dot`` on contiguous blocks (loop nests ran 3x slower than sgemm at these sizes).
    """
    dt = theta.dtype
    b1, b2, eps = 0.9, 0.999, 1e-8
    N, K = T.shape[0], T.shape[1]
    L = layers.shape[0]
    fast = theta.itemsize == 4  # float32 training: the vectorised logistic
    tmp = np.empty(batch, dtype=np.float32)
    ni = np.empty(batch, dtype=np.int32)
    for s0 in range(0, N, batch):
        B = min(batch, N - s0)
        St = np.empty((width, B), dtype=dt)  # St[j, r]: source column j of sample r
        dSt = np.zeros((width, B), dtype=dt)
        idx = perm[s0:s0 + B]
        for j in range(n_in):
            row = St[j]
            for r in range(B):
                row[r] = U[idx[r], j]
        yt = np.empty((K, B), dtype=dt)
        # forward: z^T = W^T S^T
        for li in range(L):
            lo, hi, d0, d1, w0, bo, ns, sz = layers[li]
            W = theta[w0:w0 + ns * sz].reshape((ns, sz))
            zt = np.dot(np.ascontiguousarray(W.T), np.ascontiguousarray(St[lo:hi]))  # (sz, B)
            if d1 > 0:
                for i in range(sz):
                    St[d0 + i] = zt[i]
                    _logsig_column(St[d0 + i], theta[bo + i], tmp[:B], ni[:B], fast)
            else:
                for i in range(sz):
                    bi = theta[bo + i]
                    row = zt[i]
                    for r in range(B):
                        yt[i, r] = row[r] + bi
        # d loss / d y for loss = mean over B*K of ((y - T) w)^2
        c = 2.0 / (B * K)
        for q in range(K):
            f = dt.type(w2[q] * c)
            row = yt[q]
            for r in range(B):
                row[r] = (row[r] - T[idx[r], q]) * f
        dzt = yt
        for li in range(L - 1, -1, -1):
            lo, hi, d0, d1, w0, bo, ns, sz = layers[li]
            W = theta[w0:w0 + ns * sz].reshape((ns, sz))
            if d1 > 0:
                dzt = np.empty((sz, B), dtype=dt)
                for i in range(sz):
                    a = St[d0 + i]
                    g = dSt[d0 + i]
                    out = dzt[i]
                    for r in range(B):
                        out[r] = g[r] * a[r] * (1.0 - a[r])
            # dW = S[:, lo:hi]^T dz = St[lo:hi] dz; db = sum over the batch
            grad[w0:w0 + ns * sz] = np.dot(np.ascontiguousarray(St[lo:hi]), np.ascontiguousarray(dzt.T)).ravel()
            for i in range(sz):
                row = dzt[i]
                acc = 0.0
                for r in range(B):
                    acc += row[r]
                grad[bo + i] = acc
            c0 = max(lo, n_in)  # the inputs need no gradient
            if c0 < hi:
                dSt[c0:hi] += np.dot(np.ascontiguousarray(W[c0 - lo:]), dzt)
        # Adam, as torch.optim.Adam's single-tensor update: the scalars in the parameters'
        # dtype, as torch applies them to a float32 tensor (and so that the loop vectorises)
        step += 1
        c1 = dt.type(1.0 - b1)
        c2 = dt.type(b2)
        c3 = dt.type(1.0 - b2)
        bc2s = dt.type(np.sqrt(1.0 - b2 ** step))
        lr_t = dt.type(lr / (1.0 - b1 ** step))
        ep = dt.type(eps)
        for p in range(theta.shape[0]):
            g = grad[p]
            mp = m[p] + (g - m[p]) * c1
            vp = v[p] * c2 + c3 * g * g
            m[p] = mp
            v[p] = vp
            theta[p] -= lr_t * mp / (np.sqrt(vp) / bc2s + ep)
    return step


def layer_table(sn) -> np.ndarray:
    """The ``layers`` argument of :func:`adam_epoch` from a :class:`StackedNet`."""
    return np.asarray(sn.layers, dtype=np.int64)
