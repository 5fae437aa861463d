"""Full-scale runs on the paper-sized synthetic task (175 000 training samples); ``-m slow``."""

from __future__ import annotations

import numpy as np
import pytest

from _nn_synth import COLUMNS, SPEC, make_task
from margnet.nn import FastConfig, TrainConfig, evaluate, fit

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def task():
    return make_task()


@pytest.mark.parametrize("method", ["lm", "adam"])
def test_fast_cfnn2h34_at_paper_scale(task, method):
    cfg = TrainConfig("cfnn2", 34, "fast", fast=FastConfig(method=method, max_time_s=120.0))
    est, res = fit(task.arrays("train"), task.arrays("validation"), cfg, seed=0, spec=SPEC, columns=list(COLUMNS))
    r = evaluate(est, {s: task.arrays(s) for s in ("train", "test")})
    assert est.n_params == 2567
    # a linear model reaches ~0.6 here, the attitude-rotation map needs the network
    assert r["test"]["A"] > 0.8, r
    assert r["train"]["A"] >= r["test"]["A"]
    assert est.meta["training"]["samples"]["train_used"] == (21875 if method == "lm" else 175000)


def test_lm_epoch_at_paper_scale_is_bounded_in_memory(task):
    import resource

    from margnet.nn import LMConfig

    cfg = TrainConfig("cfnn2", 34, "lm", lm=LMConfig(epochs=1, device="cpu"))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    est, res = fit(task.arrays("train"), task.arrays("validation"), cfg, seed=0)
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    # a dense Jacobian would need 175000 * 3 * 2567 * 8 B = 10.8 GB; chunks keep it to ~0.2 GB
    assert grown_mb < 1500, grown_mb
    assert res.epochs == 1 and res.history[1]["perf"] < res.history[0]["perf"]
    assert np.isfinite(est.net.get_flat()).all()
