"""Trapezoidal double integration against closed forms; window draws; Table 7 summaries."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from margnet.core.errors import DataError
from margnet.metrics import integration as integ


def test_constant_acceleration_is_exact():
    t = np.linspace(0.0, 15.0, 1501)
    a = np.tile([0.5, -1.0, 2.0], (t.size, 1))
    v0, p0 = np.array([1.0, 0.0, -2.0]), np.array([3.0, 4.0, 5.0])
    vel, pos = integ.double_integrate(t, a, v0, p0)
    np.testing.assert_allclose(vel, v0 + a * t[:, None], atol=1e-12)
    np.testing.assert_allclose(pos, p0 + v0 * t[:, None] + 0.5 * a * t[:, None] ** 2, atol=1e-10)


def test_constant_acceleration_exact_on_nonuniform_grid(rng):
    t = np.cumsum(rng.uniform(0.001, 0.02, size=800))
    a = np.tile([0.3, 0.0, -0.7], (t.size, 1))
    vel, pos = integ.double_integrate(t, a, np.zeros(3), np.zeros(3))
    tt = (t - t[0])[:, None]
    np.testing.assert_allclose(vel, a * tt, atol=1e-12)
    np.testing.assert_allclose(pos, 0.5 * a * tt**2, atol=1e-10)


def test_linear_acceleration_error_is_c_T_dt2_over_12():
    # a = c t: v = c t^2/2 is exact (trapezoid integrates linear functions exactly); p = c t^3/6 gets
    # the trapezoid's error dt^3/12 * v'' per step, c T dt^2 / 12 in total (v is convex: overshoot)
    c, dt, T = np.array([2.0, -1.0, 0.25]), 0.01, 10.0
    t = np.arange(0, round(T / dt) + 1) * dt
    vel, pos = integ.double_integrate(t, c * t[:, None], np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(vel, c * t[:, None] ** 2 / 2, atol=1e-11)
    err = pos - c * t[:, None] ** 3 / 6
    np.testing.assert_allclose(err, c * t[:, None] * dt**2 / 12, atol=1e-10)


def test_sinusoid_matches_euler_maclaurin_error():
    # composite trapezoid: sum - integral = dt^2/12 (f'(b) - f'(a)) + O(dt^4). Applied twice:
    # v error = dt^2/12 (a'(t) - a'(0)),  p error = dt^2/12 (2 (a(t) - a(0)) - a'(0) t)
    w, A = 2 * np.pi * 0.7, np.array([1.0, 2.0, 0.5])
    for dt in (0.01, 0.005):
        t = np.arange(0, round(15.0 / dt) + 1) * dt
        s, c = np.sin(w * t)[:, None], np.cos(w * t)[:, None]
        acc, jerk = -A * w**2 * s, -A * w**3 * c
        vel, pos = integ.double_integrate(t, acc, A * w, np.zeros(3))  # p = A sin(wt), v = A w cos(wt)
        v_err = dt**2 / 12 * (jerk - jerk[0])
        p_err = dt**2 / 12 * (2 * (acc - acc[0]) - jerk[0] * t[:, None])
        np.testing.assert_allclose(vel - A * w * c, v_err, atol=1e-3 * np.abs(v_err).max())
        np.testing.assert_allclose(pos - A * s, p_err, atol=1e-3 * np.abs(p_err).max())


def test_batched_windows_match_single():
    rng = np.random.default_rng(3)
    t = np.linspace(0, 1, 101)
    a = rng.normal(size=(4, 101, 3))
    v0, p0 = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    vel, pos = integ.double_integrate(t, a, v0, p0)
    for w in range(4):
        v1, p1 = integ.double_integrate(t, a[w], v0[w], p0[w])
        np.testing.assert_allclose(vel[w], v1)
        np.testing.assert_allclose(pos[w], p1)


@pytest.mark.parametrize("bad", ["nan", "time", "shape"])
def test_double_integrate_bad_input(bad):
    t = np.linspace(0, 1, 11)
    a = np.zeros((11, 3))
    if bad == "nan":
        a[3, 1] = np.nan
    elif bad == "time":
        t[5] = t[4]
    else:
        a = np.zeros((10, 3))
    with pytest.raises(DataError):
        integ.double_integrate(t, a, np.zeros(3), np.zeros(3))


@settings(max_examples=50, deadline=None)
@given(lengths=st.lists(st.integers(0, 400), min_size=1, max_size=8), win=st.integers(1, 300),
       n=st.integers(1, 150), seed=st.integers(0, 2**31))
def test_windows_lie_inside_one_scenario(lengths, win, n, seed):
    available = sum(max(0, L - win) for L in lengths)
    if available == 0:
        with pytest.raises(DataError, match="long enough"):
            integ.draw_windows(lengths, win, n, seed)
        return
    w = integ.draw_windows(lengths, win, n, seed)
    assert w.shape == (min(n, available), 2)
    assert len({tuple(r) for r in w}) == len(w)  # distinct
    for s, k0 in w:
        assert 0 <= k0 and k0 + win + 1 <= lengths[s]
    np.testing.assert_array_equal(w, integ.draw_windows(lengths, win, n, seed))


def test_windows_cover_scenarios_uniformly():
    # 1000 windows from two scenarios with 3:1 valid starts land ~3:1
    w = integ.draw_windows([4100, 1100], 100, 1000, 0)
    frac = np.mean(w[:, 0] == 0)
    assert 0.70 < frac < 0.80


def _scenario(t, phase):
    w = np.array([0.3, 0.2, 0.1]) * 2 * np.pi
    A = np.array([3.0, 2.0, 1.0])
    pos = A * np.sin(w * t[:, None] + phase)
    vel = A * w * np.cos(w * t[:, None] + phase)
    acc = -A * w**2 * np.sin(w * t[:, None] + phase)
    return {"t_s": t, "pos_m": pos, "vel_mps": vel, "target": acc}


def test_position_experiment_bias_closed_form():
    rate = 100.0
    scen = {f"s{i}": _scenario(np.arange(0, 40 * rate) / rate + 100 * i, 0.3 * i) for i in range(3)}
    bias = np.array([0.2, -0.1, 0.05])
    est = {
        "truth": {k: v["target"] for k, v in scen.items()},
        "biased": {k: v["target"] + bias for k, v in scen.items()},
    }
    res = integ.position_experiment(scen, est, integ.WindowConfig(n_windows=50, seed=7))
    assert res["n_windows"] == 50 and res["rate_hz"] == pytest.approx(rate)
    for h in (5, 10, 15):
        # integration floor of the trapezoid at 100 Hz on these sinusoids: millimetres
        assert max(res["table7"]["truth"][f"{h}s"]) < 5e-3
        np.testing.assert_allclose(res["table7"]["biased"][f"{h}s"], np.abs(bias) * h**2 / 2, rtol=0.02)
        np.testing.assert_allclose(res["table7_vel"]["biased"][f"{h}s"], np.abs(bias) * h, rtol=0.02)
    g = res["growth"]
    assert len(g["t_s"]) == 151 and g["t_s"][-1] == pytest.approx(15.0)
    np.testing.assert_allclose(g["median_m"]["biased"][1:], np.linalg.norm(bias) * np.array(g["t_s"][1:]) ** 2 / 2,
                               rtol=0.03, atol=2e-3)
    assert g["median_m"]["biased"][0] == 0.0
    # evo ATE (APE RMSE, no alignment) of a constant bias b: RMS over the window of |b| t^2 / 2;
    # RTE over 1-s pairs: mean of |b| ((t+1)^2 - t^2) / 2 = |b| (t + 1/2) over the pair starts
    tt = np.arange(0, 1501) / rate
    nb = np.linalg.norm(bias)
    tr = res["trajectory"]["biased"]
    assert tr["ate_m"] == pytest.approx(np.sqrt(np.mean((nb * tt**2 / 2) ** 2)), rel=0.02)
    assert tr["rte_m"] == pytest.approx(nb * np.mean(tt[:-100] + 0.5), rel=0.02)
    assert tr["rte_delta_s"] == 1.0
    assert res["trajectory"]["truth"]["ate_m"] < 5e-3
    # windows are reported by scenario name and start time, all inside their scenario
    for name, start in res["windows"]:
        assert 0 <= start <= 40 - 15 + 1e-9 and name in scen


def test_position_experiment_errors():
    t = np.arange(0, 1000) / 100.0
    sc = _scenario(t, 0.0)
    with pytest.raises(DataError, match="long enough"):
        integ.position_experiment({"a": sc}, {"m": {"a": sc["target"]}})
    long = _scenario(np.arange(0, 2000) / 100.0, 0.0)
    with pytest.raises(DataError, match="no estimate"):
        integ.position_experiment({"a": long}, {"m": {"b": long["target"]}})
    gap = dict(long, t_s=np.r_[long["t_s"][:1000], long["t_s"][1000:] + 0.5])
    with pytest.raises(DataError, match="non-uniform"):
        integ.position_experiment({"a": gap}, {"m": {"a": long["target"]}})
    with pytest.raises(DataError, match="missing 'vel_mps'"):
        integ.position_experiment({"a": {"t_s": long["t_s"], "pos_m": long["pos_m"]}}, {"m": {"a": long["target"]}})


def test_integrate_window_for_figures():
    sc = _scenario(np.arange(0, 4000) / 100.0, 0.1)
    out = integ.integrate_window(sc, sc["target"], 500, 3000)
    assert out["t_s"][0] == 0 and out["t_s"][-1] == pytest.approx(30.0)
    np.testing.assert_allclose(out["pos"], sc["pos_m"][500:3501], atol=1e-2)
    with pytest.raises(DataError, match="outside"):
        integ.integrate_window(sc, sc["target"], 2000, 3000)
