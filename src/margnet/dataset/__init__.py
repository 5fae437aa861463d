"""Dataset stage: the NN dataset file (HDF5) built from a database, and its reader.

Modules
-------
:mod:`margnet.dataset.build`
    :class:`DatasetConfig` and :func:`build_dataset` (database -> dataset file).
:mod:`margnet.dataset.splits`
    :class:`SplitConfig`, :func:`assign_splits`, :data:`SPLITS` (whole scenarios, fractions of samples).
:mod:`margnet.dataset.file`
    :data:`FORMAT`, :class:`Dataset` (``open``, ``arrays``, ``scenario``, ``splits``),
    :func:`describe`, :func:`file_sha256`.

The channels themselves are computed by the features stage (:mod:`margnet.features.compute`);
:func:`record_channels`, :func:`process_scenario`, :func:`resampler` and :class:`Resampler` are
re-exported here for older callers. File layout: docs/ARCHITECTURE.md, docs/dataset.md.
"""

from __future__ import annotations

from margnet.dataset.build import DatasetConfig, build_dataset
from margnet.dataset.file import FORMAT, Dataset, describe, file_sha256
from margnet.dataset.splits import SPLITS, SplitConfig, assign_splits
from margnet.features.compute import FILTERS, Resampler, needed_filters, process_scenario, record_channels, resampler

__all__ = [
    "FILTERS", "FORMAT", "SPLITS", "Dataset", "DatasetConfig", "Resampler", "SplitConfig", "assign_splits",
    "build_dataset", "describe", "file_sha256", "needed_filters", "process_scenario", "record_channels",
    "resampler",
]
