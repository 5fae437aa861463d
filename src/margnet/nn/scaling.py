"""MATLAB's default input/output processing: ``removeconstantrows`` then ``mapminmax``.

For each kept column ``j`` (columns whose training range is zero are dropped, as
``removeconstantrows`` does)::

    u_j = (ymax - ymin) * (x_j - xmin_j) / (xmax_j - xmin_j) + ymin      # apply, ymin=-1, ymax=1
    x_j = (u_j - ymin) * (xmax_j - xmin_j) / (ymax - ymin) + xmin_j      # reverse

i.e. ``u = gain * (x - xmin) + ymin`` with ``gain = (ymax - ymin) / (xmax - xmin)``.
Settings are fitted on the training split only (MATLAB fits them on all the data it is
given; fitting on training data keeps the test split unseen). With ``enabled=False`` the
map is the identity (``xmin = 0``, ``gain = 1``, ``ymin = 0``) and no column is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from margnet.core.errors import DataError, ModelFileError


@dataclass
class MinMax:
    """Fitted settings of removeconstantrows + mapminmax over ``n`` columns.

    Attributes
    ----------
    n : number of raw columns
    keep : indices of the columns that are used (in order)
    xmin, xmax : training range of the kept columns (their units)
    ymin, ymax : processed range (-1, 1), or (0, 2) with ``enabled=False`` (gain 1)
    enabled : False for the identity map
    """

    n: int
    keep: np.ndarray
    xmin: np.ndarray
    xmax: np.ndarray
    ymin: float = -1.0
    ymax: float = 1.0
    enabled: bool = True

    @classmethod
    def fit(cls, X: np.ndarray, enabled: bool = True, remove_constant: bool = True,
            name: str = "inputs") -> MinMax:
        """Fit on training data ``X`` (N, n)."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[0] == 0:
            raise DataError(f"{name}: need a non-empty (N, n) array to fit scaling, got shape {X.shape}")
        n = X.shape[1]
        if not enabled:
            return cls(n, np.arange(n), np.zeros(n), np.full(n, 2.0), 0.0, 2.0, False)
        lo, hi = X.min(axis=0), X.max(axis=0)
        keep = np.flatnonzero(hi > lo) if remove_constant else np.arange(n)
        if keep.size == 0:
            raise DataError(f"{name}: every column is constant over the training split")
        lo, hi = lo[keep], hi[keep]
        # a constant column kept on purpose maps to ymin (MATLAB's mapminmax does the same)
        hi = np.where(hi > lo, hi, lo + 2.0)
        return cls(n, keep, lo, hi)

    @property
    def gain(self) -> np.ndarray:
        return (self.ymax - self.ymin) / (self.xmax - self.xmin)

    @property
    def n_kept(self) -> int:
        return int(self.keep.size)

    def apply(self, X: np.ndarray) -> np.ndarray:
        """Raw (N, n) -> processed (N, n_kept)."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n:
            raise DataError(f"expected (N, {self.n}) values, got shape {X.shape}")
        return (X[:, self.keep] - self.xmin) * self.gain + self.ymin

    def reverse(self, U: np.ndarray) -> np.ndarray:
        """Processed (N, n_kept) -> raw units (N, n); only valid when nothing was dropped."""
        if self.n_kept != self.n:
            raise ValueError("reverse needs all columns kept")
        return (np.asarray(U, dtype=np.float64) - self.ymin) / self.gain + self.xmin

    def to_dict(self) -> dict:
        """JSON-ready settings (floats round-trip exactly through JSON)."""
        return {"method": "mapminmax" if self.enabled else "none", "n": self.n,
                "keep": [int(i) for i in self.keep], "xmin": [float(v) for v in self.xmin],
                "xmax": [float(v) for v in self.xmax], "ymin": float(self.ymin), "ymax": float(self.ymax)}

    @classmethod
    def from_dict(cls, d: dict, where: str = "scaling") -> MinMax:
        """Inverse of :meth:`to_dict`; raises :class:`ModelFileError` on inconsistent settings."""
        try:
            n = int(d["n"])
            keep = np.asarray(d["keep"], dtype=np.int64)
            xmin = np.asarray(d["xmin"], dtype=np.float64)
            xmax = np.asarray(d["xmax"], dtype=np.float64)
            ymin, ymax = float(d["ymin"]), float(d["ymax"])
            method = d["method"]
        except (KeyError, TypeError, ValueError) as e:
            raise ModelFileError(f"{where}: malformed scaling settings ({e!s})") from None
        if method not in ("mapminmax", "none"):
            raise ModelFileError(f"{where}: unknown scaling method {method!r}")
        if keep.ndim != 1 or xmin.shape != keep.shape or xmax.shape != keep.shape:
            raise ModelFileError(f"{where}: keep/xmin/xmax lengths differ ({keep.size}, {xmin.size}, {xmax.size})")
        if keep.size == 0 or keep.min() < 0 or keep.max() >= n or np.any(np.diff(keep) <= 0):
            raise ModelFileError(f"{where}: kept column indices are not increasing within 0..{n - 1}")
        if not (np.all(np.isfinite(xmin)) and np.all(np.isfinite(xmax)) and np.all(xmax > xmin) and ymax > ymin):
            raise ModelFileError(f"{where}: ranges must be finite with xmax > xmin and ymax > ymin")
        return cls(n, keep, xmin, xmax, ymin, ymax, method == "mapminmax")
