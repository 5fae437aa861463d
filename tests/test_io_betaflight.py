"""Betaflight blackbox readers on logs written by the tests in the exact formats.

* CSV: the layout ``blackbox_decode`` writes (``loopIteration, time (us), ...`` with ", "
  separators, ``%3d`` integers, text flag columns) plus the ``.headers.csv`` beside it.
* ``.bbl``: a tiny encoder following the blackbox format (header lines, I frames with
  unsigned/signed variable-byte fields, P frames with the increment / straight-line /
  previous predictors, the ``End of log`` event), decoded by orangebox. It uses only
  the VB encodings, not the tag8/tag2 group encodings real firmware also emits, so the
  ``.bbl`` path is not tested against a genuine flight controller log.
"""

from __future__ import annotations

import numpy as np
import pytest

from _real_synth import H_EARTH_UT, marg_from_truth, truth
from margnet.core.errors import DataError
from margnet.core.frames import GRAVITY_MPS2, NWU_TO_ENU, matrix_to_quat, quat_angle, quat_to_euler, quat_to_matrix
from margnet.io.betaflight import (
    BetaflightConfig,
    _scales,
    blackbox_log_count,
    read_betaflight_bbl,
    read_betaflight_csv,
    read_headers,
)
from margnet.io.logs import log_kind, read_logs
from margnet.trajectories.rough import RoughConfig, initial_attitude, mahony_attitude

ACC_1G = 2048
MAG_SCALE = 100.0 / 1090.0
HEADERS = {"Product": "Blackbox flight data recorder by Nicholas Sherlock", "Data version": "2",
           "Firmware type": "Cleanflight", "Firmware revision": "Betaflight 4.2.9 (test) STM32F405",
           "looptime": "1000", "gyro_scale": "0x3f800000", "acc_1G": str(ACC_1G), "motorOutput": "158,2047"}


def _raw(marg, hires=False):
    """Integer blackbox fields of an SI/FLU record, rounded as the firmware's lrintf does."""
    gyr = np.rint(np.rad2deg(marg.gyr_rads) * (10 if hires else 1)).astype(int)
    acc = np.rint(marg.acc_mps2 / GRAVITY_MPS2 * ACC_1G).astype(int)
    mag = np.rint(marg.mag_uT / MAG_SCALE).astype(int)
    baro = np.rint(marg.baro_m * 100).astype(int)
    t_us = np.rint(marg.t_s * 1e6).astype(int) + 123_456_789
    return t_us, gyr, acc, mag, baro


def write_blackbox_csv(path, marg, headers=HEADERS, units=None, hires=False):
    """A CSV laid out as blackbox_decode writes it (raw units unless ``units`` asks otherwise)."""
    units = units or {}
    t_us, gyr, acc, mag, baro = _raw(marg, hires)
    n = t_us.size
    cols = ["loopIteration", f"time ({units.get('time', 'us')})"] + [f"axis{k}[{i}]" for k in "PID" for i in range(3)]
    cols += [f"rcCommand[{i}]" for i in range(4)] + ["vbatLatest (V)", f"BaroAlt ({units.get('baro', 'cm')})"]
    cols += [f"magADC[{i}]" for i in range(3)]
    g_unit, a_unit = units.get("gyr"), units.get("acc")
    cols += [f"gyroADC[{i}]" + (f" ({g_unit})" if g_unit else "") for i in range(3)]
    cols += [f"accSmooth[{i}]" + (f" ({a_unit})" if a_unit else "") for i in range(3)]
    cols += [f"motor[{i}]" for i in range(4)] + ["flightModeFlags (flags)", "stateFlags (flags)",
                                                  "failsafePhase (flags)", "rxSignalReceived"]
    lines = [", ".join(cols)]
    for k in range(n):
        if units.get("time") == "s":
            tv = f"{t_us[k] / 1e6:.6f}"
        else:
            tv = f"{t_us[k]}"
        if g_unit == "deg/s":
            gv = [f"{marg.gyr_rads[k, i] * 180 / np.pi:.2f}" for i in range(3)]
        elif g_unit == "rad/s":
            gv = [f"{marg.gyr_rads[k, i]:.2f}" for i in range(3)]
        else:
            gv = [f"{gyr[k, i]:3d}" for i in range(3)]
        if a_unit == "g":
            av = [f"{marg.acc_mps2[k, i] / GRAVITY_MPS2:.2f}" for i in range(3)]
        elif a_unit == "m/s/s":
            av = [f"{marg.acc_mps2[k, i] / GRAVITY_MPS2 * 9.80665:.2f}" for i in range(3)]
        else:
            av = [f"{acc[k, i]:3d}" for i in range(3)]
        bv = f"{marg.baro_m[k]:.2f}" if units.get("baro") == "m" else f"{baro[k]}"
        row = [f"{k:4d}", tv] + [f"{v:3d}" for v in (k % 7, -3, 2, 10, 11, 12, 0, 1, -1)]
        row += [" 12", "-40", "  0", "1500", "16.4", bv] + [f"{mag[k, i]:3d}" for i in range(3)] + gv + av
        row += ["1200", "1210", "1190", "1205", "ANGLE_MODE", "ARMED|SMALL_ANGLE", "IDLE", "1"]
        lines.append(", ".join(row))
    path.write_text("\n".join(lines) + "\n")
    if headers is not None:
        rows = ["Field,Value"] + [f'{k},"{v}"' if "," in v else f"{k},{v}" for k, v in headers.items()]
        path.with_name(path.stem + ".headers.csv").write_text("\n".join(rows) + "\n")
    return path


