"""Per-sample plausibility limits on every reader (issue 15, point 2) and the smaller points of point 6.

Real files from ../shared/data (Betaflight ``LOG00037.BFL``, BROAD trials) and generated bad copies:
a spike row, a NaN, a whole column in a wrong unit; spike masking (``spikes="mask"``,
``--mask-spikes``) counted in the record and in each command's JSON.
"""

from __future__ import annotations

import json
import re

import h5py
import numpy as np
import pytest
import scipy.io as sio

from _real_synth import marg_from_truth, truth
from conftest import SHARED
from margnet.cli import main
from margnet.core.errors import ConfigError, DataError
from margnet.io.broad import read_broad
from margnet.io.generic import LogMapping, read_generic
from margnet.io.limits import PlausibilityLimits, interpolate_masked
from margnet.io.logs import load_mapping, read_log, read_logs
from test_estimate import models, write_log  # noqa: F401  (module fixture: two tiny models)
from test_io_betaflight import BBL_FIELDS, HEADERS, bbl_rows, encode_bbl, write_blackbox_csv

BETAFLIGHT = SHARED / "data" / "betaflight"
HEAD = "ts,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,mag_x,mag_y,mag_z"


@pytest.fixture(scope="module")
def marg():
    """20 s at 200 Hz of known motion with a magnetometer (field direction turns: ratio check active)."""
    return marg_from_truth(truth(duration_s=20.0, rate_hz=200.0, seed=11))


def _csv(path, marg, acc=None, gyr=None, head=HEAD):
    a = marg.acc_mps2 if acc is None else acc
    g = marg.gyr_rads if gyr is None else gyr
    np.savetxt(path, np.column_stack([marg.t_s, a, g, marg.mag_uT]), delimiter=",", header=head, comments="",
               fmt="%.10g")
    return path


def _one_line(e) -> str:
    s = str(e.value)
    assert "\n" not in s
    return s


# --- generic reader -------------------------------------------------------------------------------------------


def test_acc_spike_rows_give_the_range_message(tmp_path, marg):
    """The issue's case: ten accelerometer rows of 1e30 m/s^2 passed the median checks."""
    acc = marg.acc_mps2.copy()
    acc[1234:1244, 0] = 1e30
    p = _csv(tmp_path / "flight.csv", marg, acc=acc)
    with pytest.raises(DataError) as e:
        read_log(p)
    msg = _one_line(e)
    assert msg.startswith(f"{p}: acc_x = 1e+30 m/s^2 at sample 1234 (t = 6.17 s) is outside the plausible range "
                          "±313.8 m/s^2 (2 x a 16 g sensor's full scale; set [limits] acc_mps2 to change); "
                          "10 out-of-range samples in all"), msg
    # ten in a row are not isolated spikes: masking refuses them, naming the knob
    with pytest.raises(DataError, match=r"acc_x: 10 consecutive samples from sample 1234 .* max_spike_run"):
        read_log(p, spikes="mask")


def test_lone_gyro_spike_is_not_reported_as_a_unit_error(tmp_path, marg):
    """A single 1e30 gyro sample used to read as "deg/s given as rad/s" (percentile and gyro/mag ratio)."""
    g = marg.gyr_rads.copy()
    g[777, 2] = -1e30
    p = _csv(tmp_path / "spike.csv", marg, gyr=g)
    with pytest.raises(DataError) as e:
        read_log(p)
    msg = _one_line(e)
    assert "gyr_z = -1e+30 rad/s at sample 777" in msg and "±104.7 rad/s" in msg and "deg/s" in msg
    assert "given as" not in msg
    rec = read_log(p, spikes="mask")
    assert rec.meta["plausibility"]["masked"] == {"acc": 0, "gyr": 1, "mag": 0}
    assert rec.meta["plausibility"]["first_masked"] == {"gyr": [777]}
    # linear interpolation between the neighbours, the other components untouched
    assert rec.gyr_rads[777, 2] == pytest.approx(0.5 * (g[776, 2] + g[778, 2]))
    np.testing.assert_allclose(rec.gyr_rads[:, :2], g[:, :2], rtol=1e-9, atol=1e-12)


