"""Pearson r per axis / concatenated, baselines and seed aggregation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from margnet.core.errors import DataError, MargnetError
from margnet.metrics import correlation as metrics


def test_pearson_matches_scipy(rng):
    a = rng.normal(size=500)
    b = 0.3 * a + rng.normal(size=500)
    assert metrics.pearson_r(a, b) == pytest.approx(stats.pearsonr(a, b).statistic, abs=1e-12)


def test_pearson_large_offset_stays_accurate(rng):
    # gravity-sized offsets with tiny variations: a naive one-pass formula loses digits here
    a = 1e6 + rng.normal(size=1000) * 1e-3
    b = 1e6 + (a - 1e6) * 2.0 + rng.normal(size=1000) * 1e-4
    assert metrics.pearson_r(a, b) == pytest.approx(stats.pearsonr(a - 1e6, b - 1e6).statistic, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(scale=st.floats(0.01, 100.0), offset=st.floats(-1e3, 1e3), seed=st.integers(0, 2**32 - 1))
def test_pearson_invariant_to_affine_maps(scale, offset, seed):
    g = np.random.default_rng(seed)
    a = g.normal(size=64)
    b = a + g.normal(size=64)
    r = metrics.pearson_r(a, b)
    assert metrics.pearson_r(a, scale * b + offset) == pytest.approx(r, abs=1e-9)
    assert metrics.pearson_r(a, -scale * b + offset) == pytest.approx(-r, abs=1e-9)


def test_r_xyza_concatenates_axes(rng):
    t = rng.normal(size=(300, 3))
    e = t + rng.normal(size=(300, 3)) * [0.1, 1.0, 3.0]
    r = metrics.r_xyza(t, e)
    for i, ax in enumerate("XYZ"):
        assert r[ax] == pytest.approx(stats.pearsonr(t[:, i], e[:, i]).statistic, abs=1e-12)
    cat_t = np.concatenate([t[:, 0], t[:, 1], t[:, 2]])
    cat_e = np.concatenate([e[:, 0], e[:, 1], e[:, 2]])
    assert r["A"] == pytest.approx(stats.pearsonr(cat_t, cat_e).statistic, abs=1e-12)
    assert r["X"] > r["Y"] > r["Z"]


def test_gravity_offset_lowers_only_A(rng):
    # a per-axis offset (gravity on body z) leaves r(X), r(Y), r(Z) unchanged but wrecks r(A):
    # the mechanism behind the paper's raw-Acc row (0.422, 0.205, 0.891 but A = 0.265)
    t = rng.normal(size=(2000, 3))
    e = t + rng.normal(size=(2000, 3)) * 0.5
    base = metrics.r_xyza(t, e)
    shifted = e + [0.0, 0.0, 9.81]
    r = metrics.r_xyza(t, shifted)
    for ax in "XYZ":
        assert r[ax] == pytest.approx(base[ax], abs=1e-12)
    assert r["A"] < base["A"] - 0.5


def test_baseline_r_uses_raw_acc_and_filters(rng):
    n = 400
    target = rng.normal(size=(n, 3))
    arrays = {"target": target, "Acc": target + [0, 0, 9.81], "GRDa": target * 2.0, "EKFa": -target,
              "VQFa": target + rng.normal(size=(n, 3))}
    assert metrics.baseline_r(arrays, "GRDa") == pytest.approx({"X": 1.0, "Y": 1.0, "Z": 1.0, "A": 1.0})
    assert metrics.baseline_r(arrays, "EKFa")["A"] == pytest.approx(-1.0)
    acc = metrics.baseline_r(arrays, "Acc")
    assert acc["Z"] == pytest.approx(1.0) and acc["A"] < 0.2
    with pytest.raises(DataError, match="unknown baseline"):
        metrics.baseline_r(arrays, "MADa")
    with pytest.raises(DataError, match="missing"):
        metrics.baseline_r({"target": target}, "EKFa")


@pytest.mark.parametrize(
    "a, b, msg",
    [
        (np.ones(10), np.arange(10.0), "constant"),
        (np.arange(10.0), np.r_[np.arange(9.0), np.nan], "non-finite"),
        (np.arange(10.0), np.arange(9.0), "lengths"),
        (np.arange(1.0), np.arange(1.0), "at least 2"),
    ],
)
def test_pearson_bad_input_raises(a, b, msg):
    with pytest.raises(MargnetError, match=msg):
        metrics.pearson_r(a, b)


def test_r_xyza_shape_errors():
    with pytest.raises(DataError, match=r"\(N, 3\)"):
        metrics.r_xyza(np.zeros((5, 2)), np.zeros((5, 2)))


def test_aggregate_mean_sd():
    rows = [{"X": 0.1, "Y": 0.2, "Z": 0.3, "A": 0.4}, {"X": 0.3, "Y": 0.2, "Z": 0.5, "A": 0.6}]
    agg = metrics.aggregate(rows)
    assert agg["n"] == 2
    assert agg["mean"] == pytest.approx({"X": 0.2, "Y": 0.2, "Z": 0.4, "A": 0.5})
    assert agg["sd"]["X"] == pytest.approx(np.std([0.1, 0.3], ddof=1))
    assert agg["sd"]["Y"] == pytest.approx(0.0)
    one = metrics.aggregate(rows[:1])
    assert one["sd"] == {"X": None, "Y": None, "Z": None, "A": None}
    with pytest.raises(DataError):
        metrics.aggregate([])
    with pytest.raises(DataError, match="non-finite"):
        metrics.aggregate([{"X": float("nan")}])


def test_aggregate_vectors():
    agg = metrics.aggregate_vectors([[1.0, 2.0, 3.0], [3.0, 2.0, 1.0]])
    assert agg["mean"] == [2.0, 2.0, 2.0]
    assert agg["sd"] == pytest.approx([np.sqrt(2), 0.0, np.sqrt(2)])
    assert metrics.aggregate_vectors([[1.0, 2.0, 3.0]])["sd"] is None


def test_concat_arrays_keeps_order():
    a = {"target": np.zeros((2, 3)), "Acc": np.ones((2, 3))}
    b = {"target": np.ones((3, 3)), "Acc": np.zeros((3, 3))}
    out = metrics.concat_arrays([a, b], ["target", "Acc"])
    assert out["target"].shape == (5, 3) and out["target"][:2].sum() == 0 and out["target"][2:].min() == 1
    with pytest.raises(DataError, match="missing"):
        metrics.concat_arrays([a, {"target": np.ones((1, 3))}], ["target", "Acc"])
