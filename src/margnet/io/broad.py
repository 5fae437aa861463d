"""Reader for BROAD trials (Laidig et al., Data 2021): ``.mat`` (MATLAB v5) and ``.hdf5`` files.

Both layouts hold the same keys (the benchmark ships identical data in both):

=============  ======  =======================================================
imu_gyr        (N,3)   rad/s, sensor frame
imu_acc        (N,3)   m/s^2 specific force, sensor frame
imu_mag        (N,3)   uT, sensor frame
opt_quat       (N,4)   optical reference, w first, sensor -> ENU (NaN where lost)
opt_pos        (N,3)   m, ENU (NaN where markers were lost)
movement       (N,)    1 for samples of the movement phase (error metrics)
sampling_rate  scalar  Hz (~285.7)
info           str     description (optional)
=============  ======  =======================================================

In HDF5 a key may be a dataset or a root attribute, and MATLAB-style transposed
``(3, N)`` arrays are accepted. NaN handling: the optical reference may hold NaN rows
(kept; the metrics skip them); the IMU channels must be complete -- a NaN there means a
damaged file and raises :class:`~margnet.core.errors.DataError`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from margnet.core.errors import DataError
from margnet.core.records import MargRecord
from margnet.io.generic import check_marg
from margnet.io.h5 import h5_open
from margnet.io.limits import PlausibilityLimits, resolve_limits

SUFFIXES = (".mat", ".hdf5", ".h5")
_KEYS = ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "opt_pos", "movement", "sampling_rate")


@dataclass
class BroadTrial:
    """One BROAD trial: IMU record plus optical ground truth."""

    name: str
    marg: MargRecord
    opt_quat: np.ndarray  # (N,4) sensor -> ENU, may hold NaN rows
    opt_pos: np.ndarray  # (N,3) m, ENU, may hold NaN rows
    movement: np.ndarray  # (N,) bool
    info: str = ""

    @property
    def rate_hz(self) -> float:
        return self.marg.rate_hz


def _load_mat(path: Path) -> dict:
    import scipy.io as sio

    try:
        d = sio.loadmat(path, squeeze_me=True)
    except NotImplementedError:
        raise DataError("MATLAB v7.3 file: save it as v5 (-v7) or use the .hdf5 layout", path) from None
    except Exception as e:  # scipy's parser raises many types (MatReadError, IndexError, ...) on damage
        raise DataError(f"not a readable MATLAB file ({_first_line(e)})", path) from None
    return {k: v for k, v in d.items() if not k.startswith("__")}


def _first_line(e: Exception) -> str:
    text = str(e).strip().splitlines()
    return (text[0][:120] if text else type(e).__name__)


def _load_h5(path: Path) -> dict:
    out = {}
    with h5_open(path, "BROAD trial") as f:
        for k in (*_KEYS, "info"):
            if k in f:
                out[k] = f[k][()]
            elif k in f.attrs:
                out[k] = f.attrs[k]
    return out


def _vec(d: dict, key: str, width: int, path: Path) -> np.ndarray:
    if key not in d:
        raise DataError(f"missing '{key}'", path)
    try:
        a = np.asarray(d[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(f"'{key}' is not numeric", path) from None
    if a.ndim == 2 and a.shape[0] == width and a.shape[1] != width:
        a = a.T  # MATLAB-style HDF5 stores (width, N)
    if a.ndim != 2 or a.shape[1] != width:
        raise DataError(f"'{key}' has shape {a.shape}, expected (N, {width})", path)
    return np.ascontiguousarray(a)


def read_broad(path: str | Path, *, limits: PlausibilityLimits | None = None, spikes: str | None = None) -> BroadTrial:
    """Read one BROAD trial (``.mat`` or ``.hdf5``).

    ``limits`` / ``spikes``: per-sample plausibility limits of the IMU channels and the spike
    mode (:mod:`margnet.io.limits`; default: out-of-range samples are errors).

    Raises
    ------
    DataError
        Missing file or key, wrong shapes, non-positive rate, NaN in the IMU channels, an IMU
        sample beyond the plausibility limits, or a reference that is not unit-norm where finite.
    """
    lim = resolve_limits(limits, spikes)
    p = Path(path)
    if not p.is_file():
        raise DataError("BROAD trial not found", p)
    d = _load_mat(p) if p.suffix.lower() == ".mat" else _load_h5(p)
    gyr, acc, mag = (_vec(d, k, 3, p) for k in ("imu_gyr", "imu_acc", "imu_mag"))
    quat, pos = _vec(d, "opt_quat", 4, p), _vec(d, "opt_pos", 3, p)
    n = gyr.shape[0]
    for k, a in (("imu_acc", acc), ("imu_mag", mag), ("opt_quat", quat), ("opt_pos", pos)):
        if a.shape[0] != n:
            raise DataError(f"'{k}' has {a.shape[0]} samples, imu_gyr has {n}", p)
    if n < 2:
        raise DataError(f"holds {n} samples", p)
    if "movement" not in d:
        raise DataError("missing 'movement'", p)
    mv = np.asarray(d["movement"]).reshape(-1)
    if mv.shape != (n,):
        raise DataError(f"'movement' has {mv.size} samples, imu_gyr has {n}", p)
    if not np.all(np.isin(mv, (0, 1))):
        raise DataError("'movement' must hold only 0 and 1", p)
    if "sampling_rate" not in d:
        raise DataError("missing 'sampling_rate'", p)
    try:
        rate = float(np.asarray(d["sampling_rate"]).reshape(-1)[0])
    except (TypeError, ValueError, IndexError):
        raise DataError("'sampling_rate' is not a number", p) from None
    if not (np.isfinite(rate) and rate > 0):
        raise DataError(f"'sampling_rate' must be positive, got {rate}", p)
    for k, a in (("imu_gyr", gyr), ("imu_acc", acc), ("imu_mag", mag)):
        bad = ~np.all(np.isfinite(a), axis=1)
        if bad.any():
            raise DataError(f"'{k}' holds {int(bad.sum())} non-finite samples (first at {int(np.argmax(bad))})", p)
    fin = np.all(np.isfinite(quat), axis=1)
    if fin.any() and np.max(np.abs(np.linalg.norm(quat[fin], axis=1) - 1.0)) > 1e-3:
        raise DataError("'opt_quat' is not unit-norm (expected w, x, y, z unit quaternions)", p)
    # sanity check of units: specific force at rest is ~9.8 m/s^2, not ~1 (g) or ~9800 (mm/s^2)
    med = float(np.median(np.linalg.norm(acc, axis=1)))
    if not 5.0 < med < 20.0:
        raise DataError(f"'imu_acc' median norm is {med:.3g}, expected ~9.8 m/s^2 (wrong unit?)", p)
    info = d.get("info", "")
    if isinstance(info, bytes):
        info = info.decode("utf-8", "replace")
    marg = MargRecord(t_s=np.arange(n) / rate, acc_mps2=acc, gyr_rads=gyr, mag_uT=mag, rate_hz=rate, source=str(p))
    # the checks every reader shares: unit plausibility (gyro vs magnetometer rotation too), per-sample limits
    check_marg(marg, p, {"time": "sampling_rate", "acc": "imu_acc", "gyr": "imu_gyr", "mag": "imu_mag"}, limits=lim)
    return BroadTrial(name=p.stem, marg=marg, opt_quat=quat, opt_pos=pos, movement=mv.astype(bool),
                      info=str(info))


def list_broad_trials(folder: str | Path) -> list[Path]:
    """BROAD trial files in ``folder`` (sorted; ``reference_*`` result files excluded).

    Raises
    ------
    DataError
        If the folder is missing or holds no trial file.
    """
    d = Path(folder)
    if not d.is_dir():
        raise DataError("BROAD data folder not found", d)
    files = sorted(f for f in d.iterdir() if f.suffix.lower() in SUFFIXES and f.is_file()
                   and not f.name.startswith(("reference_", "results_", ".")))
    if not files:
        raise DataError(f"no BROAD trial files ({', '.join(SUFFIXES)}) in the folder", d)
    return files


def read_reference_results(path: str | Path) -> dict:
    """The benchmark's published per-trial results (``reference_madgwick_per_trial.mat``).

    Returns
    -------
    dict
        ``{"param_names": [...], "params": {name: grid}, "trials": {trial: {"total": array,
        "heading": array, "inclination": array}}}`` with the errors (deg) over the grid.
    """
    import scipy.io as sio

    p = Path(path)
    if not p.is_file():
        raise DataError("reference results not found", p)
    try:
        r = sio.loadmat(p, squeeze_me=True)
    except Exception as e:  # see _load_mat
        raise DataError(f"not a readable MATLAB file ({_first_line(e)})", p) from None
    try:
        names = r["param_names"]
        names = [str(names)] if isinstance(names, str) else [str(n) for n in np.atleast_1d(names)]
        params = {n: np.atleast_1d(r["param_values"][n].item()) for n in names}
        trials = {}
        for field in r["total_rmse_deg"].dtype.names:
            trial = field.removeprefix("trial_")
            trials[trial] = {m: np.asarray(r[f"{m}_rmse_deg"][field].item(), dtype=float)
                             for m in ("total", "heading", "inclination")}
    except (KeyError, ValueError, TypeError, AttributeError) as e:
        raise DataError(f"not a BROAD results file ({e})", p) from None
    return {"param_names": names, "params": params, "trials": trials}
