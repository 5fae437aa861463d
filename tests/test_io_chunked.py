"""The readers' block-by-block checks and conversions (margnet.io.chunked) give the whole-array answers.

The references below are the whole-array formulas the readers used before (``check_marg``'s time,
finite and unit checks, ``out_of_range``, ``gyro_mag_rotation_ratio``, the unit / axes conversion of
``read_generic``), written out plainly. With blocks of a few rows every check crosses many block
boundaries; verdicts (the DataError message, or success) and the arrays must match bit for bit.
"""

from __future__ import annotations

import csv

import h5py
import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from _real_synth import marg_from_truth, truth
from margnet.core.errors import DataError
from margnet.core.frames import GRAVITY_MPS2
from margnet.core.records import MargRecord
from margnet.io import chunked as ck
from margnet.io.generic import (
    ACC_MEDIAN_RANGE,
    GYRO_MAX_RADS,
    MAG_MEDIAN_RANGE,
    LogMapping,
    axes_matrix,
    check_marg,
    gyro_mag_rotation_ratio,
    read_generic,
    unit_factor,
)
from margnet.io.limits import PlausibilityLimits, enforce_limits, without_spikes

BLOCK = 64


@pytest.fixture
def small_blocks(monkeypatch):
    monkeypatch.setattr(ck, "CHUNK_ROWS", BLOCK)


@pytest.fixture(scope="module")
def marg():
    """5 s at 200 Hz (1000 rows: 16 blocks of 64) of known motion, baro included."""
    m = marg_from_truth(truth(duration_s=5.0, rate_hz=200.0, rest_s=0.5, ang_amp_deg=(40.0, 30.0, 120.0), seed=3))
    m.baro_m = np.linspace(100.0, 101.0, m.n)
    return m


def _copy(m: MargRecord, **changes) -> MargRecord:
    arrs = {k: None if getattr(m, k) is None else np.array(getattr(m, k), copy=True)
            for k in ("t_s", "acc_mps2", "gyr_rads", "mag_uT", "baro_m")}
    arrs.update(changes)
    return MargRecord(rate_hz=m.rate_hz, source=m.source, **arrs)


# --- whole-array references (the formulas before the block-by-block versions) ---------------------
def _ref_finite(name, a, path):
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.argwhere(bad)[0]
        comp = name.split(",")
        col = comp[int(idx[1])].strip() if a.ndim == 2 and len(comp) == a.shape[1] else name
        raise DataError(f"{col}: {int(bad.sum())} NaN/inf values (first at sample {int(idx[0])})", path)


def _ref_ratio(t_s, gyr_rads, mag_uT, lp_hz=2.0, min_rotation_rad=1.0):
    t = np.asarray(t_s, dtype=float)
    fs = 1.0 / float(np.median(np.diff(t)))
    m = np.asarray(mag_uT, dtype=float)
    if fs > 4 * lp_hz and m.shape[0] > 30:
        m = sosfiltfilt(butter(2, lp_hz, fs=fs, output="sos"), m, axis=0)
    u = m / np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-12)
    s_mag = float(np.sum(np.linalg.norm(np.diff(u, axis=0), axis=1)))
    if s_mag < min_rotation_rad:
        return None
    w = np.asarray(gyr_rads, dtype=float)
    if fs > 4 * lp_hz and w.shape[0] > 30:
        w = sosfiltfilt(butter(2, lp_hz, fs=fs, output="sos"), w, axis=0)
    s_gyr = float(np.sum(np.linalg.norm(np.cross(w[:-1], u[:-1]), axis=1) * np.diff(t)))
    return s_gyr / s_mag


def _ref_out_of_range(rec, limits):
    out = {}
    for ch, attr in (("acc", "acc_mps2"), ("gyr", "gyr_rads"), ("mag", "mag_uT"), ("baro", "baro_m")):
        a = getattr(rec, attr)
        if a is None:
            continue
        bad = (a < limits.baro_min_m) | (a > limits.baro_max_m) if ch == "baro" else np.abs(a) > getattr(limits, attr)
        if bad.any():
            out[ch] = bad
    return out