# --- a tiny blackbox encoder (format spec: header lines, I/P frames, variable-byte fields) ---
def _uvb(v: int) -> bytes:
    v &= 0xFFFFFFFF
    out = bytearray()
    while v >= 0x80:
        out.append((v & 0x7F) | 0x80)
        v >>= 7
    out.append(v)
    return bytes(out)


def _svb(v: int) -> bytes:
    return _uvb(((v << 1) ^ (v >> 31)) & 0xFFFFFFFF)  # zig-zag


def encode_bbl(fields, rows, headers, i_interval=8, end=True) -> bytes:
    """One log: field 0 loopIteration (I: unsigned VB, P: increment), 1 time (P: straight line), rest signed."""
    n = len(fields)
    hdr = [f"H Product:{headers['Product']}", "H Data version:2", f"H I interval:{i_interval}", "H P interval:1/1"]
    hdr += [f"H {k}:{v}" for k, v in headers.items() if k not in ("Product", "Data version")]
    hdr += ["H Field I name:" + ",".join(fields), "H Field I signed:" + ",".join(["0", "0"] + ["1"] * (n - 2)),
            "H Field I predictor:" + ",".join(["0"] * n),
            "H Field I encoding:" + ",".join(["1", "1"] + ["0"] * (n - 2)),
            "H Field P predictor:" + ",".join(["6", "2"] + ["1"] * (n - 2)),
            "H Field P encoding:" + ",".join(["9", "0"] + ["0"] * (n - 2))]
    out = bytearray(("\n".join(hdr) + "\n").encode())
    prev = prev2 = None
    for k, r in enumerate(rows):
        if k % i_interval == 0:
            out += b"I" + _uvb(r[0]) + _uvb(r[1]) + b"".join(_svb(x) for x in r[2:])
            prev = prev2 = r
        else:
            out += b"P" + _svb(r[1] - (2 * prev[1] - prev2[1])) + b"".join(_svb(x - p) for x, p in zip(r[2:],
                                                                                                           prev[2:],
                                                                                                           strict=True))
            prev2, prev = prev, r
    if end:
        out += b"E\xffEnd of log\x00"
    return bytes(out)


BBL_FIELDS = ["loopIteration", "time", "axisP[0]", "gyroADC[0]", "gyroADC[1]", "gyroADC[2]", "accSmooth[0]",
              "accSmooth[1]", "accSmooth[2]", "magADC[0]", "magADC[1]", "magADC[2]", "BaroAlt", "motor[0]"]


def bbl_rows(marg):
    t_us, gyr, acc, mag, baro = _raw(marg)
    return [(k, int(t_us[k]), 5, *gyr[k], *acc[k], *mag[k], int(baro[k]), 1200) for k in range(t_us.size)]


@pytest.fixture(scope="module")
def marg():
    """8 s of known motion at 1 kHz (rest for 2 s, then rotating and translating)."""
    return marg_from_truth(truth(duration_s=8.0, rate_hz=1000.0, seed=3))


