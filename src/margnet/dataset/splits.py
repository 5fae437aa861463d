"""Train / validation / test splits of whole scenarios (docs/dataset.md, "Splits")."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import h5py
import numpy as np

from margnet.core.errors import DataError
from margnet.io.h5 import put

#: Split names, in storage and ``"all"`` order.
SPLITS = ("train", "validation", "test")


@dataclass
class SplitConfig:
    """Fractions of *samples* per split (scenarios stay whole); must be > 0 and sum to 1."""

    train: float = 0.70
    validation: float = 0.15
    test: float = 0.15

    def __post_init__(self):
        fr = (self.train, self.validation, self.test)
        if any(not (np.isfinite(f) and f > 0) for f in fr) or abs(sum(fr) - 1.0) > 1e-9:
            raise ValueError(f"split fractions must be positive and sum to 1, got {fr}")


def assign_splits(names: Sequence[str], lengths: Sequence[int], fractions: SplitConfig | None = None,
                  seed: int = 0) -> dict[str, list[str]]:
    """Split whole scenarios into train / validation / test with the wanted fractions of *samples*.

    1. Shuffle: ``numpy.random.default_rng(seed).permutation``.
    2. Greedy, in the shuffled order: each scenario goes to the split it overfills least
       (sum of squared overshoots past the targets ``fraction x total``; ties to the
       split with the largest deficit); the last scenarios go to still-empty splits.
    3. Repair: steepest-descent moves of one scenario and swaps of two between splits
       while they lower ``(max |fraction - target|, sum of squared deviations)``,
       every split keeping at least one scenario.

    Lists keep the shuffled order, so the seed alone fixes the result; measured
    deviations from the fractions are in docs/dataset.md.

    Parameters
    ----------
    names : sequence of str
        Unique scenario names (at least 3).
    lengths : sequence of int
        Sample count of each scenario (> 0).
    fractions : SplitConfig, optional
        Wanted fractions of samples (default 70 / 15 / 15 %).
    seed : int
        Seed of the shuffle.

    Returns
    -------
    dict
        Split name -> scenario names, in the shuffled order.

    Raises
    ------
    DataError
        Fewer than 3 scenarios, repeated names or non-positive lengths.
    """
    fr = fractions or SplitConfig()
    names = list(names)
    n = len(names)
    lengths = np.asarray(lengths, dtype=np.int64)
    if lengths.shape != (n,) or (lengths <= 0).any():
        raise DataError("every scenario needs a positive sample count to be split")
    if n < len(SPLITS):
        raise DataError(f"need at least {len(SPLITS)} scenarios for train/validation/test splits, got {n}")
    if len(set(names)) != n:
        raise DataError("scenario names must be unique")
    order = np.random.default_rng(seed).permutation(n)
    total = float(lengths.sum())
    target = np.array([fr.train, fr.validation, fr.test]) * total
    k = len(SPLITS)
    cur = np.zeros(k)
    where = np.full(n, -1)
    for pos, i in enumerate(order):
        empty = [s for s in range(k) if cur[s] == 0]
        if n - pos <= len(empty):  # just enough scenarios left to give each empty split one
            s = max(empty, key=lambda e: target[e] - cur[e])
        else:
            over = [np.sum(np.maximum(cur + lengths[i] * (np.arange(k) == s) - target, 0.0) ** 2) for s in range(k)]
            s = min(range(k), key=lambda e: (over[e], -(target[e] - cur[e])))
        where[i] = s
        cur[s] += lengths[i]

    def cost(c):
        d = (c - target) / total
        return (float(np.abs(d).max()), float(np.sum(d * d)))

    best = cost(cur)
    while True:
        count = np.bincount(where, minlength=k)
        cand = None  # (cost, moves as [(scenario, new split), ...])
        for i in order:  # moves
            a = where[i]
            if count[a] == 1:
                continue
            for b in range(k):
                if b != a:
                    c = cur.copy()
                    c[a] -= lengths[i]
                    c[b] += lengths[i]
                    cc = cost(c)
                    if cc < (cand[0] if cand else best):
                        cand = (cc, [(i, b)])
        for a in range(k):  # swaps, vectorised over the pairs of two splits
            for b in range(a + 1, k):
                ia, ib = order[where[order] == a], order[where[order] == b]
                delta = (lengths[ia][:, None] - lengths[ib][None, :]).astype(float)  # samples a gives to b
                c = np.broadcast_to(cur, delta.shape + (k,)).copy()
                c[..., a] -= delta
                c[..., b] += delta
                d = (c - target) / total
                mx, sq = np.abs(d).max(axis=-1), np.sum(d * d, axis=-1)
                j = np.lexsort((sq.ravel(), mx.ravel()))[0]
                cc = (float(mx.ravel()[j]), float(sq.ravel()[j]))
                if cc < (cand[0] if cand else best):
                    u, v = np.unravel_index(j, delta.shape)
                    cand = (cc, [(ia[u], b), (ib[v], a)])
        if cand is None:
            break
        for i, b in cand[1]:
            cur[where[i]] -= lengths[i]
            cur[b] += lengths[i]
            where[i] = b
        best = cost(cur)
    return {s: [names[i] for i in order if where[i] == j] for j, s in enumerate(SPLITS)}


def write_splits(f, names: dict[str, list[str]], samples: dict[str, int]) -> None:
    """The ``/splits/<split>`` datasets of a dataset file: scenario names (UTF-8) in split order, with sample counts."""
    sg = f.create_group("splits")
    for s in SPLITS:
        put(sg, s, np.array(names[s], dtype=h5py.string_dtype("utf-8")), samples=int(samples[s]))