def test_whole_column_in_deg_s_keeps_the_unit_message(tmp_path, marg):
    """A log in deg/s declared rad/s exceeds the limits on many samples: the unit message wins, with a spike too."""
    g = np.rad2deg(marg.gyr_rads)
    g[50, 0] = 1e30
    p = _csv(tmp_path / "degs.csv", marg, gyr=g)
    for spikes in ("error", "mask"):
        with pytest.raises(DataError, match=r"degs\.csv: gyr_x,gyr_y,gyr_z: .*deg/s given as rad/s"):
            read_log(p, spikes=spikes)


def test_nan_stays_an_error_in_both_modes(tmp_path, marg):
    lines = _csv(tmp_path / "g.csv", marg).read_text().splitlines()
    cells = lines[8].split(",")
    cells[2] = "nan"
    (tmp_path / "nan.csv").write_text("\n".join(lines[:8] + [",".join(cells)] + lines[9:]) + "\n")
    for spikes in ("error", "mask"):
        with pytest.raises(DataError, match=r"nan\.csv: acc_y: 1 NaN/inf values \(first at sample 7\)"):
            read_log(tmp_path / "nan.csv", spikes=spikes)


def test_mask_counts_and_refuses_too_many(tmp_path, marg):
    acc = marg.acc_mps2.copy()
    rows = [10, 500, 501, 2222, 3999]
    acc[rows, 2] = 5e3
    p = _csv(tmp_path / "few.csv", marg, acc=acc)
    rec = read_log(p, spikes="mask")
    assert rec.meta["plausibility"]["masked_total"] == 5 and rec.meta["plausibility"]["first_masked"]["acc"] == rows
    assert np.abs(rec.acc_mps2).max() < 50
    # more than 1 % of the samples is not spikes
    acc[::50, 1] = -1e6
    p = _csv(tmp_path / "many.csv", marg, acc=acc)
    with pytest.raises(DataError, match=r"acc_y: 84 of 4000 samples \(2\.1 %\) .* max_spike_fraction"):
        read_log(p, spikes="mask")
    # inf limit disables a channel's check; a bad spike mode is a config error
    assert read_log(p, limits=PlausibilityLimits(acc_mps2=float("inf"))).n == marg.n
    with pytest.raises(ConfigError, match="spikes must be 'error' or 'mask'"):
        read_log(p, spikes="drop")


def test_message_names_the_files_column_through_the_axes(tmp_path, marg):
    """With axes = ["-y", "x", "z"] FLU x is the file's -ay: the message names ay and its logged value."""
    C = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    raw = marg.acc_mps2 @ C  # sensor = C^T FLU
    raw[300, 1] = 900.0
    p = _csv(tmp_path / "rot.csv", marg, acc=raw, head=HEAD.replace("acc_x,acc_y,acc_z", "ax,ay,az"))
    m = LogMapping(axes=["-y", "x", "z"])
    m.acc.columns = ["ax", "ay", "az"]
    with pytest.raises(DataError, match=r"rot\.csv: ay = 900 m/s\^2 at sample 300 "):
        read_generic(p, m)


def test_limits_from_the_mapping_file(tmp_path, marg):
    p = _csv(tmp_path / "log.csv", marg)
    mp = tmp_path / "m.toml"
    mp.write_text("[limits]\nacc_mps2 = 12.0\n")
    big = int(np.flatnonzero(np.abs(marg.acc_mps2).max(axis=1) > 12.0)[0])
    with pytest.raises(DataError, match=rf"log\.csv: acc_. = .* at sample {big} .*±12 m/s\^2 \(set \[limits\] acc_"):
        read_log(p, mp)
    mp.write_text('[limits]\nacc_mps2 = 12.0\nspikes = "mask"\nmax_spike_fraction = 0.5\nmax_spike_run = 1000\n')
    assert read_log(p, mp).meta["plausibility"]["masked"]["acc"] > 0
    for text, msg in (("[limits]\nacc = 1.0\n", r"m\.toml: mapping\.limits: unknown key 'acc'"),
                      ("[limits]\ngyr_rads = -1.0\n", r"m\.toml: mapping\.limits.*gyr_rads must be positive"),
                      ('[limits]\nspikes = "drop"\n', r"m\.toml: mapping\.limits\.spikes: 'drop' is not one of")):
        mp.write_text(text)
        with pytest.raises(ConfigError, match=msg):
            load_mapping(mp)


