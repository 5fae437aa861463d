"""margnet: MARG-only pose estimation with shallow cascade-forward neural networks.

Pipeline stages, in the order data flows (one subpackage each)::

    core -> io -> trajectories -> sim -> filters -> features -> dataset -> nn -> export
         -> metrics -> real -> paper -> cli

The user-level API is here, imported on first use (``import margnet`` loads neither torch
nor dask nor matplotlib)::

    import margnet
    rec = margnet.read_log("flight.bbl")                                   # MargRecord
    q = margnet.run_filter("VQF", gyr=g, acc=a, mag=m, rate_hz=100.0)     # (N, 4) [w, x, y, z]
    run = margnet.train((X, Y, seg), (Xv, Yv, segv), arch="cfnn1", hidden=8)   # TrainingRun
    est = margnet.Estimator.load("model.safetensors")
    out = est.estimate(rec)                            # EstimateRecord: t_s, acc_mps2, vel_mps, pos_m

Conventions (one place: :mod:`margnet.core.frames`): world frame ENU (x east, y north,
z up), body frame FLU (x forward, y left, z up), quaternions scalar-first
``[w, x, y, z]`` rotating body vectors into the world frame; SI units in every field name.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

#: public name -> module that defines it (imported on first attribute access)
_EXPORTS = {
    # records (margnet.core.records) and errors
    "MargRecord": "margnet.core.records", "TruthRecord": "margnet.core.records",
    "OrientationRecord": "margnet.core.records", "Scenario": "margnet.core.records",
    "Trajectory": "margnet.core.records", "ChannelTable": "margnet.core.records",
    "DatasetSource": "margnet.core.records", "EstimateRecord": "margnet.core.records",
    "MargnetError": "margnet.core.errors", "ConfigError": "margnet.core.errors", "DataError": "margnet.core.errors",
    "ModelFileError": "margnet.core.errors",
    # filters on numpy arrays
    "run_filter": "margnet.filters:run_filter_arrays",
    # dataset files
    "Dataset": "margnet.dataset", "DatasetConfig": "margnet.dataset",
    # networks
    "TrainConfig": "margnet.nn", "fit": "margnet.nn", "train": "margnet.nn", "train_repeats": "margnet.nn",
    "evaluate": "margnet.nn", "score": "margnet.nn", "TrainingRun": "margnet.nn", "RepeatedRuns": "margnet.nn",
    "Evaluation": "margnet.nn",
    # estimation on records
    "Estimator": "margnet.real.estimator", "EstimateConfig": "margnet.real.estimate",
}

_STAGES = ("core", "io", "trajectories", "sim", "filters", "features", "dataset", "nn", "export", "metrics",
           "real", "paper", "cli")

__all__ = [
    "ChannelTable", "ConfigError", "DataError", "Dataset", "DatasetConfig", "DatasetSource", "EstimateConfig",
    "EstimateRecord", "Estimator", "Evaluation", "MargRecord", "MargnetError", "ModelFileError", "OrientationRecord",
    "RepeatedRuns", "Scenario", "TrainConfig", "TrainingRun", "Trajectory", "TruthRecord", "__version__",
    "evaluate", "fit", "read_log", "run_filter", "score", "train", "train_repeats",
]

if TYPE_CHECKING:
    from margnet.core.errors import ConfigError, DataError, MargnetError, ModelFileError
    from margnet.core.records import (
        ChannelTable,
        DatasetSource,
        EstimateRecord,
        MargRecord,
        OrientationRecord,
        Scenario,
        Trajectory,
        TruthRecord,
    )
    from margnet.dataset import Dataset, DatasetConfig
    from margnet.filters import run_filter_arrays as run_filter
    from margnet.nn import (
        Evaluation,
        RepeatedRuns,
        TrainConfig,
        TrainingRun,
        evaluate,
        fit,
        score,
        train,
        train_repeats,
    )
    from margnet.real.estimate import EstimateConfig
    from margnet.real.estimator import Estimator


def read_log(path, mapping=None, *, index: int = 1) -> MargRecord:
    """Read one MARG log: Betaflight ``.bbl``/``.bfl`` or decoded CSV, BROAD ``.mat``/HDF5, generic CSV/HDF5.

    Parameters
    ----------
    path : the log file (the reader is chosen by extension and content)
    mapping : column/unit mapping for generic logs: a TOML/JSON file or a ``LogMapping``
        (default: HDF5 with ``ts`` s, ``acc`` m/s^2, ``gyr`` rad/s, optional ``mag`` uT)
    index : 1-based log index in files holding several logs (Betaflight)

    Returns
    -------
    MargRecord
        Body FLU readings in SI units (``acc_mps2``, ``gyr_rads``, ``mag_uT`` or None).

    Raises
    ------
    DataError
        Unreadable file, wrong units, non-monotonic time, gaps, NaN (one line naming the file).
    """
    from margnet.io.logs import read_log as _read_log

    return _read_log(path, mapping, index=index)


def __getattr__(name: str):
    target = _EXPORTS.get(name)
    if target is not None:
        module, _, attr = target.partition(":")
        value = getattr(importlib.import_module(module), attr or name)
    elif name in _STAGES:
        value = importlib.import_module(f"margnet.{name}")
    else:
        raise AttributeError(f"module 'margnet' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS) | set(_STAGES))