def _assert_matches(rec, marg, hires=False):
    # quantisation of the logged integers: 0.5 deg/s (0.05 with high resolution), 0.5 / acc_1G g, 0.5 count, 0.5 cm
    np.testing.assert_allclose(rec.t_s - rec.t_s[0], marg.t_s - marg.t_s[0], atol=1e-6)
    np.testing.assert_allclose(rec.gyr_rads, marg.gyr_rads, atol=np.deg2rad(0.5 / (10 if hires else 1)) + 1e-9)
    np.testing.assert_allclose(rec.acc_mps2, marg.acc_mps2, atol=0.5 / ACC_1G * GRAVITY_MPS2 + 1e-9)
    np.testing.assert_allclose(rec.mag_uT, marg.mag_uT, atol=0.5 * MAG_SCALE + 1e-9)
    np.testing.assert_allclose(rec.baro_m, marg.baro_m, atol=0.005 + 1e-9)


def test_csv_raw_units_with_headers_file(tmp_path, marg):
    p = write_blackbox_csv(tmp_path / "LOG00001.01.csv", marg)
    assert log_kind(p) == "betaflight-csv"
    rec = read_betaflight_csv(p)
    _assert_matches(rec, marg)
    assert rec.rate_hz == pytest.approx(1000.0, rel=1e-6)
    # level at rest: +acc_1G on the board z axis is +9.81 on our up axis
    assert rec.acc_mps2[:100, 2].mean() == pytest.approx(GRAVITY_MPS2, abs=0.01)
    assert [r.n for r in read_logs(p)] == [marg.n]


def test_csv_converted_units_agree_with_raw(tmp_path, marg):
    """Columns blackbox_decode already converted (--unit-rotation/acceleration/height/frame-time)."""
    raw = read_betaflight_csv(write_blackbox_csv(tmp_path / "raw.csv", marg))
    for units in ({"gyr": "deg/s", "acc": "g", "baro": "m", "time": "s"}, {"gyr": "rad/s", "acc": "m/s/s"}):
        # no headers needed once the columns carry units
        p = write_blackbox_csv(tmp_path / "conv.csv", marg, headers=None, units=units)
        rec = read_betaflight_csv(p, BetaflightConfig(), headers={})
        tol_g = 0.005 if units["gyr"] == "rad/s" else np.deg2rad(0.005)
        np.testing.assert_allclose(rec.gyr_rads, marg.gyr_rads, atol=tol_g + 1e-9)
        np.testing.assert_allclose(rec.acc_mps2, marg.acc_mps2, atol=0.006 * GRAVITY_MPS2)
        np.testing.assert_allclose(rec.baro_m, raw.baro_m, atol=0.006)


def test_high_resolution_gyro(tmp_path, marg):
    h = dict(HEADERS, blackbox_high_resolution="1")
    rec = read_betaflight_csv(write_blackbox_csv(tmp_path / "hr.csv", marg, headers=h, hires=True))
    _assert_matches(rec, marg, hires=True)


def test_scale_rules():
    # Betaflight: deg/s per count; Baseflight: rad/us per count (blackbox-tools parser.c)
    _, g, hr = _scales({"gyro_scale": "0x3f800000", "acc_1G": "4096"}, BetaflightConfig(), None, True, True)
    assert g == pytest.approx(np.pi / 180) and hr == 1.0
    _, g, _ = _scales({"gyro_scale": 1065353216, "acc_1G": 512}, BetaflightConfig(), None, True, True)
    assert g == pytest.approx(np.pi / 180)  # orangebox hands the hex header over as an int
    bits = int(np.float32(1e-6 * np.pi / 180 / 16.4).view(np.uint32))
    _, g, _ = _scales({"gyro_scale": hex(bits), "acc_1G": "512", "Firmware type": "Baseflight"},
                      BetaflightConfig(), None, True, True)
    assert g == pytest.approx(np.pi / 180 / 16.4, rel=1e-6)
    a, g, _ = _scales({}, BetaflightConfig(acc_1G=256, gyro_scale=2.0), None, True, True)
    assert a == 256 and g == pytest.approx(2 * np.pi / 180)


def test_headers_both_formats(tmp_path):
    p = tmp_path / "h.headers.csv"
    p.write_text('Field,Value\nacc_1G,2048\nmotorOutput,"158,2047"\n')
    assert read_headers(p) == {"acc_1G": "2048", "motorOutput": "158,2047"}
    q = tmp_path / "h.txt"
    q.write_bytes(b"H Product:Blackbox flight data recorder by Nicholas Sherlock\nH acc_1G:4096\nI\x01\x02")
    assert read_headers(q)["acc_1G"] == "4096"


