"""End-to-end training on the synthetic MARG-like task: quality, seeds, errors."""

from __future__ import annotations

import numpy as np
import pytest

from _nn_synth import COLUMNS, SPEC, make_task
from margnet.core.errors import ConfigError, DataError
from margnet.metrics.correlation import r_xyza
from margnet.nn import Estimator, FastConfig, LMConfig, TrainConfig, evaluate, fit


class Task:
    """A known smooth nonlinear map of 16 inputs plus 5 % noise, in 'scenarios' of 100 samples."""

    def __init__(self, n=24000, seed=4):
        rng = np.random.default_rng(seed)
        X = rng.uniform(-1, 1, size=(n, 16)) * np.r_[np.ones(8), 10 * np.ones(8)]  # mixed units
        x = X / np.r_[np.ones(8), 10 * np.ones(8)]
        Y = np.stack([np.sin(2 * x[:, 0]) * x[:, 1] + 0.5 * x[:, 2] ** 2,
                      np.tanh(x[:, 3] + x[:, 4]) - x[:, 5] * x[:, 6],
                      np.cos(2 * x[:, 7]) * x[:, 8] + 0.3 * x[:, 9] + x[:, 10] * x[:, 11]], axis=1) * 3.0
        Y += 0.05 * Y.std(axis=0) * rng.normal(size=Y.shape)
        self.X, self.Y, self.seg = X, Y, np.arange(n) // 100
        self.cut = {"train": slice(0, int(0.7 * n)), "validation": slice(int(0.7 * n), int(0.85 * n)),
                    "test": slice(int(0.85 * n), n)}

    def arrays(self, split):
        c = self.cut[split]
        return self.X[c], self.Y[c], self.seg[c]


@pytest.fixture(scope="module")
def task():
    return Task()


def linear_r(task):
    Xtr, Ytr, _ = task.arrays("train")
    Xte, Yte, _ = task.arrays("test")
    A = np.c_[Xtr, np.ones(len(Xtr))]
    w = np.linalg.lstsq(A, Ytr, rcond=None)[0]
    return r_xyza(Yte, np.c_[Xte, np.ones(len(Xte))] @ w)["A"]


def fast_cfg(**kw):
    base = dict(method="adam", epochs=12, batch=256, lr=0.01, threads=1)
    base.update(kw)
    return FastConfig(**base)


def test_synthetic_task_has_the_paper_layout():
    t = make_task()
    sizes = {s: t.arrays(s)[0].shape[0] for s in ("train", "validation", "test")}
    assert sizes == {"train": 175000, "validation": 37500, "test": 37500}
    assert t.X.shape[1] == len(COLUMNS) == 16


def test_fast_trainer_beats_linear_regression(task):
    cfg = TrainConfig("cfnn2", 8, "fast", fast=fast_cfg(epochs=30, lr=0.03))
    seen = []
    est, res = fit(task.arrays("train"), task.arrays("validation"), cfg, seed=1, spec=SPEC, columns=list(COLUMNS),
                   callback=seen.append)
    r = evaluate(est, {"test": task.arrays("test")})["test"]
    assert linear_r(task) < 0.75 < 0.9 < r["A"]
    assert len(seen) == res.epochs + 1 and all("val_r" in s for s in seen[1:])
    assert seen[-1]["val_r"] > 0.9
    assert est.meta["training"]["seed"] == 1 and est.meta["training"]["trainer"] == "fast"


def test_same_seed_same_model_bytes_other_seed_other_weights(task, tmp_path):
    cfg = TrainConfig("cfnn1", 6, "fast", fast=fast_cfg(epochs=3))
    paths = []
    for name in ("a", "b"):
        est, _ = fit(task.arrays("train"), task.arrays("validation"), cfg, seed=9, spec=SPEC, columns=list(COLUMNS))
        paths.append(est.save(tmp_path / f"{name}.safetensors"))
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert Estimator.load(paths[0]).meta["training"]["config"]["fast"]["epochs"] == 3
    other, _ = fit(task.arrays("train"), task.arrays("validation"), cfg, seed=10)
    assert not np.array_equal(other.net.get_flat(), Estimator.load(paths[0]).net.get_flat())