def test_axes_error_names_the_mapping_file(tmp_path):
    mp = tmp_path / "map.toml"
    for text, where in (('axes = ["x", "y", "-z"]\n', "axes"), ('[gyr]\naxes = ["x", "q", "z"]\n', "gyr.axes"),
                        ('[betaflight]\naxes = ["y", "x", "z"]\n', "betaflight.axes")):
        mp.write_text(text)
        with pytest.raises(ConfigError, match=rf"^{re.escape(str(mp))}: {re.escape(where)}: "):
            load_mapping(mp)


def test_baro_range(tmp_path, marg):
    p = tmp_path / "b.h5"
    with h5py.File(p, "w") as f:
        f["ts"], f["acc"], f["gyr"] = marg.t_s, marg.acc_mps2, marg.gyr_rads
        baro = np.linspace(0.0, 3.0, marg.n)
        baro[99] = 2e5
        f["baro"] = baro
    with pytest.raises(DataError, match=r"b\.h5: baro = 2e\+05 m at sample 99 .*-1000\.\.12000 m"):
        read_log(p)
    assert read_log(p, spikes="mask").baro_m[99] == pytest.approx(baro[98:101:2].mean())


def test_interpolate_masked_ends_and_all_bad():
    t = np.arange(5.0)
    a = np.array([9.0, 1.0, 2.0, 3.0, 9.0])
    np.testing.assert_array_equal(interpolate_masked(t, a, a > 5), [1.0, 1.0, 2.0, 3.0, 3.0])
    np.testing.assert_array_equal(interpolate_masked(t, a, a > 0), a)


# --- Betaflight -----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fast():
    """4 s at 1 kHz for the blackbox encoders."""
    return marg_from_truth(truth(duration_s=4.0, rate_hz=1000.0, seed=3))


def test_real_betaflight_log(tmp_path):
    """LOG00037.BFL (Betaflight 4.2, a real flight) passes the default limits; a tight one names accSmooth[i]."""
    p = BETAFLIGHT / "LOG00037.BFL"
    if not p.is_file():
        pytest.skip("../shared/data/betaflight is absent")
    rec = read_log(p)
    assert rec.meta["plausibility"]["masked_total"] == 0 and np.abs(rec.acc_mps2).max() < 40
    with pytest.raises(DataError) as e:
        read_log(p, limits=PlausibilityLimits(acc_mps2=30.0))
    assert re.match(rf"{re.escape(str(p))}: accSmooth\[\d\] = -?\d+\.?\d* m/s\^2 at sample \d+ \(t = [\d.]+ s\) is "
                    r"outside the plausible range ±30 m/s\^2 \(set \[limits\] acc_mps2 to change\)", _one_line(e))


def test_bbl_and_csv_bad_copies(tmp_path, fast):
    rows = bbl_rows(fast)
    k = BBL_FIELDS.index("gyroADC[1]")
    spiked = [r if i != 1500 else (*r[:k], 2_000_000_000, *r[k + 1:]) for i, r in enumerate(rows)]
    p = tmp_path / "spike.bbl"
    p.write_bytes(encode_bbl(BBL_FIELDS, spiked, HEADERS))
    with pytest.raises(DataError, match=r"spike\.bbl: gyroADC\[1\] = 3\.491e\+07 rad/s at sample 1500 "):
        read_logs(p)
    rec = read_logs(p, spikes="mask")[0]
    assert rec.meta["plausibility"]["masked"]["gyr"] == 1 and np.abs(rec.gyr_rads).max() < 20
    # the decoded-CSV layout: one accSmooth cell of 1e9 counts
    good = write_blackbox_csv(tmp_path / "g.csv", fast).read_text().splitlines()
    cells = good[801].split(", ")
    cells[good[0].split(", ").index("accSmooth[2]")] = "1000000000"
    (tmp_path / "c.csv").write_text("\n".join(good[:801] + [", ".join(cells)] + good[802:]) + "\n")
    (tmp_path / "c.headers.csv").write_text((tmp_path / "g.headers.csv").read_text())
    with pytest.raises(DataError, match=r"c\.csv: accSmooth\[2\] = 4\.79e\+06 m/s\^2 at sample 800 "):
        read_log(tmp_path / "c.csv")
    assert read_log(tmp_path / "c.csv", spikes="mask").meta["plausibility"]["masked"]["acc"] == 1


