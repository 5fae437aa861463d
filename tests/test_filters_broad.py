"""BROAD: error metric, GRD vs the ahrs package and vs the benchmark's published Madgwick results, CLI table."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from margnet.cli import main
from margnet.core import frames
from margnet.filters import GRDConfig, run_filter
from margnet.filters.common import quat_from_acc_mag
from margnet.filters.metrics import benchmark_madgwick_init, broad_rmse, error_angles
from margnet.io.broad import list_broad_trials, read_broad, read_reference_results

BETA = 0.12  # BROAD's TAGP gain for Madgwick (grid index 11)
RZ90 = np.array([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])


# --- the metric -----------------------------------------------------------------------------


def _broad_reference_errors(q_est, q_ref):
    """BROAD's broad_utils definitions, transcribed literally (error quaternion in the Earth frame)."""
    d = frames.quat_mul(q_est, frames.quat_conj(q_ref))
    total = 2 * np.arccos(np.clip(np.abs(d[:, 0]), 0, 1))
    heading = 2 * np.arctan(np.abs(d[:, 3] / d[:, 0]))
    incl = 2 * np.arccos(np.clip(np.sqrt(d[:, 0] ** 2 + d[:, 3] ** 2), 0, 1))
    return total, heading, incl


def test_metric_closed_forms():
    ref = np.tile([1.0, 0, 0, 0], (4, 1))
    est = frames.quat_from_rotvec(np.radians([[0, 0, 10.0], [10.0, 0, 0], [0, -7.0, 0], [0, 0, -170.0]]))
    e = error_angles(est, ref)
    np.testing.assert_allclose(np.degrees(e["heading"]), [10, 0, 0, 170], atol=1e-9)
    np.testing.assert_allclose(np.degrees(e["inclination"]), [0, 10, 7, 0], atol=1e-9)
    np.testing.assert_allclose(np.degrees(e["total"]), [10, 10, 7, 170], atol=1e-9)
    # heading about the *Earth* vertical: a body-frame yaw after a tilt is not pure heading, but a
    # world-frame yaw applied to any attitude is
    q = frames.quat_from_euler([0.4, -0.3, 1.0])
    yawed = frames.quat_mul(frames.quat_from_rotvec([0, 0, math.radians(5.0)]), q)
    e = error_angles(yawed[None], q[None])
    assert math.isclose(math.degrees(e["heading"][0]), 5.0, abs_tol=1e-9) and e["inclination"][0] < 1e-7


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_metric_equals_broads_definitions(seed):
    rng = np.random.default_rng(seed)
    a = frames.quat_normalize(rng.normal(size=(50, 4)))
    b = frames.quat_normalize(rng.normal(size=(50, 4)))
    e = error_angles(a, b)
    for ours, theirs in zip((e["total"], e["heading"], e["inclination"]), _broad_reference_errors(a, b), strict=True):
        np.testing.assert_allclose(ours, theirs, atol=1e-9)


def test_rmse_uses_movement_and_skips_nan_reference():
    ref = np.tile([1.0, 0, 0, 0], (6, 1))
    est = frames.quat_from_rotvec(np.radians(np.c_[np.zeros((6, 2)), [1, 2, 3, 4, 50, 60]]))
    ref[2] = np.nan
    mv = np.array([1, 1, 1, 1, 0, 0], bool)
    r = broad_rmse(est, ref, mv)
    assert math.isclose(r["heading"], math.sqrt((1 + 4 + 16) / 3), rel_tol=1e-9)
    assert math.isclose(r["total"], r["heading"], rel_tol=1e-9) and r["inclination"] < 1e-6
    from margnet.core.errors import DataError

    with pytest.raises(DataError, match="no movement sample"):
        broad_rmse(est, ref, np.zeros(6, bool))
    with pytest.raises(DataError, match="non-finite"):
        broad_rmse(np.full((6, 4), np.nan), ref, mv)


@settings(max_examples=30, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-1.4, 1.4), st.floats(-np.pi, np.pi))
def test_benchmark_init_is_the_transpose_quirk(roll, pitch, yaw):
    """BROAD's start attitude equals Rz90 (x) q^-1 (x) Rz90^-1: exact only for level starts facing +-east."""
    q = frames.quat_from_euler([roll, pitch, yaw])
    acc = frames.quat_rotate_inv(q, [0, 0, 9.81])
    mag = frames.quat_rotate_inv(q, [0.0, 20.0, -40.0])
    expect = frames.quat_mul(frames.quat_mul(RZ90, frames.quat_conj(q)), frames.quat_conj(RZ90))
    # arccos resolution near 0 is ~2e-6 deg
    assert np.degrees(frames.quat_angle(benchmark_madgwick_init(acc, mag), expect)) < 1e-5
    if abs(roll) < 1e-9 and abs(pitch) < 1e-9 and abs(yaw) < 1e-9:
        assert np.degrees(frames.quat_angle(benchmark_madgwick_init(acc, mag), q)) < 1e-5


# --- BROAD data ------------------------------------------------------------------------------


def _no_zero_gyro(g):
    """ahrs skips samples whose gyro is exactly zero (no correction either): make them tiny instead."""
    g = g.copy()
    g[np.all(g == 0, axis=1)] = [1e-12, 0.0, 0.0]
    return g


