"""Readers and writers: databases, datasets, BROAD, Betaflight blackbox, generic logs.

::

    from margnet.io import read_log            # any log: Betaflight .bbl/.bfl/CSV, BROAD, generic CSV/HDF5
    rec = read_log("flight.bbl")               # MargRecord (SI units, body FLU)
    rec = read_log("flight.csv", spikes="mask")  # isolated out-of-range samples interpolated, counted in rec.meta
    from margnet.io import open_database, read_trajectories, read_broad, read_generic

The names below are imported on first use (``import margnet.io`` stays light).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

_EXPORTS = {
    # any real log
    "read_log": "logs", "read_logs": "logs", "load_mapping": "logs", "log_kind": "logs",
    # generic CSV / HDF5
    "read_generic": "generic", "LogMapping": "generic", "ChannelSpec": "generic",
    # per-sample plausibility limits of every reader
    "PlausibilityLimits": "limits",
    # Betaflight blackbox
    "read_betaflight_bbl": "betaflight", "read_betaflight_csv": "betaflight", "blackbox_log_count": "betaflight",
    "BetaflightConfig": "betaflight",
    # BROAD benchmark trials
    "read_broad": "broad", "list_broad_trials": "broad", "read_reference_results": "broad", "BroadTrial": "broad",
    # simulated databases and bench trajectories
    "open_database": "database", "write_database": "database", "Database": "database",
    "DatabaseWriter": "database",
    "read_trajectories": "trajectory", "write_trajectories": "trajectory",
}

__all__ = [
    "BetaflightConfig", "BroadTrial", "ChannelSpec", "Database", "DatabaseWriter", "LogMapping", "PlausibilityLimits",
    "blackbox_log_count", "list_broad_trials", "load_mapping", "log_kind", "open_database",
    "read_betaflight_bbl", "read_betaflight_csv", "read_broad", "read_generic", "read_log", "read_logs",
    "read_reference_results", "read_trajectories", "write_database", "write_trajectories",
]

if TYPE_CHECKING:
    from margnet.io.betaflight import BetaflightConfig, blackbox_log_count, read_betaflight_bbl, read_betaflight_csv
    from margnet.io.broad import BroadTrial, list_broad_trials, read_broad, read_reference_results
    from margnet.io.database import Database, DatabaseWriter, open_database, write_database
    from margnet.io.generic import ChannelSpec, LogMapping, read_generic
    from margnet.io.limits import PlausibilityLimits
    from margnet.io.logs import load_mapping, log_kind, read_log, read_logs
    from margnet.io.trajectory import read_trajectories, write_trajectories


def __getattr__(name: str):
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'margnet.io' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"margnet.io.{mod}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
