"""Dataset channels of real records: integer decimation == the database path, rational resampling, checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from margnet.core.errors import ConfigError, DataError
from margnet.core.frames import quat_angle
from margnet.core.records import MargRecord
from margnet.dataset import DatasetConfig
from margnet.features import channels as ch
from margnet.features.compute import process_scenario, record_channels, resampler
from test_dataset import analytic_scenario


def test_integer_ratio_gives_the_database_channels(rng):
    scn = analytic_scenario("000_x", 3.0, rng)
    for cfg in (DatasetConfig(), DatasetConfig(antialias="butter")):
        a = process_scenario(scn, 10, cfg, 1000.0)
        b = record_channels(scn.marg, cfg, truth=scn.truth)
        assert set(a) == set(b)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_broad_rate_is_resampled_by_7_over_20():
    rs = resampler(2000.0 / 7.0, DatasetConfig())
    assert not rs.integer and (rs.up, rs.down) == (7, 20) and rs.rate_hz == 100.0
    assert rs.n_out(2858) == 1000  # 2857 raw steps of 3.5 ms = 9.9995 s -> 1000 samples up to 9.99 s
    assert resampler(1000.0, DatasetConfig()).factor == 10
    assert resampler(250.0, DatasetConfig()).describe()["up"] == 2
    with pytest.raises(ConfigError, match="not a ratio of small integers"):
        resampler(np.pi * 100, DatasetConfig())
    with pytest.raises(ConfigError, match="above the raw rate"):
        resampler(50.0, DatasetConfig())


@settings(max_examples=20, deadline=None)
@given(f=st.floats(0.1, 20.0), ph=st.floats(0, 2 * np.pi))
def test_rational_resampling_keeps_in_band_tones(f, ph):
    fs = 2000.0 / 7.0
    t = np.arange(4000) / fs
    x = np.sin(2 * np.pi * f * t + ph)[:, None]
    rs = resampler(fs, DatasetConfig())
    y = rs.apply(x)
    tt = rs.times(t)
    assert tt[-1] <= t[-1] and y.shape == (tt.size, 1)
    np.testing.assert_allclose(tt[1] - tt[0], 0.01)
    inner = (tt > 0.5) & (tt < tt[-1] - 0.5)  # the ends see the line extension
    # zero phase: the resampled tone sits on the analytic one at the output instants
    np.testing.assert_allclose(y[inner, 0], np.sin(2 * np.pi * f * tt[inner] + ph), atol=2e-3)


def test_rational_path_end_to_end_and_truth(rng):
    # the analytic scenario sampled at BROAD's rate: channels at 100 Hz, truth resampled alike
    scn = analytic_scenario("000_b", 6.0, rng, rate=2000.0 / 7.0)
    out = record_channels(scn.marg, DatasetConfig(), truth=scn.truth)
    assert out["t_s"].shape[0] == out["EKFa"].shape[0] == (scn.marg.n - 1) * 7 // 20 + 1
    t = out["t_s"]
    w = 2 * np.pi * np.array([0.4, 0.3, 0.5])
    amp = np.array([1.0, 0.8, 0.3])
    inner = (t > 0.5) & (t < t[-1] - 0.5)
    np.testing.assert_allclose(out["pos_m"][inner], (amp * np.sin(w * t[:, None]))[inner], atol=1e-3)
    np.testing.assert_allclose(out["target"][inner], (-amp * w**2 * np.sin(w * t[:, None]))[inner], atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(out["ANGq"], axis=1), 1.0, atol=1e-12)
    # without translation the filters at 100 Hz must find the true attitude (as on decimated simulated data)
    spin = analytic_scenario("001_s", 6.0, rng, rate=2000.0 / 7.0, translate=False)
    out = record_channels(spin.marg, DatasetConfig(), truth=spin.truth)
    for f in ("EKF", "GRD", "VQF"):
        assert np.degrees(quat_angle(out[f"{f}q"], out["ANGq"]))[100:].mean() < 0.5, f
        assert np.sqrt(np.mean((out[f"{f}a"][100:] - out["target"][100:]) ** 2)) < 0.2, f


def test_missing_magnetometer_and_bad_records(rng):
    scn = analytic_scenario("000_m", 2.0, rng)
    m = scn.marg
    imu_only = MargRecord(t_s=m.t_s, acc_mps2=m.acc_mps2, gyr_rads=m.gyr_rads, mag_uT=None, rate_hz=m.rate_hz)
    out = record_channels(imu_only, DatasetConfig(), tokens=["Acc", "Gyr", "IMUf"], path="x.h5")
    assert set(out) == {"t_s", "Acc", "Gyr", "IMUf"}
    # no token list: the 6-axis variants of the filters (no magnetometer)
    assert set(record_channels(imu_only, DatasetConfig())) == {"t_s", "Acc", "Gyr", "IMUf", *ch.SIX_AXIS}
    with pytest.raises(DataError, match=r"x\.h5: missing channel 'mag': GRDa needs a magnetometer"):
        record_channels(imu_only, DatasetConfig(), tokens=["Acc", "GRDa"], path="x.h5")
    with pytest.raises(DataError, match="ANGe / ANGq need the true orientation"):
        record_channels(m, DatasetConfig(), tokens=["ANGq"])
    with pytest.raises(ConfigError, match="unknown channel token 'Foo'"):
        record_channels(m, DatasetConfig(), tokens=["Foo"])
    bad = MargRecord(t_s=m.t_s.copy(), acc_mps2=m.acc_mps2, gyr_rads=m.gyr_rads, mag_uT=m.mag_uT, rate_hz=m.rate_hz)
    bad.t_s[500:] += 0.1
    with pytest.raises(DataError, match="log: sample spacing .* at sample 500"):
        record_channels(bad, DatasetConfig())
    acc = m.acc_mps2.copy()
    acc[7, 2] = np.nan
    with pytest.raises(DataError, match="log acc holds 1 non-finite"):
        record_channels(MargRecord(t_s=m.t_s, acc_mps2=acc, gyr_rads=m.gyr_rads, mag_uT=m.mag_uT, rate_hz=1000.0),
                        DatasetConfig())
    short = MargRecord(t_s=m.t_s[:15], acc_mps2=acc[:15], gyr_rads=m.gyr_rads[:15], mag_uT=None, rate_hz=1000.0)
    with pytest.raises(DataError, match="too short"):
        record_channels(short, DatasetConfig())
