"""True acceleration from optical positions: closed forms, gap masks, matched band, BROAD vs R(q) acc - g."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import freqz

from margnet.core.errors import DataError
from margnet.dataset import DatasetConfig
from margnet.features.compute import resampler
from margnet.io.broad import read_broad
from margnet.real.optical import (
    OpticalConfig,
    agreement,
    band_cutoff_hz,
    band_fir,
    band_limit,
    imu_world_acceleration,
    optical_truth,
)

FS = 2000.0 / 7.0
W = 2 * np.pi * np.array([0.3, 0.5, 1.1])
AMP = np.array([0.3, 0.2, 0.1])


def _tones(t):
    return AMP * np.sin(W * t[:, None]), AMP * W * np.cos(W * t[:, None]), -AMP * W**2 * np.sin(W * t[:, None])


def test_band_fir_is_the_savgol_second_derivative_band():
    for rate in (100.0, 200.0):
        g = band_fir(rate)
        assert g.size % 2 == 1 and abs(g.sum() - 1.0) < 1e-9
        np.testing.assert_allclose(g, g[::-1], atol=1e-9 * np.abs(g).max())  # symmetric: zero phase
        fc = band_cutoff_hz(rate)
        _, h = freqz(g, worN=[fc - 0.05, fc + 0.05], fs=rate)
        assert 20 * np.log10(abs(h[0])) > -3.0 > 20 * np.log10(abs(h[1]))
    assert 9.0 < band_cutoff_hz(100.0) < 11.0
    assert band_cutoff_hz(100.0, OpticalConfig(sg_window_s=0.3)) < band_cutoff_hz(100.0)


def test_closed_form_tones_with_gaps():
    t = np.arange(int(40 * FS)) / FS
    p, v, a = _tones(t)
    pos = p + 1.5  # an offset, as in a capture volume
    pos[1000:1010] = np.nan
    pos[5000:5100] = np.nan  # 0.35 s, like BROAD's longest
    rs = resampler(FS, DatasetConfig())
    out = optical_truth(t, pos, rs)
    tt = out["t_s"]
    _, v_nn, a_nn = _tones(tt)
    for k in ("pos_m", "vel_mps", "acc_mps2"):
        assert np.all(np.isfinite(out[k]))
    ok = out["valid"]
    # samples whose support touches a gap are masked, the rest are kept
    guard = out["meta"]["guard_s"]
    near = np.zeros_like(ok)
    for i0, i1 in ((1000, 1010), (5000, 5100)):
        near |= (tt > t[i0] - guard - 0.02) & (tt < t[i1 - 1] + guard + 0.02)
    assert not ok[(tt > t[1000]) & (tt < t[1009])].any() and not ok[(tt > t[5000]) & (tt < t[5099])].any()
    assert ok[~near & (tt > 1.0) & (tt < tt[-1] - 1.0)].all()
    np.testing.assert_allclose(out["pos_m"][ok], (_tones(tt)[0] + 1.5)[ok], atol=2e-5)
    np.testing.assert_allclose(out["vel_mps"][ok], v_nn[ok], atol=1.5e-3)  # SG bias at 1.1 Hz: 0.1 %
    # the acceleration equals the analytic one through the truth's band (matched) ...
    np.testing.assert_allclose(out["acc_mps2"][ok], band_limit(a_nn, 100.0)[ok], atol=1e-3 * np.abs(a_nn).max())
    # ... and, these tones being far below the band edge, the analytic acceleration itself
    np.testing.assert_allclose(out["acc_mps2"][ok], a_nn[ok], atol=1e-2 * np.abs(a_nn).max())


@settings(max_examples=15, deadline=None)
@given(f=st.floats(1.0, 6.0))
def test_matched_band_tracks_the_second_difference(f):
    # a tone of any in-band frequency: truth and band-limited true acceleration agree within D2's sinc^2 error
    t = np.arange(int(20 * FS)) / FS
    w = 2 * np.pi * f
    pos = np.column_stack([np.sin(w * t), np.cos(w * t), 0.5 * np.sin(w * t)]) * 0.01
    out = optical_truth(t, pos, resampler(FS, DatasetConfig()))
    tt = out["t_s"]
    acc = -w**2 * np.column_stack([np.sin(w * tt), np.cos(w * tt), 0.5 * np.sin(w * tt)]) * 0.01
    ok = out["valid"]
    sinc2 = np.sinc(f / 100.0) ** 2
    err = np.abs(out["acc_mps2"][ok] - sinc2 * band_limit(acc, 100.0)[ok]).max()
    assert err < 2e-3 * np.abs(acc).max()


def test_bad_optical_input():
    t = np.arange(200) / FS
    rs = resampler(FS, DatasetConfig())
    with pytest.raises(DataError, match="fewer than two finite optical samples"):
        optical_truth(t, np.full((200, 3), np.nan), rs, path="trial.mat")
    with pytest.raises(DataError, match="expected \\(200, 3\\)"):
        optical_truth(t, np.zeros((200, 2)), rs)
    with pytest.raises(DataError, match="too few"):
        optical_truth(t[:30], np.zeros((30, 3)), rs)


def test_broad_truth_agrees_with_the_imu(broad_dir):
    # BROAD trial 10 (hand-held translations): optical acceleration vs R(opt_quat) acc - g, same band
    trial = read_broad(broad_dir / "10_undisturbed_slow_translation_A.mat")
    rs = resampler(trial.rate_hz, DatasetConfig())
    out = optical_truth(trial.marg.t_s, trial.opt_pos, rs, quat_wxyz=trial.opt_quat)
    assert out["meta"]["filled_raw_samples"] == 42
    q_ok = np.all(np.isfinite(trial.opt_quat), axis=1)
    a_imu = imu_world_acceleration(np.where(q_ok[:, None], trial.opt_quat, [1.0, 0, 0, 0]), trial.marg.acc_mps2)
    a_imu = band_limit(rs.apply(a_imu), rs.rate_hz)
    mv = rs.sample(trial.movement.astype(float)) > 0.5
    ag = agreement(a_imu, out["acc_mps2"], out["valid"] & out["quat_valid"] & mv)
    assert ag["n"] > 11000
    assert min(ag["r"].values()) > 0.99, ag
    assert max(ag["rms_mps2"]) < 0.25 and max(np.abs(ag["mean_mps2"])) < 0.1, ag
    # a frame error would show: the same check with x and y swapped fails
    assert agreement(a_imu[:, [1, 0, 2]], out["acc_mps2"], out["valid"] & mv)["r"]["X"] < 0.5
