"""Generic CSV/HDF5 reader, unit plausibility checks, and the read_log dispatcher."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _real_synth import marg_from_truth, truth
from margnet.core.errors import ConfigError, DataError
from margnet.core.frames import FRD_TO_FLU, GRAVITY_MPS2
from margnet.io.generic import (
    ChannelSpec,
    LogMapping,
    axes_matrix,
    gyro_mag_rotation_ratio,
    pressure_to_altitude,
    read_generic,
)
from margnet.io.logs import load_mapping, log_kind, read_log, read_logs


@pytest.fixture(scope="module")
def marg():
    """20 s at 200 Hz of known motion (rotation up to ~60 deg in yaw)."""
    return marg_from_truth(truth(duration_s=20.0, rate_hz=200.0, seed=11))


def _h5(path, marg, mag=True, **attrs_units):
    with h5py.File(path, "w") as f:
        f["ts"] = marg.t_s
        f["acc"] = marg.acc_mps2
        f["gyr"] = marg.gyr_rads
        if mag:
            f["mag"] = marg.mag_uT
        for k, u in attrs_units.items():
            f[k].attrs["unit"] = u
    return path


def test_hdf5_contract_without_mapping(tmp_path, marg):
    """ts (s), acc (m/s^2), gyr (rad/s), optional mag: loads with no mapping file."""
    rec = read_log(_h5(tmp_path / "log.h5", marg))
    np.testing.assert_array_equal(rec.acc_mps2, marg.acc_mps2)
    np.testing.assert_array_equal(rec.gyr_rads, marg.gyr_rads)
    np.testing.assert_array_equal(rec.mag_uT, marg.mag_uT)
    assert rec.rate_hz == pytest.approx(200.0) and rec.baro_m is None
    imu = read_log(_h5(tmp_path / "imu.h5", marg, mag=False))
    assert imu.mag_uT is None
    with pytest.raises(DataError, match=r"imu\.h5: missing channel 'mag'"):
        read_logs(tmp_path / "imu.h5", required=("acc", "gyr", "mag"))


def test_hdf5_unit_attributes(tmp_path, marg):
    p = tmp_path / "u.h5"
    with h5py.File(p, "w") as f:
        f["ts"] = marg.t_s * 1e3
        f["ts"].attrs["unit"] = "ms"
        f["acc"] = marg.acc_mps2 / GRAVITY_MPS2
        f["acc"].attrs["unit"] = "g"
        f["gyr"] = np.rad2deg(marg.gyr_rads)
        f["gyr"].attrs["unit"] = "deg/s"
        f["mag"] = marg.mag_uT / 100.0
        f["mag"].attrs["unit"] = "gauss"
    rec = read_generic(p)
    np.testing.assert_allclose(rec.t_s, marg.t_s, atol=1e-12)
    np.testing.assert_allclose(rec.acc_mps2, marg.acc_mps2, atol=1e-12)
    np.testing.assert_allclose(rec.gyr_rads, marg.gyr_rads, atol=1e-12)
    np.testing.assert_allclose(rec.mag_uT, marg.mag_uT, atol=1e-12)


def _csv_frd(path, marg, with_mag=True):
    """A foreign-platform CSV: FRD axes, ms, g, deg/s, gauss, pressure in hPa, extra text column."""
    frd = FRD_TO_FLU.T  # FLU -> FRD (diagonal, its own inverse)
    acc = marg.acc_mps2 @ frd.T / GRAVITY_MPS2
    gyr = np.rad2deg(marg.gyr_rads @ frd.T)
    mag = marg.mag_uT @ frd.T / 100.0
    p_hpa = 1013.25 * (1 - marg.baro_m / 44330.77) ** (1 / 0.190263)
    head = "timestamp;ax;ay;az;gx;gy;gz;" + ("mx;my;mz;" if with_mag else "") + "p;mode"
    rows = [head]
    for k in range(marg.n):
        vals = [marg.t_s[k] * 1e3, *acc[k], *gyr[k]] + (list(mag[k]) if with_mag else []) + [p_hpa[k]]
        rows.append(";".join(f"{v:.9g}" for v in vals) + ";cruise")
    path.write_text("\n".join(rows) + "\n")
    return path


MAPPING = """
format = "csv"
delimiter = ";"
axes = ["x", "-y", "-z"]
[time]
columns = ["timestamp"]
unit = "ms"
[acc]
columns = ["ax", "ay", "az"]
unit = "g"
[gyr]
columns = ["gx", "gy", "gz"]
unit = "deg/s"
[mag]
columns = ["mx", "my", "mz"]
unit = "G"
[baro]
columns = ["p"]
unit = "hPa"
"""


def test_csv_with_mapping_file(tmp_path, marg):
    p = _csv_frd(tmp_path / "foreign.txt", marg)
    mp = tmp_path / "map.toml"
    mp.write_text(MAPPING)
    assert log_kind(p) == "generic-csv"
    rec = read_log(p, mp)
    np.testing.assert_allclose(rec.t_s, marg.t_s, atol=1e-9)
    np.testing.assert_allclose(rec.acc_mps2, marg.acc_mps2, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(rec.gyr_rads, marg.gyr_rads, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(rec.mag_uT, marg.mag_uT, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(rec.baro_m, marg.baro_m - marg.baro_m[0], atol=1e-3)
    # IMU-only platform: the same log without magnetometer columns, mag ignored
    q = _csv_frd(tmp_path / "imu.txt", marg, with_mag=False)
    mp2 = tmp_path / "map2.toml"
    mp2.write_text(MAPPING.replace('columns = ["mx", "my", "mz"]\nunit = "G"', "ignore = true"))
    assert read_log(q, mp2).mag_uT is None
    with pytest.raises(DataError, match=r"imu\.txt: missing column 'mx' for mag"):
        read_log(q, mp)


def test_mapping_file_is_strict(tmp_path):
    mp = tmp_path / "m.toml"
    mp.write_text('[acc]\ncolums = ["a", "b", "c"]\n')
    with pytest.raises(ConfigError, match=r"m\.toml: mapping\.acc: unknown key 'colums'"):
        load_mapping(mp)
    mp.write_text('[betaflight]\nacc_1G = 4096\n')
    assert load_mapping(mp)[1].acc_1G == 4096


def _write_csv(path, marg, acc_scale=1.0, gyr_scale=1.0, t_scale=1.0):
    cols = np.column_stack([marg.t_s * t_scale, marg.acc_mps2 * acc_scale, marg.gyr_rads * gyr_scale, marg.mag_uT])
    head = "ts,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,mag_x,mag_y,mag_z"
    np.savetxt(path, cols, delimiter=",", header=head, comments="", fmt="%.10g")
    return path


@pytest.mark.parametrize("kw, unit, msg", [
    ({"acc_scale": 1 / GRAVITY_MPS2}, None, r"acc_x,acc_y,acc_z: median \|acc\| = 1\.\d+ .*g given as m/s\^2"),
    ({"acc_scale": 1.0}, "g", r"acc_x,acc_y,acc_z: median \|acc\| = \d+ m/s\^2 .*m/s\^2 given as g"),
    ({"gyr_scale": 180 / np.pi}, None, r"gyr_x,gyr_y,gyr_z: \|gyro\| reaches \d+\.\d rad/s.*deg/s given as rad/s"),
    ({"gyr_scale": 1.0}, "deg/s", r"gyr_x,gyr_y,gyr_z: the gyro integrates to 0\.01\d+x .*rad/s given as deg/s"),
    ({"t_scale": 1e3}, None, r"ts: implausible sampling rate 0\.2 Hz; the time values look like ms"),
])
def test_wrong_units_are_caught(tmp_path, marg, kw, unit, msg):
    p = _write_csv(tmp_path / "u.csv", marg, **kw)
    m = LogMapping()
    if unit == "g":
        m.acc = ChannelSpec(unit="g")
    if unit == "deg/s":
        m.gyr = ChannelSpec(unit="deg/s")
    with pytest.raises(DataError, match=r"u\.csv: " + msg):
        read_generic(p, m)


def test_slow_rotation_deg_as_rad_caught_by_magnetometer(tmp_path):
    """Slow rotation logged in deg/s stays inside a gyro's range as rad/s; the magnetometer gives it away."""
    m = marg_from_truth(truth(duration_s=40.0, rate_hz=200.0, ang_amp_deg=(2.0, 2.0, 8.0), seed=4))
    w = np.rad2deg(np.linalg.norm(m.gyr_rads, axis=1)).max()
    assert 3 < w < 35  # deg/s read as rad/s would pass the magnitude test
    p = _write_csv(tmp_path / "slow.csv", m, gyr_scale=180 / np.pi)
    with pytest.raises(DataError, match=r"slow\.csv: gyr_x,gyr_y,gyr_z: the gyro integrates to 5\d\.\d+x .*"
                                        r"deg/s given as rad/s"):
        read_generic(p)


