"""IMUf features (Table 5) against hand-computed values; decimation filters and their delays."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import signal

from margnet.core.errors import ConfigError, DataError
from margnet.features.imuf import (
    Decimator,
    ImufStream,
    block_end_indices,
    decimate,
    decimation_factor,
    group_delay_s,
    imuf,
)

ACC = np.array([[1.0, 2.0, 2.0], [0.0, 3.0, 4.0], [-1.0, -2.0, 2.0], [2.0, 0.0, 0.0]])
GYR = np.array([[0.1, 0.2, 0.2], [0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [0.0, 0.0, 1.0]])


def test_imuf_hand_computed_window20():
    # |a| = 3 5 3 2; |w| = 0.3 0 5 1; s = |ax|+|ay|+|az| = 5 7 5 2; past repeats s_0 = 5
    # ACCma20: (19*5+5)/20, (18*5+12)/20, (17*5+17)/20, (16*5+19)/20
    # |da| sums: -, 4, 8, 7 -> / Ts (0.01 s) = 400 800 700; ACCdma20 = cumsum / 20
    f = imuf(ACC, GYR, rate_hz=100.0)
    expected = np.array([
        [3.0, 0.3, 5.0, 0.0],
        [5.0, 0.0, 5.1, 20.0],
        [3.0, 5.0, 5.1, 60.0],
        [2.0, 1.0, 4.95, 95.0],
    ])
    np.testing.assert_allclose(f, expected, rtol=1e-12, atol=1e-12)


def test_imuf_hand_computed_window_slides():
    # window 2 forgets older samples: ACCma = (5+5)/2, (5+7)/2, (7+5)/2, (5+2)/2; ACCdma at 50 Hz (Ts 0.02 s)
    f = imuf(ACC, GYR, rate_hz=50.0, window=2)
    np.testing.assert_allclose(f[:, 2], [5.0, 6.0, 6.0, 3.5], rtol=1e-12)
    np.testing.assert_allclose(f[:, 3], [0.0, 100.0, 300.0, 375.0], rtol=1e-12)


def _literal(acc, gyr, rate_hz, window):
    """Table 5 literally, with the past before sample 0 held at sample 0."""
    n = len(acc)
    pad = np.vstack([np.repeat(acc[:1], window, axis=0), acc])  # pad[window + i] = acc[i]
    out = np.zeros((n, 4))
    for i in range(n):
        j = window + i
        out[i, 0] = np.sqrt(np.sum(acc[i] ** 2))
        out[i, 1] = np.sqrt(np.sum(gyr[i] ** 2))
        out[i, 2] = sum(np.sum(np.abs(pad[k])) for k in range(j - window + 1, j + 1)) / window
        out[i, 3] = sum(np.sum(np.abs(pad[k] - pad[k - 1])) for k in range(j - window + 1, j + 1)) * rate_hz / window
    return out


@settings(max_examples=25, deadline=None)
@given(arrays(np.float64, (45, 6), elements=st.floats(-30, 30)), st.integers(1, 25),
       st.sampled_from([20.0, 100.0, 250.0]))
def test_imuf_batch_equals_literal_and_stream(x, window, rate):
    acc, gyr = x[:, :3], x[:, 3:]
    f = imuf(acc, gyr, rate, window)
    np.testing.assert_allclose(f, _literal(acc, gyr, rate, window), rtol=1e-9, atol=1e-8)
    st_ = ImufStream(rate, window)
    g = np.array([st_.update(a, w) for a, w in zip(acc, gyr, strict=True)])
    np.testing.assert_allclose(g, f, rtol=1e-9, atol=1e-8)


def test_imuf_is_causal_and_constant_input_is_steady(rng):
    acc = rng.normal(size=(60, 3))
    gyr = rng.normal(size=(60, 3))
    f = imuf(acc, gyr, 100.0)
    acc2 = acc.copy()
    acc2[40:] += 5.0
    np.testing.assert_array_equal(imuf(acc2, gyr, 100.0)[:40], f[:40])
    c = imuf(np.tile([0.0, 0.0, 9.81], (30, 1)), np.zeros((30, 3)), 100.0)
    np.testing.assert_allclose(c[:, 2], 9.81, rtol=1e-12)
    np.testing.assert_array_equal(c[:, 3], 0.0)


def test_imuf_bad_input():
    bad = ACC.copy()
    bad[1, 2] = np.nan
    with pytest.raises(DataError, match="acc_mps2 holds 1 non-finite"):
        imuf(bad, GYR, 100.0)
    with pytest.raises(DataError, match="shape"):
        imuf(ACC[:, :2], GYR, 100.0)
    with pytest.raises(DataError, match="differ in length"):
        imuf(ACC, GYR[:3], 100.0)
    with pytest.raises(ConfigError, match="window"):
        imuf(ACC, GYR, 100.0, window=0)


# --- decimation ----------------------------------------------------------------------


@pytest.mark.parametrize("rate, d", [(250, 4), (166.67, 6), (125, 8), (100, 10), (83.3, 12), (62.5, 16),
                                     (50, 20), (40, 25), (31.25, 32), (25, 40), (20, 50)])
def test_appendix_a_rates(rate, d):
    assert decimation_factor(1000.0, rate) == d


@pytest.mark.parametrize("rate", [300.0, 0.0, -5.0, 2000.0, float("nan")])
def test_rejects_non_divisor_rates(rate):
    with pytest.raises(ConfigError):
        decimation_factor(1000.0, rate)


def test_decimation_arguments():
    assert decimation_factor(1000.0, decimation=7) == 7
    with pytest.raises(ConfigError, match="not both"):
        decimation_factor(1000.0, 100.0, 10)
    with pytest.raises(ConfigError, match="positive integer"):
        decimation_factor(1000.0, decimation=2.5)


def test_block_mean_hand_computed():
    x = np.arange(23.0)
    y = decimate(x, 5)
    np.testing.assert_array_equal(y, [2.0, 7.0, 12.0, 17.0])  # partial last block dropped
    np.testing.assert_array_equal(block_end_indices(23, 5), [4, 9, 14, 19])
    x2 = np.stack([x, -2 * x], axis=1)
    np.testing.assert_array_equal(decimate(x2, 5)[:, 1], -2 * y)


def test_block_mean_preserves_integral(rng):
    # integrating the decimated signal at the low rate gives the raw integral at every block end
    d, fs = 10, 1000.0
    a = rng.normal(size=(3000, 3))
    v_raw = np.cumsum(a, axis=0) / fs
    v_low = np.cumsum(decimate(a, d), axis=0) * d / fs
    np.testing.assert_allclose(v_low, v_raw[block_end_indices(3000, d)], atol=1e-12)


@pytest.mark.parametrize("method", ["block", "butter"])
@pytest.mark.parametrize("d", [4, 10, 50])
def test_group_delay_matches_ramp_lag(method, d):
    # a slow ramp x = t goes through a linear-phase-at-DC filter as t - delay
    fs = 1000.0
    t = np.arange(40 * d * 20) / fs
    y = decimate(t, d, method)
    tj = t[block_end_indices(len(t), d)]
    lag = (tj - y)[-5:]
    np.testing.assert_allclose(lag, group_delay_s(d, fs, method), rtol=1e-3, atol=1e-7)


@pytest.mark.parametrize("method", ["block", "butter"])
def test_decimate_causal_constant_and_stream(method, rng):
    x = rng.normal(size=(400, 3)) + 4.0
    y = decimate(x, 10, method)
    x2 = x.copy()
    x2[250:] = 0.0
    np.testing.assert_array_equal(decimate(x2, 10, method)[:25], y[:25])  # block 24 ends at raw 249
    c = decimate(np.full((200, 2), 3.5), 10, method)
    np.testing.assert_allclose(c, 3.5, rtol=1e-12)
    dec = Decimator(10, method)
    out = [o for o in (dec.update(v) for v in x) if o is not None]
    np.testing.assert_allclose(np.array(out), y, rtol=1e-12, atol=1e-12)


def test_butter_attenuates_more_than_block_above_nyquist():
    # a 70 Hz tone aliases to 30 Hz at 100 Hz; compare what survives
    fs, d = 1000.0, 10
    t = np.arange(20000) / fs
    x = np.sin(2 * np.pi * 70.0 * t)
    # the 30 Hz alias sampled at 100 Hz visits 10 equally spaced phases, so rms * sqrt(2) is its amplitude
    amp = {m: np.sqrt(2 * np.mean(decimate(x, d, m)[200:] ** 2)) for m in ("block", "butter")}
    h_block = abs(np.sin(np.pi * 70 * d / fs) / (d * np.sin(np.pi * 70 / fs)))  # Dirichlet kernel
    assert amp["block"] == pytest.approx(h_block, rel=1e-6)
    _, h = signal.sosfreqz(signal.butter(4, 0.08, output="sos"), worN=[2 * np.pi * 70 / fs])
    assert amp["butter"] == pytest.approx(abs(h[0]), rel=1e-3)
    assert amp["butter"] < amp["block"]


def test_decimate_rejects_nan_and_bad_method():
    with pytest.raises(DataError, match="non-finite"):
        decimate(np.array([1.0, np.inf, 2.0, 3.0]), 2)
    with pytest.raises(ConfigError, match="unknown anti-alias method"):
        decimate(np.zeros(4), 2, "median")
