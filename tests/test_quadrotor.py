"""Quadrotor flights with GNSS truth: the reader, the clock alignment, the smoothed truth."""

from __future__ import annotations

import numpy as np
import pytest

from margnet.core.errors import DataError
from margnet.core.frames import GRAVITY_MPS2, quat_from_euler, quat_rotate
from margnet.io.quadrotor import GnssTruth, frd_ned_to_quat, list_flights, read_flight
from margnet.real.gnss import GnssConfig, band_limit, clock_offset, flight_truth


@pytest.fixture(scope="module")
def flights():
    from conftest import SHARED

    root = SHARED / "data" / "quadrotor" / "horizontal"
    if not root.is_dir():
        pytest.skip(f"quadrotor flights not found at {root} (../shared is absent)")
    return list_flights(root)


def test_reader_units_and_frames(flights):
    assert len(flights) == 21 and flights[0].name == "path_01"
    marg, truth = read_flight(flights[0])
    assert marg.mag_uT is None and marg.rate_hz == pytest.approx(120.0, rel=1e-3)
    # specific force: the up axis carries gravity plus the turns' thrust; gyro converted from deg/s
    assert 0.9 * GRAVITY_MPS2 < np.median(marg.acc_mps2[:, 2]) < 1.2 * GRAVITY_MPS2
    assert np.median(np.abs(marg.acc_mps2[:, :2])) < 2.0
    assert np.abs(marg.gyr_rads).max() < 10.0
    assert truth.pos_m[0] == pytest.approx([0, 0, 0], abs=1e-6)  # ENU from the start point
    assert np.diff(truth.t_s).mean() == pytest.approx(0.1, rel=1e-3)


def test_frd_ned_attitude_conversion():
    # heading 90 deg (east), level: body x (forward) points east = ENU +x
    q = frd_ned_to_quat(np.array([0.0]), np.array([0.0]), np.array([90.0]))
    np.testing.assert_allclose(quat_rotate(q, np.array([[1.0, 0, 0]]))[0], [1, 0, 0], atol=1e-12)
    # nose up 10 deg (FRD pitch +10), heading north: forward axis climbs towards +z (up)
    q = frd_ned_to_quat(np.array([0.0]), np.array([10.0]), np.array([0.0]))
    fwd = quat_rotate(q, np.array([[1.0, 0, 0]]))[0]
    np.testing.assert_allclose(fwd, [0, np.cos(np.radians(10)), np.sin(np.radians(10))], atol=1e-12)
    # right wing down 15 deg (FRD roll +15): the left (FLU +y) axis rises
    q = frd_ned_to_quat(np.array([15.0]), np.array([0.0]), np.array([0.0]))
    assert quat_rotate(q, np.array([[0, 1.0, 0]]))[0][2] == pytest.approx(np.sin(np.radians(15)))


def test_clock_offset_recovers_a_known_lag():
    rng = np.random.default_rng(0)
    t = np.arange(0, 30, 1 / 120)
    tt = np.arange(0, 30.05, 0.1)
    roll = lambda s: 10 * np.sin(0.9 * s) + 4 * np.sin(2.3 * s + 1)  # noqa: E731
    pitch = lambda s: 8 * np.cos(0.7 * s) + 3 * np.sin(1.9 * s)  # noqa: E731
    lag_true = -0.437
    imu = np.stack([roll(t + lag_true), pitch(t + lag_true)], axis=1) + 0.1 * rng.normal(size=(t.size, 2))
    gt = np.stack([roll(tt), -pitch(tt)], axis=1)  # FRD pitch
    lag, r = clock_offset(t, imu, tt, gt, 1.5)
    assert lag == pytest.approx(lag_true, abs=0.004) and r > 0.99


def test_smoothed_truth_of_a_slow_sinusoid():
    t = np.arange(0, 40, 1 / 120)
    tt = np.arange(0, 40.05, 0.1)
    w = 2 * np.pi * 0.1  # well inside the 0.5 Hz band: the spline passes it (gain 0.998)
    pos = np.stack([3 * np.sin(w * tt), 2 * np.cos(w * tt), 0 * tt], axis=1)
    from margnet.core.records import MargRecord

    marg = MargRecord(t_s=t, acc_mps2=np.zeros((t.size, 3)), gyr_rads=np.zeros((t.size, 3)), mag_uT=None,
                      rate_hz=120.0)
    truth = GnssTruth(t_s=tt, pos_m=pos, quat_wxyz=frd_ned_to_quat(0 * tt, 0 * tt, 0 * tt),
                      euler_frd_deg=np.zeros((tt.size, 3)))
    ft = flight_truth(marg, truth, GnssConfig(offset_s=0.0))
    v = ft.valid
    acc_true = np.stack([-3 * w**2 * np.sin(w * t), -2 * w**2 * np.cos(w * t), 0 * t], axis=1)
    np.testing.assert_allclose(ft.acc_mps2[v], acc_true[v], atol=0.01 * 3 * w**2)
    vel_true = np.stack([3 * w * np.cos(w * t), -2 * w * np.sin(w * t), 0 * t], axis=1)
    np.testing.assert_allclose(ft.vel_mps[v], vel_true[v], atol=0.01 * 3 * w)
    assert ft.offset_s == 0.0 and np.isnan(ft.offset_r)
    assert not v[0] and not v[-1] and v[t.size // 2]


def test_real_flight_truth_agrees_with_the_imu(flights):
    marg, truth = read_flight(flights[0])
    ft = flight_truth(marg, truth)
    assert ft.offset_r > 0.99 and -1.5 < ft.offset_s < 1.5
    # the IMU's own world-frame acceleration, low-passed to the truth band, matches horizontally
    q = quat_from_euler(np.radians(truth.meta["imu_euler_deg"]))
    aw = quat_rotate(q, marg.acc_mps2) - np.array([0, 0, GRAVITY_MPS2])
    awf = band_limit(aw, marg.rate_hz, ft.cutoff_hz)
    for j in (0, 1):
        assert np.corrcoef(ft.acc_mps2[ft.valid, j], awf[ft.valid, j])[0, 1] > 0.95


def test_bad_flight_folders(tmp_path):
    with pytest.raises(DataError, match="not a flight folder"):
        read_flight(tmp_path)
    (tmp_path / "IMU_1.csv").write_text("time,Acc_X\n0,1\n")
    (tmp_path / "GT.csv").write_text("time\n0\n")
    with pytest.raises(DataError, match="missing column 'Euler_X'"):
        read_flight(tmp_path)


def test_repair_time_drops_repeats_and_fills_short_gaps():
    from margnet.io.quadrotor import repair_time

    t = np.array([0.0, 0.1, 0.2, 0.4, 0.4, 0.5, 0.45, 0.6])  # a lost sample, a repeat, a step back
    v = t * 10.0
    v[4] = -99.0  # the garbled repeated row
    cols, counts = repair_time({"time": t, "v": v})
    np.testing.assert_allclose(cols["time"], [0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    np.testing.assert_allclose(cols["v"], [0, 1, 2, 3, 4, 5, 6])
    assert counts == {"dropped_rows": 2, "filled_samples": 1}
    with pytest.raises(DataError, match="gap of 5 samples"):
        repair_time({"time": np.array([0.0, 0.1, 0.7, 0.8])})


def test_real_glitch_is_repaired_and_counted(flights):
    marg, truth = read_flight(flights[12])  # path_13: one repeated, garbled row after a lost sample
    assert truth.meta["imu_repairs"] == {"dropped_rows": 1, "filled_samples": 1}
    assert np.diff(marg.t_s).max() < 1.5 / marg.rate_hz