def _ref_check_units(rec, path, nm):
    acc_med = float(np.median(np.linalg.norm(rec.acc_mps2, axis=1)))
    if not ACC_MEDIAN_RANGE[0] <= acc_med <= ACC_MEDIAN_RANGE[1]:
        hint = ""
        if ACC_MEDIAN_RANGE[0] <= acc_med * GRAVITY_MPS2 <= ACC_MEDIAN_RANGE[1]:
            hint = "; the values look like g given as m/s^2"
        raise DataError(f"{nm['acc']}: median |acc| = {acc_med:.4g} m/s^2 after unit conversion, "
                        f"expected about {GRAVITY_MPS2}{hint}", path)
    w = np.linalg.norm(rec.gyr_rads, axis=1)
    w_hi = float(np.quantile(w, 0.999))
    if w_hi > GYRO_MAX_RADS:
        hint = "; the values look like deg/s given as rad/s" if w_hi * np.pi / 180 <= GYRO_MAX_RADS else ""
        raise DataError(f"{nm['gyr']}: |gyro| reaches {w_hi:.4g} rad/s, beyond a 2000 deg/s gyro{hint}", path)
    m_med = float(np.median(np.linalg.norm(rec.mag_uT, axis=1)))
    if not MAG_MEDIAN_RANGE[0] <= m_med <= MAG_MEDIAN_RANGE[1]:
        hint = ""
        for unit, f in (("gauss", 100.0), ("nT", 1e-3), ("mG", 0.1)):
            if MAG_MEDIAN_RANGE[0] <= m_med * f <= MAG_MEDIAN_RANGE[1]:
                hint = f"; the values look like {unit} given as uT"
                break
        raise DataError(f"{nm['mag']}: median |mag| = {m_med:.4g} uT after unit conversion, "
                        f"expected 25-65 uT (Earth field){hint}", path)
    ratio = _ref_ratio(rec.t_s, rec.gyr_rads, rec.mag_uT)
    if ratio is not None and not (1 / 6 <= ratio <= 6):
        hint = "deg/s given as rad/s" if ratio > 6 else "rad/s given as deg/s"
        raise DataError(f"{nm['gyr']}: the gyro integrates to {ratio:.3g}x the rotation the magnetometer "
                        f"shows; looks like {hint}", path)
    if rec.baro_m is not None and float(np.ptp(rec.baro_m)) > 2000.0:
        raise DataError(f"{nm['baro']}: barometric altitude spans", path)


def _ref_check_marg(rec, path=None, names=None, max_gap_factor=20.0, limits=None):
    """check_marg as it was (whole arrays)."""
    nm = {k: (names or {}).get(k, k) for k in ("time", "acc", "gyr", "mag", "baro")}
    t = np.asarray(rec.t_s, dtype=float)
    _ref_finite(nm["time"], t, path)
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0])
        raise DataError(f"{nm['time']}: time is not strictly increasing at sample {i + 1} "
                        f"({t[i]:.6g} -> {t[i + 1]:.6g} s, {bad.size} such steps)", path)
    med = float(np.median(dt))
    gaps = np.flatnonzero(dt > max_gap_factor * med)
    if gaps.size:
        i = int(gaps[0])
        raise DataError(f"{nm['time']}: gap of {dt[i]:.4g} s at t = {t[i] - t[0]:.4g} s "
                        f"({dt[i] / med:.0f}x the median step {med:.3g} s; {gaps.size} gaps)", path)
    for key, arr in (("acc", rec.acc_mps2), ("gyr", rec.gyr_rads), ("mag", rec.mag_uT), ("baro", rec.baro_m)):
        if arr is not None:
            _ref_finite(nm[key], np.asarray(arr, dtype=float), path)
    lim = limits or PlausibilityLimits()
    bad = _ref_out_of_range(rec, lim)
    _ref_check_units(without_spikes(rec, bad), path, nm)
    rec.meta["plausibility"] = enforce_limits(rec, bad, lim, path, nm)
    return rec


