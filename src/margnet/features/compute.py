"""Dataset channels of a record at the NN rate: rate change, filters, IMUf, truth.

The steps the dataset build applies to every scenario (paper section 2.8, Table 3), as
functions of one record, so real logs and BROAD trials get the same channels as the
simulated database:

1. anti-aliased rate change (:class:`Resampler`) of the noisy accelerometer, gyroscope
   and magnetometer *and of the true external acceleration* (the target), so inputs and
   target share one filter and one delay; ground-truth position, velocity and orientation
   are sampled at the output instants;
2. the orientation filters (EKF, GRD, VQF) on the resampled sensors at the NN rate
   -> ``EKFe/EKFq/EKFa``, ...; ``ANGe/ANGq`` are the truth; the magnetometer-free variants
   (EKF6, GRD6, VQF6 -> ``EKF6e/EKF6q/EKF6a``, ...) where asked for (``filters``) or where a
   record has no magnetometer, their heading set from an initial state (:func:`align_heading`);
3. IMUf from the resampled accelerometer and gyroscope (:func:`margnet.features.imuf.imuf`).

:func:`process_scenario` does this for a database scenario (integer decimation),
:func:`record_channels` for any uniformly sampled record (integer decimation or polyphase
resampling, chosen by :func:`resampler`). Settings: :class:`ChannelConfig`. Quaternion
channels are canonical (``w >= 0``); every output is float64 and finite.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, Literal

import numpy as np
from scipy.signal import resample_poly

from margnet.core.errors import ConfigError, DataError, check_finite
from margnet.core.frames import quat_canonical, quat_from_euler, quat_mul, quat_to_euler, quat_to_matrix
from margnet.core.records import MargRecord, Scenario, TruthRecord
from margnet.features import channels as ch
from margnet.features.imuf import block_end_indices, decimate, decimation_factor, imuf
from margnet.filters import FilterConfig, run_filter

#: Filters whose outputs become the ``<NAME>e``, ``<NAME>q``, ``<NAME>a`` channels by default (the paper's).
FILTERS = ("EKF", "GRD", "VQF")
#: The magnetometer-free variants (``EKF6e``, ... channels): stored only where asked for or without a magnetometer.
FILTERS_6 = ("EKF6", "GRD6", "VQF6")
ALL_FILTERS = FILTERS + FILTERS_6


@dataclass
class ChannelConfig:
    """How the channels are computed at the NN rate (the channel part of a ``DatasetConfig``).

    Attributes
    ----------
    rate_hz : float or None
        NN rate (Hz). ``decimation`` wins when this is None; given both, they must agree.
    decimation : int or None
        Integer factor of the raw rate.
    antialias : {"block", "butter"}
        Anti-alias filter of an integer decimation (:func:`margnet.features.imuf.decimate`).
    butter_order : int
        Butterworth order (``antialias = "butter"``).
    butter_cutoff : float
        Butterworth -3 dB frequency, fraction of the output Nyquist frequency.
    imuf_window : int
        IMUf moving-average length, samples (paper: 20, i.e. 200 ms at 100 Hz).
    filters : list of str
        Orientation filters to run, distinct names from :data:`ALL_FILTERS` (default the paper's
        three; add ``EKF6``, ``GRD6``, ``VQF6`` for the magnetometer-free channels).
    filter_config : FilterConfig
        Their settings (TOML tables ``[filter_config.ekf|grd|vqf]``).
    """

    rate_hz: float | None = 100.0
    decimation: int | None = None
    antialias: Literal["block", "butter"] = "block"
    butter_order: int = 4
    butter_cutoff: float = 0.8  # fraction of the output Nyquist frequency
    imuf_window: int = 20  # samples (paper: 20, i.e. 200 ms at 100 Hz)
    filters: list[str] = field(default_factory=lambda: list(FILTERS))
    filter_config: FilterConfig = field(default_factory=FilterConfig)  # [filter_config.ekf|grd|vqf]

    def __post_init__(self):
        if self.decimation is not None and (isinstance(self.decimation, bool) or int(self.decimation) != self.decimation
                                            or self.decimation < 1):
            raise ValueError(f"decimation must be an integer >= 1, got {self.decimation!r}")
        if self.rate_hz is not None and not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number of Hz, got {self.rate_hz!r}")
        if self.rate_hz is None and self.decimation is None:
            raise ValueError("give rate_hz or decimation")
        bad = [f for f in self.filters if f not in ALL_FILTERS]
        if bad or len(set(self.filters)) != len(self.filters):
            raise ValueError(f"filters must be distinct names from {', '.join(ALL_FILTERS)}, got {self.filters}")
        if self.imuf_window < 1:
            raise ValueError(f"imuf_window must be >= 1, got {self.imuf_window}")

    def factor(self, raw_rate_hz: float, exact: bool = True) -> int:
        """Decimation factor for a database sampled at ``raw_rate_hz``.

        With ``exact`` (the dataset build) ``raw_rate_hz / D`` must be ``rate_hz`` itself, or
        ``rate_hz`` as printed with the digits given (``166.67``, ``83.3`` for 1000/6, 1000/12): a
        ConfigError names the rates instead of ``--rate 7`` quietly becoming 1000/143 = 6.99301 Hz.
        ``exact=False`` keeps :func:`~margnet.features.imuf.decimation_factor`'s 0.1 % (measured log rates).
        """
        if self.decimation is not None and self.rate_hz is not None:
            d = decimation_factor(raw_rate_hz, decimation=self.decimation)
            if decimation_factor(raw_rate_hz, self.rate_hz) != d:
                raise ConfigError(f"rate_hz {self.rate_hz:g} and decimation {d} disagree for a "
                                  f"{raw_rate_hz:g} Hz database")
        else:
            d = decimation_factor(raw_rate_hz, self.rate_hz, self.decimation)
        if exact and self.rate_hz is not None and not rate_as_printed(raw_rate_hz / d, self.rate_hz):
            near = ", ".join(f"{raw_rate_hz / k:.6g}" for k in (d - 1, d, d + 1) if k >= 1)
            raise ConfigError(f"rate {self.rate_hz:g} Hz: {raw_rate_hz:g} Hz / {d} = {raw_rate_hz / d:.6g} Hz, not "
                              f"{self.rate_hz:g} Hz; the nearest rates {raw_rate_hz:g} Hz divides into are {near} Hz "
                              f"(give one of them as printed, or a decimation factor)")
        return d


def rate_as_printed(achieved_hz: float, requested_hz: float) -> bool:
    """True when ``requested_hz`` is ``achieved_hz`` (1e-9 relative) or its rounding to the decimals given.

    ``166.67`` and ``83.3`` stand for 1000/6 and 1000/12; a whole number (``7``, ``7.0``) must be exact.
    """
    a, r = float(achieved_hz), float(requested_hz)
    if abs(a - r) <= 1e-9 * abs(r):
        return True
    text = repr(r)
    if "e" in text or "." not in text:
        return False
    decimals = len(text.split(".")[1].rstrip("0"))
    return decimals > 0 and abs(a - r) <= 0.5 * 10.0 ** -decimals * (1 + 1e-9)


@dataclass
class Resampler:
    """How raw samples become NN-rate samples (figures of both filters: docs/real.md, docs/dataset.md).

    ``factor`` set: integer decimation by ``D`` (:func:`margnet.features.imuf.decimate`, the
    database path); output sample ``j`` sits at raw sample ``(j + 1) D - 1`` (causal, the block end).
    ``factor`` None: rational polyphase resampling by ``up / down``
    (:func:`scipy.signal.resample_poly`, Kaiser window beta 8, zero phase, ends extended along
    the line through the first and last samples); output sample ``j`` sits at
    ``t0 + j / rate_hz`` (BROAD's 2000/7 Hz to 100 Hz is up 7, down 20).

    Attributes
    ----------
    raw_rate_hz, rate_hz : float
        Input and output rates (Hz).
    factor : int or None
        Integer decimation factor; None selects polyphase resampling.
    up, down : int
        Polyphase ratio (``factor`` None).
    antialias, butter_order, butter_cutoff
        Anti-alias filter of the integer path (as :class:`ChannelConfig`).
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
        a = np.asarray(x, dtype=np.float64)
        check_finite("signal to resample", a)
        # beta 8, not scipy's 5: flatter polyphase branch gains (docs/real.md)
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


def resampler(raw_rate_hz: float, cfg: ChannelConfig | None = None, max_denominator: int = 1000) -> Resampler:
    """The :class:`Resampler` taking ``raw_rate_hz`` to the NN rate of ``cfg``.

    An integer ratio (:meth:`ChannelConfig.factor`, exact) uses the database's decimation
    with ``cfg.antialias``, so a 1 kHz log gets exactly the channels of a simulated database;
    otherwise ``rate_hz / raw_rate_hz`` must be a fraction ``up / down`` with ``down <=
    max_denominator`` to 1e-9 relative (2000/7 Hz -> 100 Hz is 7/20; 1000 Hz -> 7 Hz is 7/1000,
    not the decimation by 143 to 6.99301 Hz); failing both, an integer ratio within 0.1 % (a
    measured log rate such as 999.5 Hz) is decimated.

    Raises
    ------
    ConfigError
        When neither holds (resample the log to a uniform rate first, e.g. :func:`margnet.trajectories.rough.uniform`).
    """
    cfg = cfg or ChannelConfig()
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
        try:  # a measured rate a hair off an integer multiple (0.1 %)
            d = cfg.factor(raw, exact=False)
            return Resampler(raw, raw / d, factor=d, **common)
        except ConfigError:
            pass
        raise ConfigError(f"{rate:g} Hz / {raw:.8g} Hz is not a ratio of small integers (resample the log to a "
                          f"uniform rate such as {rate * round(raw / rate):g} Hz first)")
    return Resampler(raw, rate, factor=None, up=fr.numerator, down=fr.denominator, **common)


def _check_time(t: np.ndarray, rate_hz: float, where: str, path) -> None:
    """Raise DataError unless ``t`` (s) is finite, increasing and uniform at ``rate_hz`` (1 % of a step)."""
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


def align_heading(chans: dict[str, np.ndarray], yaw_rad: float = 0.0, index: int = 0) -> dict[str, np.ndarray]:
    """Give the 6-axis filters' channels (``EKF6q/e/a``, ...) in ``chans`` the heading ``yaw_rad`` at sample ``index``.

    A filter without a magnetometer has no heading of its own (EKF6 / GRD6 start at yaw 0, VQF6 at
    an arbitrary one), and its dynamics do not depend on it, so turning its whole output about the
    world's up axis by ``d = yaw_rad - yaw(q[index])`` is the same as starting it with that heading:
    ``q <- q_z(d) q``, Euler angles recomputed, ``a <- R_z(d) a``. This is how an initial state (the
    truth's attitude at a window's start, a known take-off heading) enters; in place, also returned.
    """
    for f in FILTERS_6:
        q = chans.get(f"{f}q")
        if q is None:
            continue
        if not 0 <= index < q.shape[0]:
            raise DataError(f"heading index {index} is outside the {q.shape[0]} samples")
        d = float(yaw_rad) - float(quat_to_euler(q[index:index + 1])[0, 2])
        qz = quat_from_euler(np.array([[0.0, 0.0, d]]))[0]
        q2 = quat_canonical(quat_mul(np.broadcast_to(qz, q.shape), q))
        chans[f"{f}q"] = q2
        if f"{f}e" in chans:
            chans[f"{f}e"] = quat_to_euler(q2)
        if f"{f}a" in chans:
            chans[f"{f}a"] = np.asarray(chans[f"{f}a"], dtype=np.float64) @ quat_to_matrix(qz).T
    return chans


def _sensor_channels(rs: Resampler, t: np.ndarray, acc, gyr, mag, cfg: ChannelConfig, filters, source: str,
                     baro=None):
    """``t_s``, ``Acc``, ``Gyr``, ``Mag`` / ``Baro`` (when given), ``IMUf`` and the filters' channels at the NN rate."""
    acc, gyr = rs.apply(acc), rs.apply(gyr)
    mag = None if mag is None else rs.apply(mag)
    out: dict[str, np.ndarray] = {"t_s": rs.times(t), "Acc": acc, "Gyr": gyr}
    if mag is not None:
        out["Mag"] = mag
    if baro is not None:
        # the same anti-alias filter as the sensors, so altitude and acceleration share one delay
        out["Baro"] = rs.apply(np.asarray(baro, dtype=np.float64).reshape(-1, 1))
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
    """``out`` as contiguous float64 arrays; DataError unless each has ``m`` finite samples."""
    for k, v in out.items():
        v = np.ascontiguousarray(v, dtype=np.float64)
        out[k] = v
        if v.shape[0] != m:
            raise DataError(f"{where}: {k} has {v.shape[0]} samples, expected {m}", path)
        # a filter that diverges must not slip NaN into the network's inputs
        check_finite(f"{where} {k}", v, path)
    return out


def needed_filters(tokens) -> list[str]:
    """Filters (of :data:`ALL_FILTERS`) whose channels appear among ``tokens``, in :data:`ALL_FILTERS` order."""
    toks = set(tokens)
    return [f for f in ALL_FILTERS if any(f"{f}{s}" in toks for s in "eqa")]


def record_filters(cfg: ChannelConfig, has_mag: bool) -> list[str]:
    """Filters computed for a record when no token list is given: ``cfg.filters``; without a magnetometer
    their 6-axis variants instead (``EKF`` -> ``EKF6``), in :data:`ALL_FILTERS` order."""
    want = {f if (has_mag or f.endswith("6")) else f + "6" for f in cfg.filters}
    return [f for f in ALL_FILTERS if f in want]


def process_scenario(scn: Scenario, factor: int, cfg: ChannelConfig, raw_rate_hz: float,
                     path=None) -> dict[str, np.ndarray]:
    """All channel arrays of one database scenario at the NN rate, by integer decimation.

    Parameters
    ----------
    scn : Scenario
        Truth and noisy sensors at ``raw_rate_hz`` (SI, body FLU / world ENU).
    factor : int
        Decimation factor ``D`` (NN rate ``raw_rate_hz / D``).
    cfg : ChannelConfig (or a DatasetConfig)
        Anti-alias filter, IMUf window, filters and their settings.
    raw_rate_hz : float
        Database rate (Hz).
    path : str or Path, optional
        File named in error messages.

    Returns
    -------
    dict
        One float64 (M, k) array per token, plus ``t_s`` (s), ``target`` (m/s^2, world ENU),
        ``pos_m``, ``vel_mps``, ``quat_wxyz``; ``M = N // D``.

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
    baro = None
    if mg.baro_m is not None:
        if np.shape(mg.baro_m) != (n,):
            raise DataError(f"{where}: baro has shape {np.shape(mg.baro_m)}, expected ({n},)", path)
        check_finite(f"{where} baro", mg.baro_m, path)
        baro = mg.baro_m
    out: dict[str, np.ndarray] = _sensor_channels(rs, t, mg.acc_mps2, mg.gyr_rads, mg.mag_uT, cfg, cfg.filters,
                                                  f"{scn.name} decimated by {factor}", baro)
    out.update(_truth_channels(rs, tr))
    align_heading(out, float(out["ANGe"][0, 2]))  # 6-axis filters: the true initial heading
    return _finish(out, rs.n_out(n), where, path)


def record_channels(marg: MargRecord, cfg: ChannelConfig | None = None, truth: TruthRecord | None = None,
                    tokens=None, path=None, where: str = "log", heading_rad: float | None = None,
                    heading_index: int = 0) -> dict[str, np.ndarray]:
    """Dataset channels of any uniformly sampled record at the NN rate of ``cfg`` (real logs, BROAD).

    The same steps as :func:`process_scenario` (anti-alias rate change of every sensor channel and
    of the true acceleration, filters at the NN rate, IMUf), with :func:`resampler` choosing integer
    decimation or polyphase resampling from ``marg.rate_hz``.

    Parameters
    ----------
    marg : MargRecord
        Uniform samples (SI, body FLU); ``mag_uT`` may be None when no token needs it.
    cfg : ChannelConfig (or a DatasetConfig)
        NN rate, anti-alias, IMUf window, filter settings (a model's dataset config).
    truth : TruthRecord, optional
        Ground truth at the raw instants -> ``target``, ``pos_m``, ``vel_mps``, ``quat_wxyz``, ``ANG*``.
    tokens : iterable of str, optional
        Channel tokens wanted (e.g. ``channels.parse(model.spec)``); None: every token the record allows
        (the filters listed in ``cfg.filters``; without a magnetometer their 6-axis variants,
        :func:`record_filters`).
    heading_rad, heading_index : float, int
        Initial heading of the 6-axis filters' channels (:func:`align_heading`): their yaw at NN-rate
        sample ``heading_index``. None: the truth's yaw there when ``truth`` is given, else 0.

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
    cfg = cfg or ChannelConfig()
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
        filters = record_filters(cfg, marg.mag_uT is not None)
    else:
        tokens = list(tokens)
        bad = [x for x in tokens if x not in ch.TOKENS]
        if bad:
            raise ConfigError(f"unknown channel token {bad[0]!r} (valid: {' '.join(ch.TOKENS)})")
        filters = needed_filters(tokens)
        if marg.mag_uT is None:
            need = [x for x in tokens if ch.needs_mag(x)]
            if need:
                raise DataError(f"missing channel 'mag': {need[0]} needs a magnetometer, the log has none", path)
        if truth is None and any(x.startswith("ANG") for x in tokens):
            raise DataError("channels ANGe / ANGq need the true orientation, which a log does not have", path)
        if "Baro" in tokens and marg.baro_m is None:
            raise DataError("missing channel 'baro': the Baro channel needs a barometer, the log has none", path)
    baro = None
    if marg.baro_m is not None and (tokens is None or "Baro" in tokens):
        if np.shape(marg.baro_m) != (n,):
            raise DataError(f"{where}: baro has shape {np.shape(marg.baro_m)}, expected ({n},)", path)
        check_finite(f"{where} baro", marg.baro_m, path)
        baro = marg.baro_m
    out = _sensor_channels(rs, t, marg.acc_mps2, marg.gyr_rads, marg.mag_uT, cfg, filters,
                           f"{marg.source or where} at {rs.rate_hz:g} Hz", baro)
    if truth is not None:
        for k in ("acc_mps2", "pos_m", "vel_mps"):
            a = getattr(truth, k)
            if np.shape(a) != (n, 3):
                raise DataError(f"{where}: truth {k} has shape {np.shape(a)}, expected ({n}, 3)", path)
            check_finite(f"{where} truth {k}", a, path)
        check_finite(f"{where} truth quat", truth.quat_wxyz, path)
        out.update(_truth_channels(rs, truth))
    if any(f in filters for f in FILTERS_6):
        if heading_rad is None:
            heading_rad = float(out["ANGe"][heading_index, 2]) if truth is not None else 0.0
        align_heading(out, heading_rad, heading_index)
    return _finish(out, rs.n_out(n), where, path)