def _ahrs_madgwick(gyr, acc, mag, rate, beta, q0_enu):
    from ahrs.filters import Madgwick

    mw = Madgwick(frequency=rate, gain=beta)
    q = frames.quat_mul(frames.quat_conj(RZ90), q0_enu)  # ahrs' world: x magnetic north, z up (NWU)
    out = np.empty((len(gyr), 4))
    for i in range(len(gyr)):
        q = np.asarray(mw.updateMARG(q, gyr[i], acc[i], mag[i]), dtype=float)
        out[i] = q
    return frames.quat_canonical(frames.quat_mul(RZ90, out))


def _ahrs_vs_ours(trial_path, n):
    tr = read_broad(trial_path)
    g = _no_zero_gyro(tr.marg.gyr_rads[:n])
    a, m = tr.marg.acc_mps2[:n], tr.marg.mag_uT[:n]
    q0 = quat_from_acc_mag(a[0], m[0])
    from margnet.filters.grd import run_grd

    ours = run_grd(g, a, m, tr.rate_hz, GRDConfig(beta=BETA), q0_wxyz=q0)
    theirs = _ahrs_madgwick(g, a, m, tr.rate_hz, BETA, q0)
    d = np.degrees(frames.quat_angle(ours, theirs))
    return math.sqrt(float(np.mean(d**2)))


@pytest.mark.parametrize("index", [0, 9])
def test_grd_agrees_with_ahrs_madgwick_on_broad(broad_dir, index):
    """Our GRD and ahrs.filters.Madgwick (same beta, start, NWU -> ENU): <= 0.05 deg RMS."""
    files = list_broad_trials(broad_dir)
    rms = _ahrs_vs_ours(files[index], 12000)
    assert rms <= 0.05, rms


@pytest.mark.slow
def test_grd_agrees_with_ahrs_madgwick_on_all_broad_trials(broad_dir):
    worst = max(_ahrs_vs_ours(f, None) for f in list_broad_trials(broad_dir))
    assert worst <= 0.05, worst


def test_grd_reproduces_the_published_madgwick_results(broad_dir):
    """With the benchmark's own start and Madgwick's C-code field, our GRD lands on BROAD's numbers per trial."""
    ref = read_reference_results(broad_dir / "reference_madgwick_per_trial.mat")
    grid = ref["params"]["beta"]
    i = int(np.flatnonzero(np.isclose(grid, BETA))[0])
    assert i == 11
    worst, changed = 0.0, 0.0
    for f in list_broad_trials(broad_dir):
        tr = read_broad(f)
        q0 = benchmark_madgwick_init(tr.marg.acc_mps2[0], tr.marg.mag_uT[0])
        q = run_filter("GRD", tr.marg, GRDConfig(beta=BETA, legacy_c_field=True), q0_wxyz=q0).quat_wxyz
        ours = broad_rmse(q, tr.opt_quat, tr.movement)
        for m in ("total", "heading", "inclination"):
            worst = max(worst, abs(ours[m] - ref["trials"][tr.name][m][i]))
        # Madgwick's report form (ahrs) is a different filter on these data
        q2 = run_filter("GRD", tr.marg, GRDConfig(beta=BETA)).quat_wxyz
        diff = broad_rmse(q2, tr.opt_quat, tr.movement)["total"] - ref["trials"][tr.name]["total"][i]
        changed = max(changed, abs(diff))
    # float32 (benchmark) vs float64 (ours) arithmetic is the only difference left
    assert worst < 0.002, worst
    assert changed > 1.0


def test_broad_cli_writes_the_contract_json(broad_dir, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    files = list_broad_trials(broad_dir)[:2]
    for f in files:
        (data / f.name).symlink_to(f)
    (data / "reference_madgwick_per_trial.mat").symlink_to(broad_dir / "reference_madgwick_per_trial.mat")
    out = tmp_path / "res" / "broad.json"
    assert main(["filters", "broad", "--data", str(data), "--json", str(out), "--no-progress"]) == 0
    res = json.loads(out.read_text())
    assert set(res) == {"trials", "mean"}
    assert list(res["trials"]) == [f.stem for f in files]
    for row in (*res["trials"].values(), res["mean"]):
        assert set(row) == {"EKF", "GRD", "VQF"}
        for v in row.values():
            assert set(v) == {"total", "heading", "inclination"}
            assert all(0 < x < 30 for x in v.values())
    for name in ("EKF", "GRD", "VQF"):
        assert math.isclose(res["mean"][name]["total"],
                            np.mean([res["trials"][t][name]["total"] for t in res["trials"]]), rel_tol=1e-12)
    csv = (tmp_path / "res" / "broad_table.csv").read_text().splitlines()
    assert csv[0].startswith("trial,EKF total,EKF heading") and len(csv) == 4 and csv[-1].startswith("mean,")
    md = (tmp_path / "res" / "broad_table.md").read_text()
    assert "| mean |" in md.replace("**mean**", "mean") and "published total" in md
    # the published column is the benchmark's number for that trial at beta = 0.12
    ref = read_reference_results(broad_dir / "reference_madgwick_per_trial.mat")
    pub = float(csv[1].split(",")[-3])
    assert math.isclose(pub, ref["trials"][files[0].stem]["total"][11], abs_tol=1e-3)


def test_broad_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["filters", "broad", "--data", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "no BROAD trial files" in err and "\n" not in err
    assert main(["filters", "broad", "--data", str(tmp_path / "nope"), "--no-progress"]) == 2
    assert "not found" in capsys.readouterr().err