def test_csv_errors_name_file_and_column(tmp_path, marg):
    p = write_blackbox_csv(tmp_path / "a.csv", marg, headers=None)
    with pytest.raises(DataError, match=r"a\.csv.*acc_1G"):
        read_betaflight_csv(p)
    good = write_blackbox_csv(tmp_path / "b.csv", marg).read_text().splitlines()
    bad = list(good)
    bad[50], bad[51] = bad[51], bad[50]  # time goes backwards
    (tmp_path / "c.csv").write_text("\n".join(bad) + "\n")
    (tmp_path / "c.headers.csv").write_text((tmp_path / "b.headers.csv").read_text())
    with pytest.raises(DataError, match=r"c\.csv: time: time is not strictly increasing"):
        read_betaflight_csv(tmp_path / "c.csv")
    cells = good[20].split(", ")
    cells[good[0].split(", ").index("accSmooth[1]")] = "nan"
    (tmp_path / "d.csv").write_text("\n".join(good[:20] + [", ".join(cells)] + good[21:]) + "\n")
    (tmp_path / "d.headers.csv").write_text((tmp_path / "b.headers.csv").read_text())
    with pytest.raises(DataError, match=r"d\.csv: accSmooth\[1\]: 1 NaN"):
        read_betaflight_csv(tmp_path / "d.csv")
    hdr = good[0].replace("accSmooth[0]", "accRaw[0]")
    (tmp_path / "e.csv").write_text("\n".join([hdr] + good[1:]) + "\n")
    with pytest.raises(DataError, match=r"e\.csv: missing column 'accSmooth\[0\]'"):
        read_betaflight_csv(tmp_path / "e.csv", headers=HEADERS)


def test_bbl_multi_log_and_truncated(tmp_path, marg):
    rows = bbl_rows(marg)
    second = marg_from_truth(truth(duration_s=3.0, rate_hz=1000.0, seed=9))
    blob = encode_bbl(BBL_FIELDS, rows, HEADERS) + encode_bbl(BBL_FIELDS, rows[:5], HEADERS)
    blob += encode_bbl(BBL_FIELDS, bbl_rows(second), HEADERS, end=False)  # power cut: no End of log
    p = tmp_path / "btfl_001.bbl"
    p.write_bytes(blob)
    assert log_kind(p) == "betaflight-bbl" and blackbox_log_count(p) == 3
    fracs = []
    recs = read_betaflight_bbl(p, on_progress=fracs.append)
    assert len(recs) == 2 and fracs[-1] == 1.0  # the 5-frame log is skipped
    _assert_matches(recs[0], marg)
    assert recs[0].source.endswith("#1") and recs[1].source.endswith("#3")
    # orangebox drops the last (unterminated) frame of a cut log; the rest decodes exactly
    assert recs[1].n == second.n - 1
    np.testing.assert_allclose(recs[1].gyr_rads, second.gyr_rads[:-1], atol=np.deg2rad(0.5) + 1e-9)
    with pytest.raises(DataError, match="fewer than 10|only 5 samples"):
        read_betaflight_bbl(p, index=2)


def test_bbl_bad_files(tmp_path, marg):
    p = tmp_path / "junk.bbl"
    p.write_bytes(np.random.default_rng(0).bytes(3000))
    with pytest.raises(DataError, match=r"junk\.bbl: not a blackbox log"):
        read_betaflight_bbl(p)
    hdr = dict(HEADERS)
    del hdr["acc_1G"]
    q = tmp_path / "noacc.bfl"
    q.write_bytes(encode_bbl(BBL_FIELDS, bbl_rows(marg)[:200], hdr))
    with pytest.raises(DataError, match=r"noacc\.bfl.*acc_1G"):
        read_betaflight_bbl(q)


