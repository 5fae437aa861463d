"""Trajectory files (rough -> sim): desired bench motion as HDF5.

Layout::

    /            attrs: format="margnet-trajectories/1", config (JSON), code_version, source
    /trajectories/<name>   attrs: kind, rate_hz, meta (JSON)
        t_s (N,)  q_d (N,6)  qd_d (N,6)  qdd_d (N,6)

``q_d`` columns are ``[x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad]`` (world ENU,
ZYX Euler, unwrapped); see :class:`margnet.core.records.Trajectory`.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from margnet.core.errors import DataError
from margnet.core.provenance import code_version
from margnet.core.records import Trajectory
from margnet.io.h5 import get_json_attr, h5_create, h5_open, put, put_json_attr, require
from margnet.io.limits import PlausibilityLimits

FORMAT = "margnet-trajectories/1"
_LIM = PlausibilityLimits()
#: largest plausible |value| of the desired motion, (translation, rotation) per array: 1000 km and
#: 10^6 rad (unwrapped angles), 1000 m/s and the gyro limit, the accelerometer limit and 10^5 rad/s^2
PLAUSIBLE = {"q_d": ((1e6, "m"), (1e6, "rad")), "qd_d": ((1e3, "m/s"), (_LIM.gyr_rads, "rad/s")),
             "qdd_d": ((_LIM.acc_mps2, "m/s2"), (1e5, "rad/s2"))}
_UNITS = {"t_s": "s", "q_d": "m,m,m,rad,rad,rad", "qd_d": "m/s,m/s,m/s,rad/s,rad/s,rad/s",
          "qdd_d": "m/s2,m/s2,m/s2,rad/s2,rad/s2,rad/s2"}


def write_trajectories(path: str | Path, trajs: Iterable[Trajectory], config: dict | None = None,
                       source: str = "") -> Path:
    """Write trajectories to ``path`` atomically; returns the path."""
    trajs = list(trajs)
    if not trajs:
        raise DataError("no trajectories to write", path)
    with h5_create(path) as f:
        f.attrs["format"] = FORMAT
        f.attrs["code_version"] = code_version()
        f.attrs["source"] = source
        put_json_attr(f, "config", config or {})
        root = f.create_group("trajectories")
        for tr in trajs:
            _validate(tr, path)
            g = root.create_group(tr.name)
            g.attrs["kind"] = tr.kind
            g.attrs["rate_hz"] = float(tr.rate_hz)
            put_json_attr(g, "meta", tr.meta)
            for key in ("t_s", "q_d", "qd_d", "qdd_d"):
                put(g, key, np.asarray(getattr(tr, key), dtype=np.float64), unit=_UNITS[key])
    return Path(path)


def read_trajectories(path: str | Path) -> list[Trajectory]:
    """Read every trajectory of a file written by :func:`write_trajectories`."""
    with h5_open(path, "trajectory file") as f:
        if f.attrs.get("format") != FORMAT:
            raise DataError(f"not a margnet trajectory file (format {f.attrs.get('format')!r}, "
                            f"expected {FORMAT!r})", path)
        if "trajectories" not in f or len(f["trajectories"]) == 0:
            raise DataError("holds no trajectories", path)
        out = []
        for name, g in f["trajectories"].items():
            try:
                rate = float(g.attrs["rate_hz"])
            except (KeyError, TypeError, ValueError):
                raise DataError(f"trajectory {name!r}: attribute 'rate_hz' is missing or not a number", path) from None
            tr = Trajectory(
                name=name, kind=str(g.attrs.get("kind", "")), rate_hz=rate,
                t_s=require(g, "t_s", path)[()], q_d=require(g, "q_d", path)[()],
                qd_d=require(g, "qd_d", path)[()], qdd_d=require(g, "qdd_d", path)[()],
                meta=get_json_attr(g, "meta", {}),
            )
            _validate(tr, path)
            out.append(tr)
    return out


def _validate(tr: Trajectory, path) -> None:
    n = tr.t_s.shape[0] if np.ndim(tr.t_s) == 1 else 0
    if not (np.isfinite(tr.rate_hz) and tr.rate_hz > 0):
        raise DataError(f"trajectory {tr.name!r}: rate_hz must be a positive rate, got {tr.rate_hz!r}", path)
    for key in ("q_d", "qd_d", "qdd_d"):
        a = np.asarray(getattr(tr, key))
        if a.shape != (n, 6):
            raise DataError(f"trajectory {tr.name!r}: {key} has shape {a.shape}, expected ({n}, 6)", path)
        if not np.all(np.isfinite(a)):
            raise DataError(f"trajectory {tr.name!r}: {key} holds non-finite values", path)
        for cols, (lim, unit) in zip(((0, 1, 2), (3, 4, 5)), PLAUSIBLE[key], strict=True):
            over = np.abs(a[:, cols]) > lim
            if over.any():
                i, j = (int(x) for x in np.argwhere(over)[0])
                c = cols[j]
                raise DataError(f"trajectory {tr.name!r}: {key}[{i}, {c}] = {a[i, c]:.4g} {unit} is outside the "
                                f"plausible range ±{lim:.4g} {unit}", path)
    if n < 2 or np.any(np.diff(tr.t_s) <= 0):
        raise DataError(f"trajectory {tr.name!r}: time is not strictly increasing", path)