def test_fast_rotation_deg_as_rad_caught_without_mag(tmp_path):
    """Without a magnetometer the magnitude test still catches a fast spin logged in deg/s."""
    tr = truth(duration_s=10.0, rate_hz=200.0, ang_amp_deg=(120.0, 90.0, 400.0), seed=2)
    m = marg_from_truth(tr)
    cols = np.column_stack([m.t_s, m.acc_mps2, np.rad2deg(m.gyr_rads)])
    p = tmp_path / "spin.csv"
    np.savetxt(p, cols, delimiter=",", header="ts,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z", comments="")
    with pytest.raises(DataError, match=r"spin\.csv: gyr_x,gyr_y,gyr_z: \|gyro\| reaches .* deg/s given as rad/s"):
        read_generic(p)


def test_time_gap_nan_and_order(tmp_path, marg):
    good = _write_csv(tmp_path / "g.csv", marg).read_text().splitlines()
    bad = list(good)
    bad[100], bad[101] = bad[101], bad[100]
    (tmp_path / "order.csv").write_text("\n".join(bad) + "\n")
    with pytest.raises(DataError, match=r"order\.csv: ts: time is not strictly increasing at sample 100"):
        read_generic(tmp_path / "order.csv")
    (tmp_path / "gap.csv").write_text("\n".join(good[:300] + good[500:]) + "\n")
    with pytest.raises(DataError, match=r"gap\.csv: ts: gap of 1\.005 s at t = 1\.49"):
        read_generic(tmp_path / "gap.csv")
    cells = good[7].split(",")
    cells[5] = "nan"
    (tmp_path / "nan.csv").write_text("\n".join(good[:7] + [",".join(cells)] + good[8:]) + "\n")
    with pytest.raises(DataError, match=r"nan\.csv: gyr_y: 1 NaN/inf values \(first at sample 6\)"):
        read_generic(tmp_path / "nan.csv")
    cells[5] = ""
    (tmp_path / "empty.csv").write_text("\n".join(good[:7] + [",".join(cells)] + good[8:]) + "\n")
    with pytest.raises(DataError, match=r"empty\.csv: gyr_y: unreadable value in data row 6 \(file line 8\)"):
        read_generic(tmp_path / "empty.csv")
    (tmp_path / "nogyr.csv").write_text("\n".join([good[0].replace("gyr_z", "gz")] + good[1:]) + "\n")
    with pytest.raises(DataError, match=r"nogyr\.csv: missing column 'gyr_z' for gyr"):
        read_generic(tmp_path / "nogyr.csv")


