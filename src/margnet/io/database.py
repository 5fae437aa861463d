"""The simulated MARG database (sim -> dataset): one HDF5 file, one group per scenario.

Layout (docs/ARCHITECTURE.md)::

    /                  attrs: format="margnet-database/1", config (JSON), seed, code_version,
                              rate_hz, gravity_mps2, earth_field_uT (JSON, world ENU),
                              n_scenarios, duration_s
    /scenarios/<name>  attrs: kind, duration_s, seed, meta (JSON), tracking_rms (JSON)
        t_s, truth/{pos_m, vel_mps, acc_mps2, quat_wxyz, gyr_rads, sf_mps2, mag_uT, joints},
        sensors/{acc_mps2, gyr_rads, mag_uT, baro_m}

Every dataset is float64 and carries a ``unit`` attribute. Scenario names are
``"000_<kind>"``, ``"001_<kind>"``, ... so the HDF5 (alphabetical) group order is the
generation order. Files are written atomically and hold no timestamps, so the same
scenarios give the same bytes.

:class:`DatabaseWriter` streams scenarios into the file one at a time (a paper-scale
database is too large to hold in memory at once; its size is in docs/sim.md);
:func:`write_database` is the one-call form.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import DataError
from margnet.core.frames import GRAVITY_MPS2
from margnet.core.provenance import code_version
from margnet.core.records import MargRecord, Scenario, TruthRecord
from margnet.io.h5 import get_json_attr, h5_create, h5_open, put, put_json_attr, require
from margnet.io.limits import PlausibilityLimits

FORMAT = "margnet-database/1"
_LIM = PlausibilityLimits()
#: per-sample plausible ranges of a loaded scenario (the readers' defaults: sensor full scales with a
#: margin): dataset -> (low, high, what the range stands for); a value beyond them is a damaged file
PLAUSIBLE: dict[str, tuple[float, float, str]] = {
    **{k: (-_LIM.acc_mps2, _LIM.acc_mps2, "2 x a 16 g sensor's full scale")
       for k in ("sensors/acc_mps2", "truth/acc_mps2", "truth/sf_mps2")},
    **{k: (-_LIM.gyr_rads, _LIM.gyr_rads, "1.5 x a 4000 deg/s gyro's full scale")
       for k in ("sensors/gyr_rads", "truth/gyr_rads")},
    **{k: (-_LIM.mag_uT, _LIM.mag_uT, "100 x the Earth field") for k in ("sensors/mag_uT", "truth/mag_uT")},
    "sensors/baro_m": (_LIM.baro_min_m, _LIM.baro_max_m, "a barometer's plausible altitudes"),
}

#: dataset path -> (record attribute, columns or 0 for a vector, unit)
TRUTH_FIELDS: dict[str, tuple[str, int, str]] = {
    "truth/pos_m": ("pos_m", 3, "m"),
    "truth/vel_mps": ("vel_mps", 3, "m/s"),
    "truth/acc_mps2": ("acc_mps2", 3, "m/s2"),
    "truth/quat_wxyz": ("quat_wxyz", 4, "1"),
    "truth/gyr_rads": ("gyr_rads", 3, "rad/s"),
    "truth/sf_mps2": ("sf_mps2", 3, "m/s2"),
    "truth/mag_uT": ("mag_uT", 3, "uT"),
    "truth/joints": ("joints", 6, "m,m,m,rad,rad,rad"),
}
SENSOR_FIELDS: dict[str, tuple[str, int, str]] = {
    "sensors/acc_mps2": ("acc_mps2", 3, "m/s2"),
    "sensors/gyr_rads": ("gyr_rads", 3, "rad/s"),
    "sensors/mag_uT": ("mag_uT", 3, "uT"),
    "sensors/baro_m": ("baro_m", 0, "m"),
}


def _config_json(config) -> Any:
    if config is None:
        return {}
    if isinstance(config, dict):
        return config
    return to_dict(config)


class DatabaseWriter:
    """Write a database scenario by scenario (context manager).

    Parameters
    ----------
    path : str or Path
        Output file; it appears under its final name only when the ``with`` block
        ends without an exception.
    config : dict or config dataclass
        Full generation config, stored as JSON in the ``config`` attribute.
    seed : int or None
        Master seed of the run.
    rate_hz : float
        Raw sample rate (Hz) every scenario must have.
    earth_field_uT : array_like (3,)
        Undisturbed Earth field in world ENU (uT), for filters that need a reference.
    gravity_mps2 : float
        Gravity magnitude used by the simulation (m/s^2).
    """

    def __init__(self, path: str | Path, config=None, seed: int | None = None, *, rate_hz: float = 1000.0,
                 earth_field_uT=(0.0, 0.0, 0.0), gravity_mps2: float = GRAVITY_MPS2):
        self.path = Path(path)
        self.config = _config_json(config)
        self.seed = seed
        self.rate_hz = float(rate_hz)
        self.earth_field_uT = [float(v) for v in np.asarray(earth_field_uT, dtype=float).reshape(3)]
        self.gravity_mps2 = float(gravity_mps2)
        self._cm = None
        self._f: h5py.File | None = None
        self._names: list[str] = []
        self._duration = 0.0

    def __enter__(self) -> DatabaseWriter:
        if self.rate_hz <= 0 or not np.isfinite(self.rate_hz):
            raise DataError(f"rate_hz must be positive, got {self.rate_hz}", self.path)
        self._cm = h5_create(self.path)
        self._f = self._cm.__enter__()
        f = self._f
        f.attrs["format"] = FORMAT
        f.attrs["code_version"] = code_version()
        f.attrs["seed"] = -1 if self.seed is None else int(self.seed)
        f.attrs["rate_hz"] = self.rate_hz
        f.attrs["gravity_mps2"] = self.gravity_mps2
        put_json_attr(f, "config", self.config)
        put_json_attr(f, "earth_field_uT", self.earth_field_uT)
        f.create_group("scenarios")
        return self

    def add(self, sc: Scenario) -> str:
        """Validate and append one scenario; returns its group name."""
        if self._f is None:
            raise RuntimeError("DatabaseWriter.add() outside its 'with' block")
        name = sc.name
        if not name or "/" in name:
            raise DataError(f"invalid scenario name {name!r}", self.path)
        if name in self._names:
            raise DataError(f"duplicate scenario name {name!r}", self.path)
        if self._names and name < self._names[-1]:
            # HDF5 lists groups alphabetically: names must sort in generation order
            raise DataError(f"scenario {name!r} sorts before {self._names[-1]!r}; use '000_<kind>' names",
                            self.path)
        arrays = _scenario_arrays(sc, self.rate_hz, self.path)
        g = self._f["scenarios"].create_group(name)
        n = arrays["t_s"].shape[0]
        duration = n / self.rate_hz
        meta = dict(sc.meta)
        tracking = meta.pop("tracking_rms", {})
        seed = meta.pop("seed", -1)
        g.attrs["kind"] = sc.kind
        g.attrs["duration_s"] = float(duration)
        g.attrs["seed"] = int(seed)
        put_json_attr(g, "meta", meta)
        put_json_attr(g, "tracking_rms", tracking)
        put(g, "t_s", arrays["t_s"], unit="s")
        for key, (_attr, _c, unit) in {**TRUTH_FIELDS, **SENSOR_FIELDS}.items():
            put(g, key, arrays[key], unit=unit)
        self._names.append(name)
        self._duration += duration
        return name

    def __exit__(self, exc_type, exc, tb):
        f, cm = self._f, self._cm
        self._f = self._cm = None
        if exc_type is None and not self._names:
            exc = DataError("no scenarios to write", self.path)
            exc_type, tb = DataError, None
        if exc_type is None:
            f.attrs["n_scenarios"] = len(self._names)
            f.attrs["duration_s"] = float(self._duration)
        # h5_create's exit removes the temporary file when given an exception
        cm.__exit__(exc_type, exc, tb)
        if exc_type is not None and tb is None:
            raise exc
        return False


def _scenario_arrays(sc: Scenario, rate_hz: float, path) -> dict[str, np.ndarray]:
    """Check shapes / finiteness of a scenario and return its datasets by path."""
    tr, mg = sc.truth, sc.marg
    t = np.asarray(tr.t_s, dtype=np.float64)
    n = t.shape[0]
    where = f"scenario {sc.name!r}"
    if t.ndim != 1 or n < 2:
        raise DataError(f"{where}: t_s must be a vector of >= 2 samples", path)
    if not np.all(np.diff(t) > 0):
        raise DataError(f"{where}: time is not strictly increasing", path)
    for rec, label in ((tr, "truth"), (mg, "sensors")):
        if abs(float(rec.rate_hz) - rate_hz) > 1e-9 * rate_hz:
            raise DataError(f"{where}: {label} rate {rec.rate_hz} Hz differs from the database's {rate_hz} Hz", path)
    out = {"t_s": t}
    if mg.mag_uT is None or mg.baro_m is None:
        raise DataError(f"{where}: simulated scenarios need magnetometer and barometer channels", path)
    for fields, rec in ((TRUTH_FIELDS, tr), (SENSOR_FIELDS, mg)):
        for key, (attr, cols, _unit) in fields.items():
            a = np.asarray(getattr(rec, attr), dtype=np.float64)
            want = (n,) if cols == 0 else (n, cols)
            if a.shape != want:
                raise DataError(f"{where}: {key} has shape {a.shape}, expected {want}", path)
            if not np.all(np.isfinite(a)):
                raise DataError(f"{where}: {key} holds non-finite values", path)
            out[key] = a
    return out


def write_database(path: str | Path, scenarios: Iterable[Scenario], config=None, seed: int | None = None,
                   **kwargs) -> Path:
    """Write ``scenarios`` (in order) to ``path`` atomically; keyword args go to :class:`DatabaseWriter`."""
    with DatabaseWriter(path, config, seed, **kwargs) as w:
        for sc in scenarios:
            w.add(sc)
    return Path(path)


class Database:
    """Read access to a database file (use :func:`open_database`)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._f = h5_open(self.path, "database")
        try:
            fmt = self._f.attrs.get("format")
            if isinstance(fmt, bytes):
                fmt = fmt.decode()
            if fmt != FORMAT:
                raise DataError(f"not a margnet database (format {fmt!r}, expected {FORMAT!r})", self.path)
            if "scenarios" not in self._f or len(self._f["scenarios"]) == 0:
                raise DataError("holds no scenarios", self.path)
            self._attrs = self._read_attrs()
        except BaseException:
            self._f.close()
            raise
        self.names: list[str] = sorted(self._f["scenarios"].keys())

    def _read_attrs(self) -> dict[str, Any]:
        a = self._f.attrs
        try:
            return {
                "format": FORMAT,
                "config": get_json_attr(self._f, "config", {}),
                "seed": int(a["seed"]),
                "code_version": str(a["code_version"]),
                "rate_hz": _positive_rate(a["rate_hz"]),
                "gravity_mps2": float(a["gravity_mps2"]),
                "earth_field_uT": get_json_attr(self._f, "earth_field_uT"),
                "n_scenarios": int(a.get("n_scenarios", len(self._f["scenarios"]))),
                "duration_s": float(a.get("duration_s", np.nan)),
            }
        except (KeyError, ValueError, TypeError, json.JSONDecodeError) as e:
            raise DataError(f"corrupt database header ({type(e).__name__}: {e})", self.path) from None

    @property
    def attrs(self) -> dict[str, Any]:
        """File attributes: config (dict), seed, code_version, rate_hz, gravity_mps2, earth_field_uT, ..."""
        return dict(self._attrs)

    @property
    def rate_hz(self) -> float:
        return self._attrs["rate_hz"]

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __contains__(self, name: str) -> bool:
        return name in self.names

    def _group(self, name: str) -> h5py.Group:
        if name not in self.names:
            shown = ", ".join(self.names[:5]) + (", ..." if len(self.names) > 5 else "")
            raise DataError(f"no scenario {name!r} (has {len(self.names)}: {shown})", self.path)
        return self._f["scenarios"][name]

    def kind(self, name: str) -> str:
        """Scenario class name (e.g. ``"random"``)."""
        return str(self._group(name).attrs["kind"])

    def meta(self, name: str) -> dict[str, Any]:
        """Scenario attributes without loading arrays: kind, duration_s, seed, meta, tracking_rms."""
        g = self._group(name)
        return {"kind": str(g.attrs["kind"]), "duration_s": float(g.attrs["duration_s"]),
                "seed": int(g.attrs["seed"]), "meta": get_json_attr(g, "meta", {}),
                "tracking_rms": get_json_attr(g, "tracking_rms", {})}

    def array(self, name: str, key: str) -> np.ndarray:
        """One dataset of a scenario (e.g. ``"truth/acc_mps2"``), checked for NaN/inf."""
        a = require(self._group(name), key, self.path)[()]
        if not np.all(np.isfinite(a)):
            raise DataError(f"scenario {name!r}: {key} holds non-finite values", self.path)
        return a

    def load(self, name: str) -> Scenario:
        """Full scenario (truth + sensors) as a :class:`~margnet.core.records.Scenario`."""
        g = self._group(name)
        rate = self.rate_hz
        t = self.array(name, "t_s")
        n = t.shape[0]
        vals: dict[str, np.ndarray] = {}
        for key, (_attr, cols, _unit) in {**TRUTH_FIELDS, **SENSOR_FIELDS}.items():
            a = self.array(name, key)
            want = (n,) if cols == 0 else (n, cols)
            if a.shape != want:
                raise DataError(f"scenario {name!r}: {key} has shape {a.shape}, expected {want}", self.path)
            if key in PLAUSIBLE:
                self._check_plausible(name, key, a, t)
            vals[key] = a
        truth = TruthRecord(t_s=t, rate_hz=rate, **{attr: vals[k] for k, (attr, _c, _u) in TRUTH_FIELDS.items()})
        marg = MargRecord(t_s=t, rate_hz=rate, source=f"{self.path}#{name}",
                          **{attr: vals[k] for k, (attr, _c, _u) in SENSOR_FIELDS.items()})
        m = self.meta(name)
        meta = dict(m["meta"])
        meta.update(seed=m["seed"], tracking_rms=m["tracking_rms"], duration_s=m["duration_s"])
        return Scenario(name=name, kind=str(g.attrs["kind"]), truth=truth, marg=marg, meta=meta)

    def _check_plausible(self, name: str, key: str, a: np.ndarray, t: np.ndarray) -> None:
        lo, hi, why = PLAUSIBLE[key]
        bad = (a < lo) | (a > hi)
        if bad.any():
            idx = np.argwhere(bad)[0]
            i = int(idx[0])
            at = f"{key}[{i}, {int(idx[1])}]" if a.ndim == 2 else f"{key}[{i}]"
            unit = {**TRUTH_FIELDS, **SENSOR_FIELDS}[key][2]
            rng = f"±{hi:.4g}" if lo == -hi else f"{lo:g}..{hi:g}"
            n_bad = int((bad.any(axis=1) if a.ndim == 2 else bad).sum())
            raise DataError(f"scenario {name!r}: {at} = {float(a[tuple(idx)]):.4g} {unit} (t = {float(t[i]):.6g} s) "
                            f"is outside the plausible range {rng} {unit} ({why}); {n_bad} such sample"
                            f"{'s' if n_bad != 1 else ''}: a damaged database", self.path)

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> Database:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _positive_rate(v) -> float:
    r = float(v)
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"rate_hz must be a positive rate, got {r!r}")
    return r


def open_database(path: str | Path) -> Database:
    """Open a database written by :func:`write_database` (a DataError if it is not one)."""
    return Database(path)
