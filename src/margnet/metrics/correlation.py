"""Pearson correlation metrics of estimated vs true acceleration (paper §2.8).

The paper scores every estimator by the Pearson correlation coefficient ``r``
between the reference (true external) acceleration and the estimate, per world
axis X, Y, Z and overall ``A``, where ``A`` is the correlation of the three axes
*concatenated* (``A = [X; Y; Z]``, one series of length 3N). ``r`` is unitless and
invariant to a per-series offset and positive scale, but ``A`` is not invariant to
*per-axis* offsets: an estimate whose Z axis carries +9.81 m/s^2 of gravity scores
a low ``r(A)`` even when each axis alone correlates well. That is how the paper's
raw-sensor baseline gets ``r(A) = 0.265`` below all of its per-axis values, and why
:func:`baseline_estimate` compares the raw accelerometer channel as it is.

Results are plain dicts ``{"X": r, "Y": r, "Z": r, "A": r}`` (JSON-ready);
:func:`aggregate` turns several seeds into ``{"mean": {...}, "sd": {...}, "n": k}``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from margnet.core.errors import DataError
from margnet.core.stats import AXES, pearson_r, r_xyza

__all__ = ["AXES", "BASELINES", "pearson_r", "r_xyza"]

#: Baselines the paper compares against (Table 4) plus VQF; each is a dataset channel.
BASELINES = ("Acc", "GRDa", "EKFa", "VQFa")


def baseline_estimate(arrays: Mapping[str, np.ndarray], name: str) -> np.ndarray:
    """The (N, 3) acceleration estimate of a baseline, taken from dataset channels.

    ``"GRDa"``, ``"EKFa"``, ``"VQFa"`` are the filters' world-frame external
    accelerations (eq. 7). ``"Acc"`` is the raw accelerometer channel *as measured*
    (body-frame specific force, gravity included): the paper's "Sensor acceleration
    (Acc)" row compares it directly with the world-frame target, which is what its
    ``r(A) = 0.265`` (below every per-axis value) implies; see the module docstring.
    """
    if name not in BASELINES:
        raise DataError(f"unknown baseline {name!r} (valid: {', '.join(BASELINES)})")
    if name not in arrays:
        raise DataError(f"baseline {name!r}: channel missing from the dataset arrays")
    est = np.asarray(arrays[name], dtype=np.float64)
    if est.ndim != 2 or est.shape[1] != 3:
        raise DataError(f"baseline {name!r}: expected an (N, 3) channel, got {est.shape}")
    return est


def baseline_r(arrays: Mapping[str, np.ndarray], name: str, target_key: str = "target") -> dict[str, float]:
    """r of a baseline against the target, computed exactly as for the networks."""
    if target_key not in arrays:
        raise DataError(f"baseline {name!r}: target channel {target_key!r} missing")
    return r_xyza(arrays[target_key], baseline_estimate(arrays, name), name)


def concat_arrays(per_scenario: Iterable[Mapping[str, np.ndarray]], keys: Iterable[str]) -> dict[str, np.ndarray]:
    """Concatenate the named channels of several scenarios in order (one split)."""
    keys = list(keys)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    for sc in per_scenario:
        for k in keys:
            if k not in sc:
                raise DataError(f"channel {k!r} missing from a scenario")
            parts[k].append(np.asarray(sc[k], dtype=np.float64))
    if not keys or not parts[keys[0]]:
        raise DataError("no scenarios to concatenate")
    return {k: np.concatenate(v, axis=0) for k, v in parts.items()}


def aggregate(results: Iterable[Mapping[str, float]]) -> dict:
    """Mean and sample sd (ddof = 1) over seeds of ``{"X","Y","Z","A"}`` dicts.

    Returns ``{"mean": {...}, "sd": {...}, "n": k}``; with one seed ``sd`` values are
    ``None`` (JSON null: undefined, not zero).
    """
    rows = list(results)
    if not rows:
        raise DataError("no results to aggregate")
    keys = [k for k in AXES if all(k in r for r in rows)]
    if not keys:
        raise DataError("results hold none of the axes X, Y, Z, A")
    vals = {k: np.array([float(r[k]) for r in rows]) for k in keys}
    for k, v in vals.items():
        if not np.all(np.isfinite(v)):
            raise DataError(f"non-finite r({k}) among the results to aggregate")
    n = len(rows)
    mean = {k: float(v.mean()) for k, v in vals.items()}
    sd = {k: (float(v.std(ddof=1)) if n > 1 else None) for k, v in vals.items()}
    return {"mean": mean, "sd": sd, "n": n}


def aggregate_vectors(vectors: Iterable) -> dict:
    """Mean and sample sd over seeds of equal-length vectors (e.g. Table 7 ``[x, y, z]``)."""
    arr = np.array([np.asarray(v, dtype=np.float64) for v in vectors])
    if arr.size == 0:
        raise DataError("no vectors to aggregate")
    if not np.all(np.isfinite(arr)):
        raise DataError("non-finite values among the vectors to aggregate")
    n = arr.shape[0]
    return {
        "mean": arr.mean(axis=0).tolist(),
        "sd": arr.std(axis=0, ddof=1).tolist() if n > 1 else None,
        "n": n,
    }