def test_corrupt_hdf5(tmp_path):
    p = tmp_path / "bad.h5"
    p.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 100)
    with pytest.raises(DataError, match=r"bad\.h5: not a readable HDF5 file"):
        read_log(p)


@settings(max_examples=40, deadline=None)
@given(st.permutations([0, 1, 2]), st.lists(st.sampled_from([1, -1]), min_size=3, max_size=3))
def test_axes_matrix_signed_permutations(perm, signs):
    spec = [("-" if s < 0 else "") + "xyz"[i] for i, s in zip(perm, signs, strict=True)]
    C = np.zeros((3, 3))
    for row, (i, s) in enumerate(zip(perm, signs, strict=True)):
        C[row, i] = s
    if round(np.linalg.det(C)) == 1:
        np.testing.assert_array_equal(axes_matrix(spec), C)
    else:
        with pytest.raises(DataError, match="right-handed"):
            axes_matrix(spec)


def test_frd_axes_spec_is_frames_constant():
    np.testing.assert_array_equal(axes_matrix(["x", "-y", "-z"]), FRD_TO_FLU)


def test_rotation_ratio_near_one_for_consistent_data(marg):
    assert gyro_mag_rotation_ratio(marg.t_s, marg.gyr_rads, marg.mag_uT) == pytest.approx(1.0, abs=0.1)


def test_pressure_altitude_roundtrip():
    h = np.linspace(0, 120, 7)
    p = 101325.0 * (1 - h / 44330.77) ** (1 / 0.190263)
    np.testing.assert_allclose(pressure_to_altitude(p), h, atol=1e-6)


def test_broad_trial_through_dispatcher(broad_dir):
    p = broad_dir / "10_undisturbed_slow_translation_A.mat"
    assert log_kind(p) == "broad"
    rec = read_log(p, required=("acc", "gyr", "mag"))
    assert rec.rate_hz == pytest.approx(285.714, rel=1e-4) and rec.mag_uT is not None
