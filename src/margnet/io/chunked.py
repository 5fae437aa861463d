"""Row-chunked array helpers of the log readers: checks and conversions with a bounded working set.

A 1-hour 1 kHz log holds 3.6 M rows; a whole-array ``~np.isfinite(a)``, ``np.abs(a) > lim`` or
``(a * f) @ C.T`` makes full-size temporaries (booleans, float64 copies) beside the arrays the reader
returns. These helpers do the same per block of :data:`CHUNK_ROWS` rows and give the same answers bit
for bit: each output row depends on its input row only (elementwise IEEE operations, a 3-element
reduction per row, a 3 x 3 matmul per row), and the whole-array reductions whose rounding depends on
the length (``np.sum``'s pairwise summation, medians, quantiles) still run once on one full-length
1-D array. The error paths fall back to the whole-array code, so the messages do not change.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

#: rows per block (2^18: 6 MB per float64 (N, 3) block)
CHUNK_ROWS = 1 << 18


def row_blocks(n: int, rows: int | None = None) -> Iterator[slice]:
    """Consecutive slices of at most ``rows`` (default :data:`CHUNK_ROWS`) rows covering ``0..n``."""
    rows = rows or CHUNK_ROWS
    for i in range(0, n, rows):
        yield slice(i, min(i + rows, n))


def all_finite(a: np.ndarray, rows: int | None = None) -> bool:
    """``np.isfinite(a).all()`` block by block (no full-size boolean array)."""
    a = np.asarray(a)
    if a.ndim == 0:
        return bool(np.isfinite(a))
    return all(bool(np.isfinite(a[s]).all()) for s in row_blocks(a.shape[0], rows))


def any_abs_above(a: np.ndarray, limit: float, rows: int | None = None) -> bool:
    """``(np.abs(a) > limit).any()`` block by block."""
    return any(bool((np.abs(a[s]) > limit).any()) for s in row_blocks(a.shape[0], rows))


def any_outside(a: np.ndarray, lo: float, hi: float, rows: int | None = None) -> bool:
    """``((a < lo) | (a > hi)).any()`` block by block."""
    return any(bool(((a[s] < lo) | (a[s] > hi)).any()) for s in row_blocks(a.shape[0], rows))


def row_norms(a: np.ndarray, rows: int | None = None) -> np.ndarray:
    """``np.linalg.norm(a, axis=1)`` of an ``(N, k)`` array, block by block into one ``(N,)`` array."""
    out = np.empty(a.shape[0], dtype=float)
    for s in row_blocks(a.shape[0], rows):
        out[s] = np.linalg.norm(a[s], axis=1)
    return out


def scaled_rotated(a: np.ndarray, scale, factor, C: np.ndarray, out: np.ndarray | None = None,
                   rows: int | None = None) -> np.ndarray:
    """``((a * scale) * factor) @ C.T`` block by block, into ``out`` (may be ``a`` itself; default new).

    ``a`` is ``(N, 3)``; the result is a C-contiguous float64 ``(N, 3)`` array.
    """
    if out is None:
        out = np.empty(a.shape, dtype=float)
    Ct = C.T
    for s in row_blocks(a.shape[0], rows):
        out[s] = ((a[s] * scale) * factor) @ Ct
    return out


def scaled(a: np.ndarray, scale, factor=None, out: np.ndarray | None = None, rows: int | None = None) -> np.ndarray:
    """``a * scale`` (then ``* factor`` when given) block by block, into ``out`` (may be ``a``; default new)."""
    if out is None:
        out = np.empty(a.shape, dtype=float)
    for s in row_blocks(a.shape[0], rows):
        v = a[s] * scale
        out[s] = v if factor is None else v * factor
    return out


def first_not_increasing(t: np.ndarray, rows: int | None = None) -> tuple[int, int]:
    """``(i, count)`` of the steps ``t[i + 1] - t[i] <= 0``: the first one's ``i`` (-1 if none) and how many."""
    first, count = -1, 0
    n = t.shape[0]
    for s in row_blocks(max(n - 1, 0), rows):
        bad = np.flatnonzero(t[s.start + 1:s.stop + 1] - t[s] <= 0)
        if bad.size:
            count += int(bad.size)
            if first < 0:
                first = s.start + int(bad[0])
    return first, count


def first_above(t: np.ndarray, limit: float, rows: int | None = None) -> tuple[int, int]:
    """``(i, count)`` of the steps ``t[i + 1] - t[i] > limit`` (the first one's ``i``, -1 if none)."""
    first, count = -1, 0
    n = t.shape[0]
    for s in row_blocks(max(n - 1, 0), rows):
        big = np.flatnonzero(t[s.start + 1:s.stop + 1] - t[s] > limit)
        if big.size:
            count += int(big.size)
            if first < 0:
                first = s.start + int(big[0])
    return first, count


def median_step(t: np.ndarray) -> float:
    """``float(np.median(np.diff(t)))`` with one full-length temporary instead of two."""
    return float(np.median(np.diff(t), overwrite_input=True))


def sosfiltfilt_1d(sos: np.ndarray, x: np.ndarray, rows: int | None = None) -> np.ndarray:
    """``scipy.signal.sosfiltfilt(sos, x)`` of a 1-D ``x`` (odd padding, default length), block by block.

    The forward pass runs block by block carrying the filter state (``sosfilt``'s ``zi`` / ``zf``:
    the same recursion, sample by sample, as one call), the backward pass likewise over the reversed
    forward output, in place: one full-length array (``len(x) + 2 * pad``) instead of scipy's three.
    Returns a view into that array.
    """
    from scipy.signal import sosfilt, sosfilt_zi, sosfiltfilt

    sos = np.atleast_2d(np.asarray(sos, dtype=float))
    ntaps = 2 * sos.shape[0] + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    edge = 3 * ntaps
    n = x.shape[0]
    if x.ndim != 1 or x.dtype != np.float64 or n <= edge or sos.shape[1] != 6:
        return sosfiltfilt(sos, x)  # scipy's own path (and errors)
    left = 2 * x[0:1] - x[edge:0:-1]
    right = 2 * x[-1:] - x[-2:-(edge + 2):-1]
    zi = sosfilt_zi(sos)
    y = np.empty(n + 2 * edge, dtype=float)
    z = zi * left[0:1]
    y[:edge], z = sosfilt(sos, left, zi=z)
    for s in row_blocks(n, rows):
        y[edge + s.start:edge + s.stop], z = sosfilt(sos, x[s], zi=z)
    y[edge + n:], z = sosfilt(sos, right, zi=z)
    z = zi * y[-1:]
    size = y.shape[0]
    for s in row_blocks(size, rows):
        lo, hi = size - s.stop, size - s.start
        r, z = sosfilt(sos, y[lo:hi][::-1], zi=z)
        y[lo:hi] = r[::-1]
    return y[edge:edge + n]
