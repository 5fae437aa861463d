"""Models and data for the export tests: Nguyen-Widrow networks on realistic channel ranges."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from _nn_synth import COLUMNS, SPEC, make_task
from margnet.core.records import MargRecord, Scenario, TruthRecord
from margnet.dataset import DatasetConfig, process_scenario
from margnet.export.chain import ChainSettings
from margnet.export.verify import check_scenario
from margnet.features import channels as ch
from margnet.nn import Estimator, MinMax, Network, architecture, initialize
from margnet.nn.models import delay_embed

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed: the C export cannot be built")


def task_model(arch: str = "cfnn2", hidden: int = 34, seed: int = 0, const_col: int | None = None) -> Estimator:
    """A network (random Nguyen-Widrow weights) scaled on the synthetic 16-channel task of tests/_nn_synth.py.

    ``const_col`` makes one input column constant in training, so removeconstantrows drops it.
    """
    task = make_task(n_scenarios=20, samples=200, seed=seed)
    X, Y, seg = task.arrays("train")
    if const_col is not None:
        X = X.copy()
        X[:, const_col] = 3.0
    return _model(X, Y, seg, arch, hidden, seed, SPEC, list(COLUMNS))


def _model(X, Y, seg, arch, hidden, seed, spec, columns) -> Estimator:
    a = architecture(arch, hidden)
    s_in, s_out = MinMax.fit(X), MinMax.fit(Y, remove_constant=False)
    U = delay_embed(s_in.apply(X), seg, a.delays)
    net = Network(a, U.shape[1], 3)
    initialize(net, np.stack([U.min(axis=0), U.max(axis=0)], axis=1), seed, "nguyen-widrow")
    return Estimator(net, s_in, s_out, spec, columns)


def chain_inputs(spec: str, settings: ChainSettings, seconds: float = 20.0, seed: int = 100):
    """Channels of ``spec`` computed by the dataset pipeline on a synthetic sequence (for scaling ranges)."""
    gyr, acc, mag = check_scenario(seconds, settings.raw_rate_hz, seed)
    n = gyr.shape[0]
    t = np.arange(n) / settings.raw_rate_hz
    z3 = np.zeros((n, 3))
    truth = TruthRecord(t, z3, z3, z3, np.tile([1.0, 0, 0, 0], (n, 1)), gyr, acc, mag, np.zeros((n, 6)),
                        settings.raw_rate_hz)
    marg = MargRecord(t, acc, gyr, mag, settings.raw_rate_hz)
    cfg = dataclasses.replace(settings.dataset, filters=["EKF", "GRD"])
    arrs = process_scenario(Scenario("x", "x", truth, marg), settings.factor, cfg, settings.raw_rate_hz)
    return np.concatenate([arrs[tok][:, keep] for tok, keep in ch.selection(spec)], axis=1)


def chain_model(spec: str, arch: str = "cfnn2", hidden: int = 12, seed: int = 0,
                settings: ChainSettings | None = None) -> Estimator:
    """A network for ``spec`` scaled on the ranges the chain produces (targets random)."""
    settings = settings or ChainSettings(DatasetConfig(), 1000.0, "defaults")
    X = chain_inputs(spec, settings)
    Y = np.random.default_rng(seed).standard_normal((X.shape[0], 3))
    return _model(X, Y, None, arch, hidden, seed, spec, ch.columns(spec))