def _betaflight_imu_port(gyr_dps, acc, mag, dt, q0, kp):
    """Transcription of Betaflight's imuMahonyAHRSupdate / imuComputeRotationMatrix (firmware frame)."""
    w, x, y, z = q0
    out = []
    for i in range(1, gyr_dps.shape[0]):
        r = quat_to_matrix([w, x, y, z])  # same formulas as imuComputeRotationMatrix
        gx, gy, gz = np.deg2rad(gyr_dps[i])
        mx, my, mz = mag[i] / np.linalg.norm(mag[i])
        hx = r[0, 0] * mx + r[0, 1] * my + r[0, 2] * mz
        hy = r[1, 0] * mx + r[1, 1] * my + r[1, 2] * mz
        ez_ef = -(hy * np.hypot(hx, hy))
        ex, ey, ez = r[2, 0] * ez_ef, r[2, 1] * ez_ef, r[2, 2] * ez_ef
        ax, ay, az = acc[i] / np.linalg.norm(acc[i])
        ex += ay * r[2, 2] - az * r[2, 1]
        ey += az * r[2, 0] - ax * r[2, 2]
        ez += ax * r[2, 1] - ay * r[2, 0]
        gx, gy, gz = (gx + kp * ex) * 0.5 * dt, (gy + kp * ey) * 0.5 * dt, (gz + kp * ez) * 0.5 * dt
        w, x, y, z = (w - x * gx - y * gy - z * gz, x + w * gx + y * gz - z * gy,
                      y + w * gy - x * gz + z * gx, z + w * gz + x * gy - y * gx)
        n = np.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / n, x / n, y / n, z / n
        out.append((w, x, y, z))
    return np.array(out)


def test_axes_agree_with_betaflight_imu(tmp_path):
    """Our identity axes + ENU Mahony reproduce the firmware's own attitude (NWU world) on the logged data.

    Betaflight's heading is -atan2(R10, R00) in NWU (clockwise from north); ours is the ENU
    yaw (counter-clockwise from east): heading = 90 deg - yaw. Roll and pitch agree directly.
    """
    m = marg_from_truth(truth(duration_s=3.0, rate_hz=1000.0, rest_s=0.5, seed=5))
    p = write_blackbox_csv(tmp_path / "imu.csv", m)
    rec = read_betaflight_csv(p)
    t_us, gyr, acc, mag, _ = _raw(m)
    q0 = initial_attitude(rec.acc_mps2[0], rec.mag_uT[0])
    q0_nwu = matrix_to_quat(NWU_TO_ENU.T @ quat_to_matrix(q0))
    n = 1500
    bf = _betaflight_imu_port(gyr[:n].astype(float), acc[:n].astype(float), mag[:n].astype(float), 1e-3, q0_nwu,
                              kp=0.25)
    cfg = RoughConfig(acc_lpf_hz=0.0, acc_gate=(0.0, 1e9))
    sub = type(rec)(t_s=rec.t_s[:n], acc_mps2=rec.acc_mps2[:n], gyr_rads=rec.gyr_rads[:n], mag_uT=rec.mag_uT[:n],
                    rate_hz=rec.rate_hz)
    ours = mahony_attitude(sub, cfg, q0=q0)[1:]
    bf_enu = matrix_to_quat(NWU_TO_ENU @ quat_to_matrix(bf))
    assert np.rad2deg(quat_angle(ours, bf_enu)).max() < 0.05
    r = quat_to_matrix(bf)
    heading = np.rad2deg(-np.arctan2(r[:, 1, 0], r[:, 0, 0]))
    yaw = np.rad2deg(quat_to_euler(ours)[:, 2])
    np.testing.assert_allclose(np.mod(heading + yaw - 90 + 180, 360) - 180, 0, atol=0.05)
    # the field the test used points north-and-down in ENU, as the Earth's does in Europe
    assert H_EARTH_UT[1] > 0 > H_EARTH_UT[2]


def test_cli_rough_on_multi_log_bbl(tmp_path, marg, capsys):
    from margnet.cli import main
    from margnet.io.trajectory import read_trajectories

    p = tmp_path / "flight.bbl"
    p.write_bytes(encode_bbl(BBL_FIELDS, bbl_rows(marg), HEADERS) + encode_bbl(BBL_FIELDS, bbl_rows(marg)[:3000],
                                                                             HEADERS))
    assert main(["rough", str(p), "--out", str(tmp_path / "t.h5")]) == 0
    trs = read_trajectories(tmp_path / "t.h5")
    assert [t.name for t in trs] == ["flight_01", "flight_02"]
    assert trs[0].meta["z_mode"] == "baro-complementary" and trs[0].meta["log_kind"] == "betaflight-bbl"
    assert trs[1].n == 3000 and "z: baro-complementary, mag: yes" in capsys.readouterr().out
