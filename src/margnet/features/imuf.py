"""Onboard signal pieces: IMUf features (paper Table 5) and anti-aliased decimation.

Both run causally (past samples only), so the exported onboard chain can reproduce
them sample by sample; each batch function has a streaming twin (:class:`ImufStream`,
:class:`Decimator`) that gives the same numbers and serves as the reference for it.

IMUf (Table 5), for samples ``i = 0, 1, ...`` at the NN rate, ``Ts = 1 / rate_hz``::

    ACCmag_i   = |a_i|                                          m/s^2
    GYRmag_i   = |w_i|                                          rad/s (see below)
    ACCma20_i  = 1/20 sum_{k=i-19..i} (|ax_k| + |ay_k| + |az_k|)           m/s^2
    ACCdma20_i = 1/(20 Ts) sum_{k=i-19..i} (|dax_k| + |day_k| + |daz_k|)   m/s^3,
                 da_k = a_k - a_{k-1}

Start-up: the signal is extended into the past by repeating its first sample
(``a_k = a_0`` for ``k < 0``), the rule the paper states for its delayed inputs. So
ACCma20 averages the first sample's value 19 - i times plus samples 0..i, and every
difference reaching before sample 0 is zero (``da_0 = 0``): ACCdma20_i sums the i
available differences and divides by 20 Ts. Both are defined from the first sample on;
a ring buffer initialised with the first sample computes exactly this.

GYRmag is in rad/s, the unit of the stored Gyr channel (the paper prints deg/s
because its Gyr is in deg/s; networks rescale inputs with mapminmax, so only
consistency matters). ACCdma20 divides by ``Ts``, so its unit is m/s^3 even though
Table 5 prints m/s^2.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy import signal

from margnet.core.errors import ConfigError, DataError, check_finite

#: Moving-average length of ACCma20 / ACCdma20 (samples; 200 ms at 100 Hz).
IMUF_WINDOW = 20
#: IMUf column names, in storage order.
IMUF_COLUMNS = ("ACCmag", "GYRmag", "ACCma20", "ACCdma20")


def _vec3(name: str, x) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise DataError(f"{name} must have shape (N, 3), got {a.shape}")
    check_finite(name, a)
    return a


def _causal_mean(x: np.ndarray, window: int, pad: float) -> np.ndarray:
    """Mean of the last ``window`` samples of ``x``, the past before sample 0 held at ``pad``."""
    if window == 1:
        return x.copy()
    b = np.full(window, 1.0 / window)
    # lfilter_zi(b, 1) is the FIR state after an infinitely long constant-1 input
    zi = signal.lfilter_zi(b, [1.0]) * pad
    y, _ = signal.lfilter(b, [1.0], x, zi=zi)
    return y


def imuf(acc_mps2, gyr_rads, rate_hz: float, window: int = IMUF_WINDOW) -> np.ndarray:
    """IMUf features ``[ACCmag, GYRmag, ACCma20, ACCdma20]`` (N, 4) of Table 5.

    Parameters
    ----------
    acc_mps2 : (N, 3) accelerometer at the NN rate, m/s^2.
    gyr_rads : (N, 3) gyroscope at the NN rate, rad/s.
    rate_hz : NN sampling rate (Hz); ``Ts = 1 / rate_hz`` scales ACCdma20.
    window : moving-average length in samples (20 in the paper).

    Returns
    -------
    (N, 4) float64: m/s^2, rad/s, m/s^2, m/s^3. Start-up rule in the module docstring.
    """
    a = _vec3("acc_mps2", acc_mps2)
    w = _vec3("gyr_rads", gyr_rads)
    if a.shape[0] != w.shape[0]:
        raise DataError(f"acc_mps2 and gyr_rads differ in length ({a.shape[0]} vs {w.shape[0]})")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"IMUf rate_hz must be positive, got {rate_hz!r}")
    if int(window) != window or window < 1:
        raise ConfigError(f"IMUf window must be a positive integer, got {window!r}")
    n = a.shape[0]
    out = np.empty((n, 4))
    if n == 0:
        return out
    out[:, 0] = np.linalg.norm(a, axis=1)
    out[:, 1] = np.linalg.norm(w, axis=1)
    s = np.abs(a).sum(axis=1)
    out[:, 2] = _causal_mean(s, int(window), pad=s[0])
    d = np.zeros(n)
    d[1:] = np.abs(np.diff(a, axis=0)).sum(axis=1) * rate_hz  # / Ts; da_0 = 0 by the start-up rule
    out[:, 3] = _causal_mean(d, int(window), pad=0.0)
    return out


class ImufStream:
    """Sample-by-sample IMUf (the onboard form): two ring buffers of ``window`` values.

    ``update(acc, gyr)`` returns the same row :func:`imuf` gives for that sample.
    """

    def __init__(self, rate_hz: float, window: int = IMUF_WINDOW):
        if not rate_hz > 0 or int(window) != window or window < 1:
            raise ConfigError(f"ImufStream needs rate_hz > 0 and a positive integer window, got {rate_hz}, {window}")
        self.rate_hz = float(rate_hz)
        self.window = int(window)
        self._s = np.zeros(self.window)  # |ax|+|ay|+|az| of the last `window` samples
        self._d = np.zeros(self.window)  # (|dax|+|day|+|daz|)/Ts of the last `window` samples
        self._k = 0  # ring position
        self._prev: np.ndarray | None = None

    def update(self, acc_mps2, gyr_rads) -> np.ndarray:
        """Push one sample (acc m/s^2, gyr rad/s, shape (3,)); returns ``[ACCmag, GYRmag, ACCma20, ACCdma20]``."""
        a = np.asarray(acc_mps2, dtype=np.float64)
        w = np.asarray(gyr_rads, dtype=np.float64)
        s = float(np.abs(a).sum())
        if self._prev is None:
            self._s[:] = s  # start-up: the past repeats the first sample ...
            self._d[:] = 0.0  # ... so its differences are zero
            d = 0.0
        else:
            d = float(np.abs(a - self._prev).sum()) * self.rate_hz
        self._prev = a.copy()
        self._s[self._k] = s
        self._d[self._k] = d
        self._k = (self._k + 1) % self.window
        return np.array([np.linalg.norm(a), np.linalg.norm(w), self._s.mean(), self._d.mean()])


# --- decimation -------------------------------------------------------------------------

#: Anti-alias methods accepted by :func:`decimate`.
METHODS = ("block", "butter")


def decimation_factor(raw_rate_hz: float, rate_hz: float | None = None, decimation: int | None = None) -> int:
    """Integer decimation ``D`` taking ``raw_rate_hz`` to ``rate_hz`` (or given directly).

    ``rate_hz`` may be rounded as printed (``166.67``, ``83.3``): it is accepted when
    ``raw_rate_hz / D`` is within 0.1 % of it for an integer ``D``; otherwise a
    ConfigError names the nearest valid rates.
    """
    if decimation is not None:
        if rate_hz is not None:
            raise ConfigError("give either a rate or a decimation factor, not both")
        if isinstance(decimation, bool) or int(decimation) != decimation or decimation < 1:
            raise ConfigError(f"decimation must be a positive integer, got {decimation!r}")
        return int(decimation)
    if rate_hz is None:
        raise ConfigError("need a rate or a decimation factor")
    if not (np.isfinite(rate_hz) and 0 < rate_hz <= raw_rate_hz):
        raise ConfigError(f"rate {rate_hz!r} Hz must be positive and at most the raw rate {raw_rate_hz:g} Hz")
    d = max(1, round(raw_rate_hz / rate_hz))
    if abs(raw_rate_hz / d - rate_hz) > 1e-3 * rate_hz:
        lo, hi = raw_rate_hz / (d + 1), raw_rate_hz / max(d - 1, 1)
        near = sorted({raw_rate_hz / d, lo, hi}, reverse=True)
        raise ConfigError(
            f"rate {rate_hz:g} Hz is not {raw_rate_hz:g} Hz divided by an integer "
            f"(nearest: {', '.join(f'{r:.6g}' for r in near)} Hz)"
        )
    return int(d)


def antialias_sos(factor: int, order: int = 4, cutoff: float = 0.8) -> np.ndarray:
    """Butterworth low-pass (second-order sections) for decimation by ``factor``.

    ``cutoff`` is the -3 dB frequency as a fraction of the *output* Nyquist frequency.
    """
    if not 0 < cutoff < 1:
        raise ConfigError(f"anti-alias cutoff must be in (0, 1) of the output Nyquist, got {cutoff!r}")
    if int(order) != order or order < 1:
        raise ConfigError(f"anti-alias order must be a positive integer, got {order!r}")
    return signal.butter(int(order), cutoff / factor, btype="low", output="sos")


def block_end_indices(n: int, factor: int) -> np.ndarray:
    """Raw indices of the decimated instants: the last sample of each full block of ``factor``."""
    return np.arange(n // factor) * factor + (factor - 1)


#: Raw samples per piece in :func:`decimate`: its temporaries stay this size however long the log.
DECIMATE_CHUNK = 1 << 18


@numba.njit(cache=True)
def _block_mean(a, factor):  # pragma: no cover - numba
    """Mean of each block of ``factor`` rows of ``a`` (M * factor, C), C >= 2, summed in row order.

    The same additions in the same order as ``a.reshape(M, factor, C).mean(axis=1)`` (numpy adds a
    strided axis row by row, then divides by the count), so the same bits, without its slow strided
    reduction (~6x faster on (N, 3) sensor arrays).
    """
    m = a.shape[0] // factor
    out = np.empty((m, a.shape[1]))
    for i in range(m):
        b = i * factor
        for j in range(a.shape[1]):
            s = a[b, j]
            for k in range(1, factor):
                s += a[b + k, j]
            out[i, j] = s / factor
    return out


def _block_means(a: np.ndarray, factor: int) -> np.ndarray:
    """``a[:M D].reshape(M, D, ...).mean(axis=1)`` for an (N, ...) array, bit for bit."""
    m = a.shape[0] // factor
    tail = a.shape[1:]
    width = int(np.prod(tail)) if tail else 1
    if width == 1:
        # one column: numpy reduces a contiguous axis pairwise, a different order; keep numpy's
        return a[: m * factor].reshape((m, factor) + tail).mean(axis=1)
    flat = np.ascontiguousarray(a[: m * factor]).reshape(m * factor, width)
    return _block_mean(flat, factor).reshape((m,) + tail)


def decimate(x, factor: int, method: str = "block", order: int = 4, cutoff: float = 0.8,
             chunk: int = DECIMATE_CHUNK) -> np.ndarray:
    """Causal anti-aliased decimation of ``x`` (N, ...) by ``factor`` along axis 0.

    Output sample ``j`` belongs to the instant of raw sample ``(j + 1) D - 1`` (the
    last one of its block) and uses raw samples up to it only; ``N // D`` samples
    come out (a trailing partial block is dropped).

    method ``"block"``: the mean of the ``D`` samples of block ``j`` (raw samples
    ``jD .. jD + D - 1``): for a gyro this is the angle increment / block time, for a
    true acceleration the velocity increment / block time, so integrating the
    decimated signal lands on the raw signal's integral at every instant. Group delay
    ``(D - 1) / 2`` raw samples.

    method ``"butter"``: a Butterworth low-pass (:func:`antialias_sos`) run causally
    (``sosfilt``, state initialised as if the first sample had always been there),
    then sampled at the block ends. Steeper stop band, frequency-dependent delay.

    The signal goes through in pieces of about ``chunk`` raw samples (whole blocks; the
    Butterworth state carried from piece to piece), so the temporaries stay that size on a long
    log; the output is the same, bit for bit, as one pass over the whole signal (tested).
    """
    a = np.asarray(x, dtype=np.float64)
    if int(factor) != factor or factor < 1:
        raise ConfigError(f"decimation factor must be a positive integer, got {factor!r}")
    factor = int(factor)
    if method not in METHODS:
        raise ConfigError(f"unknown anti-alias method {method!r} (valid: {', '.join(METHODS)})")
    check_finite("signal to decimate", a)  # whole: its message counts and places the bad values
    n = a.shape[0]
    m = n // factor
    if factor == 1:
        return a.copy()
    step = max(1, int(chunk) // factor) * factor  # whole blocks per piece
    out = np.empty((m,) + a.shape[1:])
    if method == "block":
        for s in range(0, m * factor, step):
            piece = a[s:min(s + step, m * factor)]
            out[s // factor:s // factor + piece.shape[0] // factor] = _block_means(piece, factor)
        return out
    sos = antialias_sos(factor, order, cutoff)
    if n == 0:
        return a[:0].copy()
    # zi per section and per channel: steady state for a constant input equal to x[0]
    zi = signal.sosfilt_zi(sos).reshape((sos.shape[0], 2) + (1,) * (a.ndim - 1)) * a[0]
    for s in range(0, n, step):
        piece = a[s:s + step]
        y, zi = signal.sosfilt(sos, piece, axis=0, zi=zi)
        # block ends inside this piece (a piece starts at a block start: step is whole blocks)
        out[s // factor:s // factor + piece.shape[0] // factor] = y[factor - 1::factor][: piece.shape[0] // factor]
    return out


def group_delay_s(factor: int, raw_rate_hz: float, method: str = "block", order: int = 4,
                  cutoff: float = 0.8) -> float:
    """Low-frequency group delay (s) of the anti-alias filter of :func:`decimate`."""
    if method == "block" or factor == 1:
        return (factor - 1) / 2.0 / raw_rate_hz
    b, a = signal.sos2tf(antialias_sos(factor, order, cutoff))
    _, gd = signal.group_delay((b, a), w=[1e-4 * np.pi / factor])
    return float(gd[0]) / raw_rate_hz


class Decimator:
    """Streaming :func:`decimate` (the onboard form); ``update(x)`` returns a sample or None.

    Feed raw samples one by one; every ``factor``-th call returns the decimated sample
    :func:`decimate` gives for that block.
    """

    def __init__(self, factor: int, method: str = "block", order: int = 4, cutoff: float = 0.8):
        if method not in METHODS:
            raise ConfigError(f"unknown anti-alias method {method!r} (valid: {', '.join(METHODS)})")
        self.factor = int(factor)
        self.method = method
        self._sos = antialias_sos(self.factor, order, cutoff) if method == "butter" and self.factor > 1 else None
        self._zi = None
        self._acc = None
        self._count = 0

    def update(self, x) -> np.ndarray | None:
        """Push one raw sample (any shape); returns the decimated sample at a block end, else None."""
        v = np.asarray(x, dtype=np.float64)
        if self._sos is not None:
            if self._zi is None:
                self._zi = signal.sosfilt_zi(self._sos).reshape((self._sos.shape[0], 2) + (1,) * v.ndim) * v
            y, self._zi = signal.sosfilt(self._sos, v[None], axis=0, zi=self._zi)
            v = y[0]
            self._count += 1
            if self._count == self.factor:
                self._count = 0
                return v
            return None
        self._acc = v.copy() if self._count == 0 else self._acc + v
        self._count += 1
        if self._count == self.factor:
            self._count = 0
            return self._acc / self.factor
        return None
