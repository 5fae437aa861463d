"""Shallow networks (CFNN1, CFNN2, FTDNN), their trainers and model files (paper §2.7-2.9).

Public API::

    from margnet.nn import Estimator, TrainConfig, fit, train, train_repeats
    est, result = fit((X, Y, seg), (Xv, Yv, segv), TrainConfig(arch="cfnn2", hidden=34), seed=0)
    est.save("model.safetensors"); Estimator.load("model.safetensors").predict(X, seg)
    run = train(ds.table(spec, "train"), ds.table(spec, "validation"), test=ds.table(spec, "test"))
    run.r["test"]["A"]; run.model                      # TrainingRun
    best = train_repeats(tr, va, repeats=5)            # RepeatedRuns: best, runs, mean, sd

The default estimator (``margnet train`` without ``--arch``) is :mod:`margnet.nn.hybrid`
(``HybridEstimator``, ``HybridConfig``) and its trainer :mod:`margnet.nn.hybrid_train`
(``fit_hybrid``), loaded on first use; ``Estimator.load`` reads its files too.

torch is imported only by the trainers, so loading a model and predicting stays light.
"""

import importlib

from margnet.nn.configs import FastConfig, LMConfig
from margnet.nn.estimator import Estimator
from margnet.nn.flops import flops_per_sample
from margnet.nn.init import initialize
from margnet.nn.modelfile import FORMAT as MODEL_FORMAT
from margnet.nn.modelfile import load_model, save_model
from margnet.nn.models import ARCHS, Architecture, Network, architecture, count_parameters, delay_embed, tensor_shapes
from margnet.nn.runs import Evaluation, RepeatedRuns, TrainingRun, configure, score, train, train_repeats
from margnet.nn.scaling import MinMax
from margnet.nn.training import TrainConfig, evaluate, fit

_LAZY = {"HybridConfig": "margnet.nn.hybrid", "HybridEstimator": "margnet.nn.hybrid",
         "fit_hybrid": "margnet.nn.hybrid_train"}


def __getattr__(name: str):
    if name in _LAZY:  # lazy: the default estimator pulls numba (bias handler, baro KF)
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'margnet.nn' has no attribute {name!r}")


__all__ = [
    "ARCHS", "Architecture", "Estimator", "Evaluation", "FastConfig", "HybridConfig", "HybridEstimator", "LMConfig",
    "MODEL_FORMAT", "MinMax", "Network", "RepeatedRuns", "TrainConfig", "TrainingRun", "architecture", "configure",
    "count_parameters", "delay_embed", "evaluate", "fit", "fit_hybrid", "flops_per_sample", "initialize",
    "load_model", "save_model", "score", "tensor_shapes", "train", "train_repeats",
]
