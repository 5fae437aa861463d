"""Pearson r per axis: the one score every stage shares (training, metrics, reports).

Kept in ``core`` so that the network layer can watch validation r without importing the
metrics layer above it; :mod:`margnet.metrics.correlation` re-exports both functions.
"""

from __future__ import annotations

import numpy as np

from margnet.core.errors import DataError

#: Axis keys of every r result, in the paper's column order.
AXES = ("X", "Y", "Z", "A")


def pearson_r(a, b, name: str = "series") -> float:
    """Pearson correlation coefficient of two 1-D series (unitless, in [-1, 1]).

    Computed in float64 on mean-centred data (two-pass), which stays accurate when
    the series carry a large common offset such as gravity.

    Raises
    ------
    DataError
        On different lengths, fewer than 2 samples, non-finite values, or a
        constant series (``r`` is undefined there; returning NaN would hide it).
    """
    a = np.asarray(a, dtype=np.float64).ravel()
    b = np.asarray(b, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise DataError(f"{name}: cannot correlate series of lengths {a.size} and {b.size}")
    if a.size < 2:
        raise DataError(f"{name}: need at least 2 samples to correlate, got {a.size}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise DataError(f"{name}: non-finite values (NaN/inf) in the series to correlate")
    da = a - a.mean()
    db = b - b.mean()
    saa = float(da @ da)
    sbb = float(db @ db)
    if saa == 0.0 or sbb == 0.0:
        raise DataError(f"{name}: a series is constant, so its Pearson r is undefined")
    r = float(da @ db) / np.sqrt(saa * sbb)
    # rounding can push |r| a hair past 1 for (anti-)identical series
    return float(np.clip(r, -1.0, 1.0))


def r_xyza(y_true, y_est, name: str = "estimate") -> dict[str, float]:
    """Pearson r per axis and overall: ``{"X", "Y", "Z", "A"}``.

    Parameters
    ----------
    y_true, y_est : array_like, shape (N, 3)
        Reference and estimated acceleration (m/s^2), world ENU columns X, Y, Z.
    name : str
        Label used in error messages.

    Returns
    -------
    dict
        ``r`` for X, Y, Z and for ``A`` = the three axes concatenated (length 3N).
    """
    t = np.asarray(y_true, dtype=np.float64)
    e = np.asarray(y_est, dtype=np.float64)
    if t.ndim != 2 or t.shape[1] != 3 or e.shape != t.shape:
        raise DataError(f"{name}: expected two (N, 3) arrays, got {t.shape} and {e.shape}")
    out = {ax: pearson_r(t[:, i], e[:, i], f"{name} r({ax})") for i, ax in enumerate("XYZ")}
    # column-major ravel = [X; Y; Z] concatenation as in the paper
    out["A"] = pearson_r(t.ravel(order="F"), e.ravel(order="F"), f"{name} r(A)")
    return out