# --- BROAD ----------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def broad_trial(broad_dir):
    """The first 20 s of a real BROAD trial (10, slow translation) as a dict of arrays."""
    d = sio.loadmat(broad_dir / "10_undisturbed_slow_translation_A.mat", squeeze_me=True)
    n = 5714
    out = {k: (np.asarray(d[k])[:n] if k.startswith(("imu_", "opt_")) or k == "movement" else d[k])
           for k in ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "opt_pos", "movement", "sampling_rate")}
    return out


def test_broad_real_and_bad_copies(tmp_path, broad_trial):
    sio.savemat(tmp_path / "ok.mat", broad_trial)
    assert read_broad(tmp_path / "ok.mat").marg.meta["plausibility"]["masked_total"] == 0
    d = {k: np.copy(v) for k, v in broad_trial.items()}
    d["imu_gyr"][2000, 1] = 1e30
    sio.savemat(tmp_path / "spike.mat", d)
    with pytest.raises(DataError, match=r"spike\.mat: imu_gyr\[:, 1\] = 1e\+30 rad/s at sample 2000 \(t = 7 s\)"):
        read_broad(tmp_path / "spike.mat")
    assert read_broad(tmp_path / "spike.mat", spikes="mask").marg.meta["plausibility"]["masked"]["gyr"] == 1
    d["imu_gyr"][2000, 1] = np.nan
    sio.savemat(tmp_path / "nan.mat", d)
    with pytest.raises(DataError, match=r"nan\.mat: 'imu_gyr' holds 1 non-finite samples \(first at 2000\)"):
        read_broad(tmp_path / "nan.mat", spikes="mask")


def test_broad_rotation_trial_in_deg_s(tmp_path, broad_dir):
    """A whole gyro column in deg/s (a real rotation trial): the unit message, not the range one."""
    d = sio.loadmat(broad_dir / "01_undisturbed_slow_rotation_A.mat", squeeze_me=True)
    d = {k: (np.asarray(d[k])[:11428] if k.startswith(("imu_", "opt_")) or k == "movement" else d[k])
         for k in ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "opt_pos", "movement", "sampling_rate")}
    d["imu_gyr"] = np.rad2deg(d["imu_gyr"])
    sio.savemat(tmp_path / "degs.mat", d)
    with pytest.raises(DataError, match=r"degs\.mat: imu_gyr: .*deg/s given as rad/s"):
        read_broad(tmp_path / "degs.mat")


# --- commands: exit 2 by default, --mask-spikes counted in the JSON -----------------------------------------