def _verdict(fn):
    try:
        return fn()
    except DataError as e:
        return f"DataError: {e}"


# --- the helpers ------------------------------------------------------------------------------
@pytest.mark.parametrize("rows", [1, 7, 64, 10**6])
def test_helpers_match_whole_array_formulas(rows):
    rng = np.random.default_rng(0)
    a = rng.normal(size=(1001, 3)) * 50.0
    a[::97] = -0.0
    a[500, 2] = 400.0
    np.testing.assert_array_equal(ck.row_norms(a, rows), np.linalg.norm(a, axis=1))
    assert ck.any_abs_above(a, 313.0, rows) and not ck.any_abs_above(a, 401.0, rows)
    assert ck.any_outside(a[:, 0], -1e3, 100.0, rows) and not ck.any_outside(a[:, 0], -1e3, 1e3, rows)
    b = a.copy()
    b[999, 1] = np.inf
    assert ck.all_finite(a, rows) and not ck.all_finite(b, rows)
    for C in (np.eye(3), axes_matrix(["x", "-y", "-z"]), axes_matrix(["-z", "x", "-y"])):
        whole = ((a * 0.25) * 9.80665) @ C.T
        got = ck.scaled_rotated(a, 0.25, 9.80665, C, rows=rows)
        assert got.tobytes() == whole.tobytes()  # bit for bit, signs of zeros included
        same = a.copy()
        assert ck.scaled_rotated(same, 0.25, 9.80665, C, out=same, rows=rows) is same
        assert same.tobytes() == whole.tobytes()
    t = np.cumsum(rng.uniform(0.9, 1.1, 1001)) * 1e-3
    assert ck.scaled(t * 1e3, 1e-3, rows=rows).tobytes() == ((t * 1e3) * 1e-3).tobytes()
    assert ck.median_step(t) == float(np.median(np.diff(t)))
    t2 = t.copy()
    t2[[64, 128, 640]] = t2[[63, 127, 639]]  # zero steps at block boundaries
    dt = np.diff(t2)
    assert ck.first_not_increasing(t2, rows) == (int(np.flatnonzero(dt <= 0)[0]), int((dt <= 0).sum()))
    assert ck.first_not_increasing(t, rows) == (-1, 0)
    t3 = t.copy()
    t3[128:] += 1.0
    t3[700:] += 2.0
    dt = np.diff(t3)
    assert ck.first_above(t3, 0.02, rows) == (127, 2) and np.flatnonzero(dt > 0.02).tolist() == [127, 699]


@pytest.mark.parametrize("rows", [1, 7, 64, 10**6])
def test_sosfiltfilt_in_blocks_is_scipys(rows):
    x = np.cumsum(np.random.default_rng(1).normal(size=(3000, 3)), axis=0)
    for sos in (butter(2, 2.0, fs=200.0, output="sos"), butter(6, 0.1, output="sos")):
        whole = sosfiltfilt(sos, x, axis=0)
        for j in range(3):
            assert ck.sosfiltfilt_1d(sos, x[:, j], rows).tobytes() == np.ascontiguousarray(whole[:, j]).tobytes()
    with pytest.raises(ValueError, match="must be greater than padlen"):
        ck.sosfiltfilt_1d(butter(2, 0.1, output="sos"), x[:9, 0], rows)


@pytest.mark.parametrize("case", ["consistent", "deg_as_rad", "still", "short"])
def test_rotation_ratio_is_the_whole_array_one(marg, small_blocks, case):
    gyr, mag, t = marg.gyr_rads, marg.mag_uT, marg.t_s
    if case == "deg_as_rad":
        gyr = np.rad2deg(gyr)
    elif case == "still":
        mag = np.broadcast_to(mag[0], mag.shape).copy()
    elif case == "short":
        t, gyr, mag = t[:25], gyr[:25], mag[:25]
    ref = _ref_ratio(t, gyr, mag)
    got = gyro_mag_rotation_ratio(t, gyr, mag)
    assert (got is None) == (ref is None) and (got is None or got == ref)
    if case == "consistent":
        assert 0.5 < got < 2.0


