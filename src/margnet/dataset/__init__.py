"""NN dataset: database (1 kHz) -> decimated sensors, filters, IMUf, target, splits (HDF5).

Pipeline per scenario (paper section 2.8, Table 3):

1. anti-aliased causal decimation by an integer ``D`` (:func:`margnet.features.imuf.decimate`)
   of the noisy accelerometer, gyroscope and magnetometer *and of the true external
   acceleration* (the target), so inputs and target share one filter and one delay;
   ground-truth position, velocity and orientation are sampled at the decimated
   instants (the last raw sample of each block);
2. the orientation filters (EKF, GRD, VQF) run on the decimated sensors at the NN
   rate (Table 3: 100 Hz) -> ``EKFe/EKFq/EKFa``, ...; ``ANGe/ANGq`` are the truth;
3. IMUf from the decimated accelerometer and gyroscope (:func:`margnet.features.imuf`);
4. scenarios split into train / validation / test by :func:`assign_splits`.

File layout (``format = "margnet-dataset/1"``) as docs/ARCHITECTURE.md; read it back with
:class:`Dataset`. Quaternion channels are canonical (``w >= 0``).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import h5py
import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import ConfigError, DataError, check_finite
from margnet.core.frames import quat_canonical, quat_to_euler
from margnet.core.provenance import code_version
from margnet.core.records import MargRecord, Scenario, TruthRecord
from margnet.features import channels as ch
from margnet.features.imuf import block_end_indices, decimate, decimation_factor, group_delay_s, imuf
from margnet.filters import FilterConfig, run_filter
from margnet.io.h5 import get_json_attr, h5_create, h5_open, put, put_json_attr

FORMAT = "margnet-dataset/1"
SPLITS = ("train", "validation", "test")
#: Filters whose outputs become the ``<NAME>e``, ``<NAME>q``, ``<NAME>a`` channels.
FILTERS = ("EKF", "GRD", "VQF")
_EXTRA = ("t_s", "target", "pos_m", "vel_mps", "quat_wxyz")
_EXTRA_UNITS = {"t_s": "s", "target": "m/s2", "pos_m": "m", "vel_mps": "m/s", "quat_wxyz": "1"}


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


@dataclass
class DatasetConfig:
    """How a dataset is built from a database.

    ``rate_hz`` (NN rate) or ``decimation`` (integer factor of the raw rate) picks
    the rate: ``decimation`` wins when ``rate_hz`` is None; given both, they must agree.
    """

    rate_hz: float | None = 100.0
    decimation: int | None = None
    antialias: Literal["block", "butter"] = "block"
    butter_order: int = 4
    butter_cutoff: float = 0.8  # fraction of the output Nyquist frequency
    imuf_window: int = 20  # samples (paper: 20, i.e. 200 ms at 100 Hz)
    filters: list[str] = field(default_factory=lambda: list(FILTERS))
    filter_config: FilterConfig = field(default_factory=FilterConfig)  # [filter_config.ekf|grd|vqf]
    split: SplitConfig = field(default_factory=SplitConfig)
    scenarios: list[str] = field(default_factory=list)  # subset of the database; empty = all

    def __post_init__(self):
        bad = [f for f in self.filters if f not in FILTERS]
        if bad or len(set(self.filters)) != len(self.filters):
            raise ValueError(f"filters must be distinct names from {', '.join(FILTERS)}, got {self.filters}")
        if self.imuf_window < 1:
            raise ValueError(f"imuf_window must be >= 1, got {self.imuf_window}")

    def factor(self, raw_rate_hz: float) -> int:
        """Decimation factor for a database sampled at ``raw_rate_hz``."""
        if self.decimation is not None and self.rate_hz is not None:
            d = decimation_factor(raw_rate_hz, decimation=self.decimation)
            if decimation_factor(raw_rate_hz, self.rate_hz) != d:
                raise ConfigError(f"rate_hz {self.rate_hz:g} and decimation {d} disagree for a "
                                  f"{raw_rate_hz:g} Hz database")
            return d
        return decimation_factor(raw_rate_hz, self.rate_hz, self.decimation)


# --- splits ------------------------------------------------------------------------------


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

    Step 3 matters at paper scale, where 25 scenarios of 30-180 s make each one
    1-7 % of the data: the greedy pass alone misses 2 % for a quarter of the seeds.
    Lists keep the shuffled order, so the seed alone fixes the result.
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


# --- per-scenario processing ---------------------------------------------------------


def _check_time(t: np.ndarray, rate_hz: float, where: str, path) -> None:
    check_finite(f"{where} t_s", t, path)
    dt = np.diff(t)
    if (dt <= 0).any():
        k = int(np.argmax(dt <= 0))
        raise DataError(f"{where}: time is not strictly increasing at sample {k + 1}", path)
    # a gap or a wrong rate breaks the fixed-rate filters and the decimation
    tol = 0.01 / rate_hz
    off = np.abs(dt - 1.0 / rate_hz) > tol
    if off.any():
        k = int(np.argmax(off))
        raise DataError(f"{where}: sample spacing {dt[k]:.6g} s at sample {k + 1} does not match "
                        f"{rate_hz:g} Hz (gap or wrong rate)", path)


def process_scenario(scn: Scenario, factor: int, cfg: DatasetConfig, raw_rate_hz: float,
                     path=None) -> dict[str, np.ndarray]:
    """All channel arrays of one scenario at the NN rate (keys: tokens and ``t_s, target, ...``).

    Raises
    ------
    DataError
        Non-finite values, missing magnetometer, irregular time, or a scenario too
        short for one decimated sample (messages name the scenario and ``path``).
    """
    where = f"scenario {scn.name!r}"
    tr, mg = scn.truth, scn.marg
    t = np.asarray(mg.t_s, dtype=np.float64)
    n = t.shape[0]
    if mg.mag_uT is None:
        raise DataError(f"{where} has no magnetometer (the Mag channel and the 9-axis filters need one)", path)
    if n // factor < 2:
        raise DataError(f"{where} has {n} samples, too short for decimation by {factor}", path)
    _check_time(t, raw_rate_hz, where, path)
    raw = {
        "acc": mg.acc_mps2, "gyr": mg.gyr_rads, "mag": mg.mag_uT, "truth acc": tr.acc_mps2,
        "truth pos": tr.pos_m, "truth vel": tr.vel_mps,
    }
    for k, v in raw.items():
        if np.shape(v) != (n, 3):
            raise DataError(f"{where}: {k} has shape {np.shape(v)}, expected ({n}, 3)", path)
        check_finite(f"{where} {k}", v, path)
    if np.shape(tr.quat_wxyz) != (n, 4):
        raise DataError(f"{where}: truth quat has shape {np.shape(tr.quat_wxyz)}, expected ({n}, 4)", path)
    check_finite(f"{where} truth quat", tr.quat_wxyz, path)

    rs = Resampler(raw_rate_hz, raw_rate_hz / factor, factor=factor, antialias=cfg.antialias,
                   butter_order=cfg.butter_order, butter_cutoff=cfg.butter_cutoff)
    out: dict[str, np.ndarray] = _sensor_channels(rs, t, mg.acc_mps2, mg.gyr_rads, mg.mag_uT, cfg, cfg.filters,
                                                  f"{scn.name} decimated by {factor}")
    out.update(_truth_channels(rs, tr))
    return _finish(out, rs.n_out(n), where, path)


# --- resampling and channels of any record -------------------------------------------------


@dataclass
class Resampler:
    """How raw samples become NN-rate samples.

    ``factor`` set: integer decimation (:func:`margnet.features.imuf.decimate`, the database path):
    output sample ``j`` sits at raw sample ``(j + 1) D - 1`` (causal, the block end).
    ``factor`` None: rational polyphase resampling by ``up / down``
    (:func:`scipy.signal.resample_poly`: Kaiser-windowed sinc, beta 8, 20 max(up, down) + 1 taps,
    -6 dB at the output Nyquist frequency, flat to 0.7 of it; zero phase; signal ends extended
    along the line through the first and last samples); output sample ``j`` sits at
    ``t0 + j / rate_hz`` (e.g. BROAD's 2000/7 Hz to 100 Hz is up 7, down 20). Zero phase means
    no delay, unlike the block mean's ``(D - 1) / 2`` raw samples; inputs and target go through
    the same resampler either way.
    """

    raw_rate_hz: float
    rate_hz: float
    factor: int | None = None
    up: int = 1
    down: int = 1
    antialias: str = "block"
    butter_order: int = 4
    butter_cutoff: float = 0.8

    @property
    def integer(self) -> bool:
        return self.factor is not None

    def n_out(self, n: int) -> int:
        """Output samples for ``n`` raw samples (none past the last raw instant)."""
        if self.integer:
            return n // self.factor
        return (n - 1) * self.up // self.down + 1

    def times(self, t_s: np.ndarray) -> np.ndarray:
        """Instants (s) of the output samples for raw times ``t_s`` (uniform)."""
        t = np.asarray(t_s, dtype=np.float64)
        if self.integer:
            return t[block_end_indices(t.shape[0], self.factor)]
        return t[0] + np.arange(self.n_out(t.shape[0])) / self.rate_hz

    def apply(self, x) -> np.ndarray:
        """Anti-aliased rate change of ``x`` (N, ...) along axis 0 (rates: m/s^2, rad/s, ... alike)."""
        if self.integer:
            return decimate(x, self.factor, self.antialias, self.butter_order, self.butter_cutoff)
        from scipy.signal import resample_poly

        a = np.asarray(x, dtype=np.float64)
        check_finite("signal to resample", a)
        # beta 8, not scipy's 5: the polyphase branches' gains then agree to 4e-6 instead of 6e-5,
        # which matters once a resampled position is differentiated twice (optical truth)
        y = resample_poly(a, self.up, self.down, axis=0, window=("kaiser", 8.0), padtype="line")
        return np.ascontiguousarray(y[: self.n_out(a.shape[0])])

    def sample(self, x) -> np.ndarray:
        """States (position, velocity) at the output instants: sampled (integer) or resampled (rational)."""
        a = np.asarray(x, dtype=np.float64)
        if self.integer:
            return a[block_end_indices(a.shape[0], self.factor)]
        return self.apply(a)

    def describe(self) -> dict[str, Any]:
        """JSON-ready description stored with outputs."""
        if self.integer:
            return {"method": f"decimate/{self.antialias}", "factor": int(self.factor),
                    "raw_rate_hz": self.raw_rate_hz, "rate_hz": self.rate_hz}
        return {"method": "resample_poly", "up": self.up, "down": self.down, "window": "kaiser 8.0",
                "padtype": "line", "raw_rate_hz": self.raw_rate_hz, "rate_hz": self.rate_hz}


def resampler(raw_rate_hz: float, cfg: DatasetConfig | None = None, max_denominator: int = 1000) -> Resampler:
    """The :class:`Resampler` taking ``raw_rate_hz`` to the NN rate of ``cfg``.

    An integer ratio (within 0.1 %, :meth:`DatasetConfig.factor`) uses the database's decimation
    with ``cfg.antialias``, so a 1 kHz log gets exactly the channels of a simulated database;
    otherwise ``rate_hz / raw_rate_hz`` must be a fraction ``up / down`` with ``down <=
    max_denominator`` to 1e-9 relative (2000/7 Hz -> 100 Hz is 7/20).

    Raises
    ------
    ConfigError
        When neither holds (resample the log to a uniform rate first, e.g. :func:`margnet.trajectories.rough.uniform`).
    """
    from fractions import Fraction

    cfg = cfg or DatasetConfig()
    raw = float(raw_rate_hz)
    if not (np.isfinite(raw) and raw > 0):
        raise ConfigError(f"raw rate must be positive, got {raw_rate_hz!r}")
    common = {"antialias": cfg.antialias, "butter_order": cfg.butter_order, "butter_cutoff": cfg.butter_cutoff}
    try:
        d = cfg.factor(raw)
        return Resampler(raw, raw / d, factor=d, **common)
    except ConfigError:
        if cfg.rate_hz is None:
            raise
    rate = float(cfg.rate_hz)
    if rate > raw * (1 + 1e-9):
        raise ConfigError(f"NN rate {rate:g} Hz is above the raw rate {raw:g} Hz")
    fr = Fraction(rate / raw).limit_denominator(max_denominator)
    if fr.numerator == 0 or abs(fr.numerator / fr.denominator * raw - rate) > 1e-9 * rate:
        raise ConfigError(f"{rate:g} Hz / {raw:.8g} Hz is not a ratio of small integers (resample the log to a "
                          f"uniform rate such as {rate * round(raw / rate):g} Hz first)")
    return Resampler(raw, rate, factor=None, up=fr.numerator, down=fr.denominator, **common)


def _sensor_channels(rs: Resampler, t: np.ndarray, acc, gyr, mag, cfg: DatasetConfig, filters, source: str):
    """``t_s``, ``Acc``, ``Gyr``, ``Mag`` (when given), ``IMUf`` and the filters' channels at the NN rate."""
    acc, gyr = rs.apply(acc), rs.apply(gyr)
    mag = None if mag is None else rs.apply(mag)
    out: dict[str, np.ndarray] = {"t_s": rs.times(t), "Acc": acc, "Gyr": gyr}
    if mag is not None:
        out["Mag"] = mag
    out["IMUf"] = imuf(acc, gyr, rs.rate_hz, cfg.imuf_window)
    if filters:
        marg = MargRecord(t_s=out["t_s"], acc_mps2=acc, gyr_rads=gyr, mag_uT=mag, rate_hz=rs.rate_hz, source=source)
        for name in filters:
            rec = run_filter(name, marg, cfg.filter_config)
            out[f"{name}q"] = quat_canonical(rec.quat_wxyz)
            out[f"{name}e"] = np.asarray(rec.euler_rad, dtype=np.float64)
            out[f"{name}a"] = np.asarray(rec.acc_ext_mps2, dtype=np.float64)
    return out


def _truth_channels(rs: Resampler, tr) -> dict[str, np.ndarray]:
    """``target`` (resampled like the sensors), ``pos_m``, ``vel_mps``, ``quat_wxyz``, ``ANGq``, ``ANGe``."""
    out = {"target": rs.apply(tr.acc_mps2), "pos_m": rs.sample(tr.pos_m), "vel_mps": rs.sample(tr.vel_mps)}
    q = np.asarray(tr.quat_wxyz, dtype=np.float64)
    if not rs.integer:
        # resample a sign-continuous quaternion sequence, then renormalise
        q = _sign_continuous(q)
    q_true = quat_canonical(rs.sample(q))
    out["quat_wxyz"] = q_true
    out["ANGq"] = q_true
    out["ANGe"] = quat_to_euler(q_true)
    return out


def _sign_continuous(q: np.ndarray) -> np.ndarray:
    """``q`` with signs flipped so consecutive quaternions have a non-negative dot product."""
    flip = np.concatenate([[1.0], np.where(np.sum(q[1:] * q[:-1], axis=1) < 0, -1.0, 1.0)])
    return q * np.cumprod(flip)[:, None]


def _finish(out: dict[str, np.ndarray], m: int, where: str, path) -> dict[str, np.ndarray]:
    for k, v in out.items():
        v = np.ascontiguousarray(v, dtype=np.float64)
        out[k] = v
        if v.shape[0] != m:
            raise DataError(f"{where}: {k} has {v.shape[0]} samples, expected {m}", path)
        # a filter that diverges must not slip NaN into the network's inputs
        check_finite(f"{where} {k}", v, path)
    return out


def needed_filters(tokens) -> list[str]:
    """Filters (of :data:`FILTERS`) whose channels appear among ``tokens``, in :data:`FILTERS` order."""
    toks = set(tokens)
    return [f for f in FILTERS if any(f"{f}{s}" in toks for s in "eqa")]


def record_channels(marg: MargRecord, cfg: DatasetConfig | None = None, truth: TruthRecord | None = None,
                    tokens=None, path=None, where: str = "log") -> dict[str, np.ndarray]:
    """Dataset channels of any uniformly sampled record at the NN rate of ``cfg`` (real logs, BROAD).

    The same steps as :func:`process_scenario` (anti-alias rate change of every sensor channel and
    of the true acceleration, filters at the NN rate, IMUf), with :func:`resampler` choosing integer
    decimation or polyphase resampling from ``marg.rate_hz``.

    Parameters
    ----------
    marg : MargRecord
        Uniform samples (SI, body FLU); ``mag_uT`` may be None when no token needs it.
    cfg : DatasetConfig
        NN rate, anti-alias, IMUf window, filter settings (a model's dataset config).
    truth : TruthRecord, optional
        Ground truth at the raw instants -> ``target``, ``pos_m``, ``vel_mps``, ``quat_wxyz``, ``ANG*``.
    tokens : iterable of str, optional
        Channel tokens wanted (e.g. ``channels.parse(model.spec)``); None: every token the record allows
        (the filters listed in ``cfg.filters``, all of them only with a magnetometer).

    Returns
    -------
    dict
        ``t_s`` (s) and one (M, k) float64 array per computed token (plus truth keys).

    Raises
    ------
    DataError
        Irregular time, non-finite values, a record too short, or a token needing the
        magnetometer when the record has none (message names ``path`` and ``mag``).
    """
    cfg = cfg or DatasetConfig()
    t = np.asarray(marg.t_s, dtype=np.float64)
    n = t.shape[0]
    rs = resampler(marg.rate_hz, cfg)
    if rs.n_out(n) < 2:
        raise DataError(f"{where} has {n} samples, too short for the {rs.rate_hz:g} Hz NN rate", path)
    _check_time(t, float(marg.rate_hz), where, path)
    for k, v in (("acc", marg.acc_mps2), ("gyr", marg.gyr_rads), ("mag", marg.mag_uT)):
        if v is None:
            continue
        if np.shape(v) != (n, 3):
            raise DataError(f"{where}: {k} has shape {np.shape(v)}, expected ({n}, 3)", path)
        check_finite(f"{where} {k}", v, path)
    if tokens is None:
        filters = list(cfg.filters) if marg.mag_uT is not None else []
    else:
        tokens = list(tokens)
        bad = [x for x in tokens if x not in ch.TOKENS]
        if bad:
            raise ConfigError(f"unknown channel token {bad[0]!r} (valid: {' '.join(ch.TOKENS)})")
        filters = needed_filters(tokens)
        if marg.mag_uT is None:
            need = [x for x in tokens if x == "Mag" or x[:3] in filters]
            if need:
                raise DataError(f"missing channel 'mag': {need[0]} needs a magnetometer, the log has none", path)
        if truth is None and any(x.startswith("ANG") for x in tokens):
            raise DataError("channels ANGe / ANGq need the true orientation, which a log does not have", path)
    out = _sensor_channels(rs, t, marg.acc_mps2, marg.gyr_rads, marg.mag_uT, cfg, filters,
                           f"{marg.source or where} at {rs.rate_hz:g} Hz")
    if truth is not None:
        for k in ("acc_mps2", "pos_m", "vel_mps"):
            a = getattr(truth, k)
            if np.shape(a) != (n, 3):
                raise DataError(f"{where}: truth {k} has shape {np.shape(a)}, expected ({n}, 3)", path)
            check_finite(f"{where} truth {k}", a, path)
        check_finite(f"{where} truth quat", truth.quat_wxyz, path)
        out.update(_truth_channels(rs, truth))
    return _finish(out, rs.n_out(n), where, path)


# --- build -----------------------------------------------------------------------------


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def build_dataset(db_path: str | Path, out_path: str | Path, cfg: DatasetConfig | None = None, seed: int = 0,
                  on_scenario: Callable[[int, int, str], None] | None = None) -> dict[str, Any]:
    """Build the dataset file ``out_path`` from the database ``db_path``; returns a summary.

    Parameters
    ----------
    db_path : database written by :func:`margnet.io.database.write_database` (1 kHz).
    out_path : dataset file (written atomically; same inputs + seed give the same bytes).
    cfg : build settings (:class:`DatasetConfig`); defaults to 100 Hz, block mean, EKF/GRD/VQF.
    seed : seed of the scenario order for the splits.
    on_scenario : called as ``on_scenario(i, n, name)`` after each scenario (progress bars).

    Returns
    -------
    dict with ``out, rate_hz, decimation, scenarios, samples`` (per split),
    ``fractions`` (per split) and ``wall_s``.
    """
    from margnet.io.database import open_database

    cfg = cfg or DatasetConfig()
    t0 = time.perf_counter()
    db_path = Path(db_path)
    with open_database(db_path) as db:
        raw_rate = float(db.attrs.get("rate_hz", 1000.0))
        factor = cfg.factor(raw_rate)
        names = list(db.names)
        if cfg.scenarios:
            missing = [s for s in cfg.scenarios if s not in names]
            if missing:
                raise ConfigError(f"config.scenarios: {missing[0]!r} is not in the database {db_path}")
            names = [s for s in names if s in set(cfg.scenarios)]
        if not names:
            raise DataError("database holds no scenarios", db_path)
        sha = file_sha256(db_path)
        rate = raw_rate / factor
        with h5_create(out_path) as f:
            f.attrs["format"] = FORMAT
            put_json_attr(f, "config", to_dict(cfg))  # every setting, filter defaults included
            f.attrs["seed"] = int(seed)
            f.attrs["code_version"] = code_version()
            f.attrs["source_db"] = str(db_path)
            f.attrs["source_db_sha256"] = sha
            f.attrs["rate_hz"] = rate
            f.attrs["decimation"] = int(factor)
            f.attrs["raw_rate_hz"] = raw_rate
            f.attrs["group_delay_s"] = group_delay_s(factor, raw_rate, cfg.antialias, cfg.butter_order,
                                                     cfg.butter_cutoff)
            put_json_attr(f, "columns", {t: list(c) for t, c in ch.TOKENS.items()})
            root = f.create_group("scenarios")
            lengths = []
            for i, name in enumerate(names):
                scn = db.load(name)
                arrs = process_scenario(scn, factor, cfg, raw_rate, db_path)
                g = root.create_group(name)
                g.attrs["kind"] = str(scn.kind)
                g.attrs["n"] = int(arrs["t_s"].shape[0])
                for k in sorted(arrs):
                    put(g, k, arrs[k], unit=ch.UNITS.get(k, _EXTRA_UNITS.get(k)))
                lengths.append(arrs["t_s"].shape[0])
                if on_scenario is not None:
                    on_scenario(i + 1, len(names), name)
            splits = assign_splits(names, lengths, cfg.split, seed)
            sg = f.create_group("splits")
            n_of = dict(zip(names, lengths, strict=True))
            samples = {s: int(sum(n_of[x] for x in splits[s])) for s in SPLITS}
            total = sum(samples.values())
            for s in SPLITS:
                put(sg, s, np.array(splits[s], dtype=h5py.string_dtype("utf-8")), samples=samples[s])
    return {
        "out": str(out_path), "source_db": str(db_path), "rate_hz": rate, "decimation": int(factor),
        "scenarios": {s: len(splits[s]) for s in SPLITS}, "samples": samples,
        "fractions": {s: samples[s] / total for s in SPLITS}, "wall_s": time.perf_counter() - t0,
    }


# --- reader ----------------------------------------------------------------------------


class Dataset:
    """Read-only view of a dataset file; holds only its path and metadata (picklable).

    Use :meth:`open`; :meth:`arrays` gives network inputs, targets and scenario ids.
    """

    def __init__(self, path: str | Path, attrs: dict[str, Any], names: list[str], kinds: dict[str, str],
                 lengths: dict[str, int], splits: dict[str, list[str]], tokens: list[str]):
        self.path = Path(path)
        self.attrs = attrs
        self.names = names
        self.kinds = kinds
        self.lengths = lengths
        self.splits = splits
        self.tokens = tokens

    @classmethod
    def open(cls, path: str | Path) -> Dataset:
        """Open and validate ``path``; raises DataError naming the file on any inconsistency."""
        p = Path(path)
        with h5_open(p, "dataset file") as f:
            fmt = f.attrs.get("format")
            if fmt != FORMAT:
                raise DataError(f"not a margnet dataset (format {fmt!r}, expected {FORMAT!r})", p)
            for grp in ("scenarios", "splits"):
                if grp not in f:
                    raise DataError(f"missing group '/{grp}'", p)
            attrs = {k: (get_json_attr(f, k) if k in ("config", "columns") else _plain(v))
                     for k, v in f.attrs.items()}
            names = list(f["scenarios"])
            kinds, lengths, tok_sets = {}, {}, []
            for name in names:
                g = f["scenarios"][name]
                kinds[name] = str(g.attrs.get("kind", ""))
                if "t_s" not in g or "target" not in g:
                    raise DataError(f"scenario {name!r} lacks t_s or target", p)
                lengths[name] = int(g["t_s"].shape[0])
                tok_sets.append({t for t in ch.TOKENS if t in g})
            splits = {}
            seen: dict[str, str] = {}
            for s in SPLITS:
                if s not in f["splits"]:
                    raise DataError(f"missing split '/splits/{s}'", p)
                lst = [x.decode() if isinstance(x, bytes) else str(x) for x in f["splits"][s][()]]
                for x in lst:
                    if x not in lengths:
                        raise DataError(f"split {s!r} names unknown scenario {x!r}", p)
                    if x in seen:
                        raise DataError(f"scenario {x!r} is in both {seen[x]!r} and {s!r} splits", p)
                    seen[x] = s
                splits[s] = lst
        common = set.intersection(*tok_sets) if tok_sets else set()
        tokens = [t for t in ch.TOKENS if t in common]
        return cls(p, attrs, names, kinds, lengths, splits, tokens)

    # metadata -------------------------------------------------------------------------
    @property
    def rate_hz(self) -> float:
        """NN sampling rate (Hz)."""
        return float(self.attrs["rate_hz"])

    @property
    def decimation(self) -> int:
        return int(self.attrs["decimation"])

    @property
    def config(self) -> dict[str, Any]:
        return dict(self.attrs.get("config") or {})

    @property
    def seed(self) -> int:
        return int(self.attrs.get("seed", 0))

    def split_names(self, split: str | Sequence[str]) -> list[str]:
        """Scenario names of a split (``train``, ``validation``, ``test``, ``all``) or a list of names."""
        if isinstance(split, str):
            if split == "all":
                return [x for s in SPLITS for x in self.splits[s]]
            if split not in self.splits:
                raise ConfigError(f"unknown split {split!r} (valid: {', '.join(SPLITS)}, all)")
            return list(self.splits[split])
        names = list(split)
        for x in names:
            if x not in self.lengths:
                raise DataError(f"no scenario {x!r} in the dataset", self.path)
        return names

    def n_samples(self, split: str | Sequence[str] = "all") -> int:
        """Number of NN-rate samples in a split."""
        return int(sum(self.lengths[x] for x in self.split_names(split)))

    # data -----------------------------------------------------------------------------
    def scenario(self, name: str) -> dict[str, np.ndarray]:
        """Every stored array of one scenario (tokens, ``t_s``, ``target``, ``pos_m``, ...)."""
        if name not in self.lengths:
            raise DataError(f"no scenario {name!r} in the dataset", self.path)
        with h5_open(self.path, "dataset file") as f:
            g = f["scenarios"][name]
            return {k: g[k][()] for k in g}

    def arrays(self, spec: str, split: str | Sequence[str] = "train") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Network inputs, targets and scenario ids of a split.

        Returns
        -------
        X : (N, dim(spec)) columns of ``channels.columns(spec)``.
        Y : (N, 3) true external acceleration, world ENU (m/s^2).
        seg : (N,) int, position of the sample's scenario in ``split_names(split)``;
            samples are in time order inside a scenario, scenarios in split order.
        """
        sel = ch.selection(spec)
        missing = [t for t, _ in sel if t not in self.tokens]
        if missing:
            raise DataError(f"dataset lacks channel {missing[0]!r} (has {' '.join(self.tokens)})", self.path)
        names = self.split_names(split)
        n = sum(self.lengths[x] for x in names)
        d = sum(len(k) for _, k in sel)
        X = np.empty((n, d))
        Y = np.empty((n, 3))
        seg = np.empty(n, dtype=np.int64)
        with h5_open(self.path, "dataset file") as f:
            row = 0
            for i, name in enumerate(names):
                g = f["scenarios"][name]
                m = self.lengths[name]
                col = 0
                for tok, keep in sel:
                    X[row:row + m, col:col + len(keep)] = g[tok][()][:, keep]
                    col += len(keep)
                Y[row:row + m] = g["target"][()]
                seg[row:row + m] = i
                row += m
        return X, Y, seg

    def __repr__(self) -> str:
        sizes = ", ".join(f"{s}={self.n_samples(s)}" for s in SPLITS)
        return f"Dataset({str(self.path)!r}, {self.rate_hz:g} Hz, {len(self.names)} scenarios, {sizes})"


def _plain(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def describe(ds: Dataset) -> dict[str, Any]:
    """Summary of a dataset (``margnet dataset info``)."""
    total = ds.n_samples("all")
    return {
        "path": str(ds.path), "rate_hz": ds.rate_hz, "decimation": ds.decimation,
        "source_db": ds.attrs.get("source_db"), "source_db_sha256": ds.attrs.get("source_db_sha256"),
        "seed": ds.seed, "code_version": ds.attrs.get("code_version"),
        "group_delay_s": ds.attrs.get("group_delay_s"), "channels": ds.tokens,
        "scenarios": {s: len(ds.splits[s]) for s in SPLITS},
        "samples": {s: ds.n_samples(s) for s in SPLITS},
        "fractions": {s: (ds.n_samples(s) / total if total else 0.0) for s in SPLITS},
        "config": json.loads(json.dumps(ds.config)),
    }