def test_cli_rough_and_filters_run(tmp_path, marg, capsys):
    g = marg.gyr_rads.copy()
    g[[400, 1800], 0] = 1e30
    p = _csv(tmp_path / "log.csv", marg, gyr=g)
    for cmd in (["rough", str(p), "--out", str(tmp_path / "t.h5")],
                ["filters", "run", "--log", str(p), "--out", str(tmp_path / "q.h5")]):
        assert main(cmd) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"error: {p}: gyr_x = 1e+30 rad/s at sample 400") and "\n" not in err
    assert main(["rough", str(p), "--out", str(tmp_path / "t.h5"), "--mask-spikes",
                 "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr()
    assert "spikes masked: 2" in out.out and "masked 2 out-of-range samples (gyr 2)" in " ".join(out.err.split())
    s = json.loads((tmp_path / "r.json").read_text())["trajectories"][0]
    assert s["spikes"] == "mask" and s["spikes_masked"] == 2
    assert s["plausibility"]["first_masked"] == {"gyr": [400, 1800]}
    assert main(["filters", "run", "--log", str(p), "--out", str(tmp_path / "q.h5"), "--mask-spikes",
                 "--json", str(tmp_path / "f.json")]) == 0
    assert json.loads((tmp_path / "f.json").read_text())["spikes_masked"] == 2
    capsys.readouterr()


def test_cli_estimate_mask_spikes(models, tmp_path, capsys):  # noqa: F811
    sc = models["scn"][0]
    m = sc.marg
    acc = m.acc_mps2.copy()
    acc[1000, 1] = 1e30
    log = write_log(tmp_path / "log.h5", type(m)(t_s=m.t_s, acc_mps2=acc, gyr_rads=m.gyr_rads, mag_uT=m.mag_uT,
                                                 rate_hz=m.rate_hz))
    args = ["estimate", str(log), "--model", str(models["mag"]), "--no-plot"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {log}: acc[:, 1] = 1e+30 m/s^2 at sample 1000") and "\n" not in err
    assert main([*args, "--out", str(tmp_path / "b"), "--mask-spikes", "--json", str(tmp_path / "e.json")]) == 0
    assert "masked 1 out-of-range sample (acc 1)" in " ".join(capsys.readouterr().err.split())
    assert json.loads((tmp_path / "e.json").read_text())["plausibility"]["masked"] == {"acc": 1, "gyr": 0, "mag": 0}


# --- smaller points (issue 15, point 6) -----------------------------------------------------------------------


def test_rate_7_is_refused_with_the_rates(tmp_path):
    from margnet.dataset import DatasetConfig
    from margnet.features.compute import rate_as_printed, resampler

    with pytest.raises(ConfigError, match=r"^rate 7 Hz: 1000 Hz / 143 = 6\.99301 Hz, not 7 Hz; the nearest rates "
                                          r"1000 Hz divides into are 7\.04225, 6\.99301, 6\.94444 Hz"):
        DatasetConfig(rate_hz=7.0).factor(1000.0)
    assert DatasetConfig(rate_hz=6.99301).factor(1000.0) == 143  # as printed
    assert [DatasetConfig(rate_hz=r).factor(1000.0) for r in (166.67, 83.3, 100, 31.25)] == [6, 12, 10, 32]
    assert not rate_as_printed(1000 / 143, 7.0) and rate_as_printed(1000 / 6, 166.67)
    # a record (real log) at 1 kHz gets exactly 7 Hz by polyphase resampling instead
    rs = resampler(1000.0, DatasetConfig(rate_hz=7.0))
    assert (rs.factor, rs.up, rs.down, rs.rate_hz) == (None, 7, 1000, 7.0)
    # a measured rate a hair off still decimates (0.1 %), as before
    assert resampler(999.5, DatasetConfig(rate_hz=100.0)).factor == 10


def test_dataset_info_without_provenance(tmp_path, capsys):
    from margnet.dataset import Dataset

    p = tmp_path / "ds.h5"
    with h5py.File(p, "w") as f:
        f.attrs["format"] = "margnet-dataset/1"
        f.attrs["rate_hz"] = 100.0
        g = f.create_group("scenarios").create_group("a")
        g["t_s"] = np.arange(10) / 100.0
        g["target"] = np.zeros((10, 3))
        s = f.create_group("splits")
        for k in ("train", "validation", "test"):
            s[k] = np.array(["a"] if k == "train" else [], dtype=h5py.string_dtype("utf-8"))
    assert main(["dataset", "info", str(p)]) == 0
    out = capsys.readouterr().out
    assert "decimation unknown, anti-alias delay unknown" in out
    assert "source unknown sha256 unknown, seed unknown" in out
    with h5py.File(p, "a") as f:
        del f.attrs["rate_hz"]
    with pytest.raises(DataError, match="attribute 'rate_hz' is missing"):
        Dataset.open(p)