# --- check_marg: good and bad records, verdicts and arrays ------------------------------------------
def _bad_cases(m: MargRecord):
    n = m.n
    t = m.t_s
    cases = {"good": _copy(m)}
    acc = m.acc_mps2.copy()
    acc[15 * BLOCK + 20, 1] = np.nan  # the middle of a late block
    cases["nan_late_block"] = _copy(m, acc_mps2=acc)
    mag = m.mag_uT.copy()
    mag[n - 1, 2] = np.inf
    cases["inf_last_row"] = _copy(m, mag_uT=mag)
    tg = t.copy()
    tg[2 * BLOCK:] += 0.5  # a gap from the last row of one block to the first of the next
    tg[9 * BLOCK + 3:] += 0.7
    cases["gap_across_boundary"] = _copy(m, t_s=tg)
    tn = t.copy()
    tn[3 * BLOCK] = tn[3 * BLOCK - 1] - 1e-4  # backwards at a block boundary
    tn[11 * BLOCK] = tn[11 * BLOCK - 1]
    cases["backwards_at_boundary"] = _copy(m, t_s=tn)
    tt = t.copy()
    tt[5 * BLOCK + 1] = np.nan
    cases["nan_time"] = _copy(m, t_s=tt)
    sp = m.acc_mps2.copy()
    sp[4 * BLOCK - 1: 4 * BLOCK + 1, 0] = 1e30  # a 2-sample spike across a boundary
    sp[13 * BLOCK, 2] = -1e6
    cases["spikes"] = _copy(m, acc_mps2=sp)
    bb = m.baro_m.copy()
    bb[7 * BLOCK] = 5e4
    cases["baro_spike"] = _copy(m, baro_m=bb)
    cases["gyro_in_deg"] = _copy(m, gyr_rads=np.rad2deg(m.gyr_rads) * 3.0)
    cases["gyro_ratio"] = _copy(m, gyr_rads=m.gyr_rads * 8.0)  # under 2000 deg/s, 8x the magnetometer
    cases["acc_in_g"] = _copy(m, acc_mps2=m.acc_mps2 / 9.80665)
    cases["mag_in_gauss"] = _copy(m, mag_uT=m.mag_uT / 100.0)
    return cases


@pytest.mark.parametrize("spikes", ["error", "mask"])
def test_check_marg_verdicts_and_arrays_match_whole_array(marg, small_blocks, spikes):
    names = {"time": "ts", "acc": "ax,ay,az", "gyr": "gyr", "mag": "mx,my,mz", "baro": "baro"}
    lim = PlausibilityLimits(spikes=spikes)
    for case, rec in _bad_cases(marg).items():
        ref_rec = _copy(rec)
        ref = _verdict(lambda r=ref_rec: _ref_check_marg(r, "log.h5", names, limits=lim))
        got = _verdict(lambda r=rec: check_marg(r, "log.h5", names, limits=lim))
        if isinstance(ref, str):
            assert got == ref, case
            continue
        assert not isinstance(got, str), (case, got)
        assert got is rec and got.meta["plausibility"] == ref_rec.meta["plausibility"], case
        for k in ("t_s", "acc_mps2", "gyr_rads", "mag_uT", "baro_m"):
            assert getattr(got, k).tobytes() == getattr(ref_rec, k).tobytes(), (case, k)


# --- read_generic: the converted arrays ------------------------------------------------------------
def _raw_log(marg):
    """The record in file units (ms, g, deg/s, raw mag counts, FRD axes), -0.0 entries included."""
    rng = np.random.default_rng(5)
    frd = np.diag([1.0, -1.0, -1.0])
    acc = (marg.acc_mps2 @ frd) / 9.80665
    gyr = np.rad2deg(marg.gyr_rads @ frd)
    mag = np.round((marg.mag_uT @ frd) / 0.15)
    for a in (acc, gyr, mag):
        a[rng.integers(0, marg.n, 40), rng.integers(0, 3, 40)] = -0.0
    return np.round(marg.t_s * 1e3, 6), acc, gyr, mag, marg.baro_m * 100.0


