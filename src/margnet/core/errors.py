"""User-facing errors: raised for bad input, printed by the CLI as one line."""

from __future__ import annotations

from pathlib import Path


class MargnetError(Exception):
    """A problem with the user's input (file, config, flag), not a bug.

    The CLI prints ``error: <message>`` and exits with status 2, no traceback.
    Messages name the file (when there is one) and the problem in one line.
    """

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else Path(path)
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


class ConfigError(MargnetError):
    """Invalid configuration value or unknown key."""


class DataError(MargnetError):
    """Invalid data: NaN, gaps, non-monotonic time, wrong units, missing channels."""


class ModelFileError(MargnetError):
    """A model file that is corrupt or does not match its inputs."""


def check_finite(name: str, arr, path: str | Path | None = None) -> None:
    """Raise :class:`DataError` naming ``name`` if ``arr`` holds NaN or inf."""
    import numpy as np

    a = np.asarray(arr)
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise DataError(
            f"{name} holds {int(bad.sum())} non-finite values (first at index {tuple(int(i) for i in idx)})",
            path,
        )