def test_lm_trains_cfnn1_and_ftdnn(task):
    tr = task.arrays("train")
    # a subset keeps the test fast; LM on 3 x 6000 errors x ~100 parameters
    sub = tuple(a[:6000] for a in tr)
    for arch, h in (("cfnn1", 6), ("ftdnn", 8)):
        cfg = TrainConfig(arch, h, "lm", lm=LMConfig(epochs=25, device="cpu"))
        est, res = fit(sub, task.arrays("validation"), cfg, seed=0)
        r = evaluate(est, {"test": task.arrays("test")})["test"]
        assert r["A"] > 0.88, (arch, r)
        assert res.history[-1]["perf"] < res.history[0]["perf"] / 10
        assert est.meta["training"]["stopped"] in ("maximum epoch reached", "validation stop")


def test_lm_and_fast_on_the_same_data_agree_roughly(task):
    tr, va = task.arrays("train"), task.arrays("validation")
    lm, _ = fit(tr, va, TrainConfig("cfnn1", 6, "lm", lm=LMConfig(epochs=30, device="cpu")), seed=0)
    fa, _ = fit(tr, va, TrainConfig("cfnn1", 6, "fast", fast=fast_cfg(epochs=80, lr=0.03)), seed=0)
    r = {k: evaluate(e, {"test": task.arrays("test")})["test"]["A"] for k, e in (("lm", lm), ("fast", fa))}
    assert r["lm"] > 0.93 and abs(r["lm"] - r["fast"]) < 0.01, r


def test_bad_training_data_is_rejected(task):
    X, Y, seg = task.arrays("train")
    X = X.copy()
    X[3, 2] = np.nan
    with pytest.raises(DataError, match="training split inputs holds 1 non-finite"):
        fit((X, Y, seg))
    Yc = Y.copy()
    Yc[:, 1] = 0.0
    with pytest.raises(DataError, match="column 1 is constant"):
        fit((X[4:], Yc[4:], seg[4:]))
    with pytest.raises(DataError, match="validation split has 3 inputs"):
        fit((X[4:], Y[4:], seg[4:]), (X[4:14, :3], Y[4:14], None))
    with pytest.raises(ConfigError):
        TrainConfig(arch="rnn")


def test_lbfgs_variant_trains(task):
    tr = tuple(a[:4000] for a in task.arrays("train"))
    cfg = TrainConfig("cfnn1", 6, "fast", fast=FastConfig(method="lbfgs", epochs=8))
    est, res = fit(tr, task.arrays("validation"), cfg, seed=0)
    assert res.history[-1]["perf"] < res.history[0]["perf"] / 10
    assert evaluate(est, {"test": task.arrays("test")})["test"]["A"] > 0.85


def test_fast_subsampled_lm_method(task):
    assert FastConfig().method == "adam" and FastConfig().patience_or_default == 20
    assert FastConfig(method="lm").patience_or_default == 6 and FastConfig(patience=3).patience_or_default == 3
    cfg = TrainConfig("cfnn1", 6, "fast", fast=FastConfig(method="lm", epochs=30))
    est, res = fit(task.arrays("train"), task.arrays("validation"), cfg, seed=0)
    n = task.arrays("train")[0].shape[0]
    assert est.meta["training"]["samples"] == {"train": n, "validation": 3600, "train_used": -(-n // 8)}
    assert "mu" in res.history[0]  # an LM record
    assert evaluate(est, {"test": task.arrays("test")})["test"]["A"] > 0.9
    lm_sub, _ = fit(task.arrays("train"), task.arrays("validation"),
                    TrainConfig("cfnn1", 6, "lm", lm=LMConfig(epochs=30, subsample=8)), seed=0)
    np.testing.assert_array_equal(lm_sub.net.get_flat(), est.net.get_flat())  # the same algorithm