_MAPPING = {"axes": ["x", "-y", "-z"], "time": {"unit": "ms"}, "acc": {"unit": "g"}, "gyr": {"unit": "deg/s"},
            "mag": {"unit": "uT", "scale": 0.15}, "baro": {"unit": "cm"}}


def _ref_arrays(raw):
    t, acc, gyr, mag, baro = raw
    C = axes_matrix(["x", "-y", "-z"])
    return {"t_s": t * unit_factor("time", "ms"), "acc_mps2": ((acc * 1.0) * unit_factor("acc", "g")) @ C.T,
            "gyr_rads": ((gyr * 1.0) * unit_factor("gyr", "deg/s")) @ C.T, "mag_uT": ((mag * 0.15) * 1.0) @ C.T,
            "baro_m": (baro * 1.0) * 1e-2}


@pytest.mark.parametrize("dtype", ["f8", "f4", "components", "csv"])
def test_read_generic_arrays_are_the_whole_array_conversion(marg, tmp_path, small_blocks, dtype):
    from margnet.core.config import from_dict

    raw = list(_raw_log(marg))
    if dtype == "f4":
        raw = [raw[0]] + [a.astype(np.float32).astype(float) for a in raw[1:]]
    mapping = from_dict(LogMapping, dict(_MAPPING), "mapping")
    if dtype == "csv":
        path = tmp_path / "log.csv"
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["ts", "acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z", "mag_x", "mag_y", "mag_z", "baro"])
            for row in zip(raw[0], raw[1], raw[2], raw[3], raw[4], strict=True):
                w.writerow([repr(float(row[0])), *map(repr, row[1].tolist()), *map(repr, row[2].tolist()),
                            *map(repr, row[3].tolist()), repr(float(row[4]))])
    else:
        path = tmp_path / "log.h5"
        with h5py.File(path, "w") as f:
            f["ts"] = raw[0]
            for k, a in zip(("acc", "gyr", "mag"), raw[1:4], strict=True):
                if dtype == "components":
                    for j, c in enumerate("xyz"):
                        f[f"{k}_{c}"] = a[:, j]
                else:
                    f[k] = a.astype(np.float32) if dtype == "f4" else a
            f["baro"] = raw[4]
        if dtype == "components":
            for k in ("acc", "gyr", "mag"):
                mapping_k = getattr(mapping, k)
                mapping_k.columns = [f"{k}_{c}" for c in "xyz"]
    rec = read_generic(path, mapping, required=("acc", "gyr", "mag", "baro"))
    ref = _ref_arrays(raw)
    for k, a in ref.items():
        got = getattr(rec, k)
        assert got.dtype == np.float64 and got.flags.c_contiguous, k
        assert got.tobytes() == a.tobytes(), k
    assert rec.rate_hz == 1.0 / float(np.median(np.diff(ref["t_s"])))


def test_read_generic_nan_in_a_late_block_names_the_column(marg, tmp_path, small_blocks):
    raw = list(_raw_log(marg))
    raw[2] = raw[2].copy()
    raw[2][14 * BLOCK + 30, 2] = np.nan
    raw[2][15 * BLOCK + 1, 0] = np.nan
    path = tmp_path / "log.h5"
    with h5py.File(path, "w") as f:
        f["ts"] = raw[0]
        for k, a in zip(("acc", "gyr", "mag"), raw[1:4], strict=True):
            f[k] = a
    from margnet.core.config import from_dict

    m = from_dict(LogMapping, {k: v for k, v in _MAPPING.items() if k != "baro"}, "mapping")
    with pytest.raises(DataError, match=r"gyr: 2 NaN/inf values \(first at sample 926\)"):
        read_generic(path, m)
