"""Gain tuning on simulated data: grid search minimising orientation RMSE against the truth.

``margnet filters tune --db DB`` loads every scenario of a database (``margnet simulate``),
decimates the noisy sensors exactly as the dataset stage does (:func:`margnet.features.imuf.decimate`
with the :class:`margnet.features.compute.ChannelConfig` defaults, 100 Hz), runs GRD over a grid of
``beta`` and the EKF over a grid of its noise standard deviations, and scores each setting
by the mean over scenarios of the RMS geodesic error (deg) against the true attitude taken
at the decimated instants *minus the anti-alias group delay* (so a constant filter delay
common to all gains does not enter the score). The first ``skip_s`` seconds of each
scenario (initial convergence) are left out. The winners are written as a ``FilterConfig``
TOML (load it with ``--config``) plus the full grid as JSON.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from margnet.core import frames
from margnet.core.config import to_dict
from margnet.core.errors import ConfigError, DataError
from margnet.features.compute import ChannelConfig
from margnet.features.imuf import block_end_indices, decimate, decimation_factor, group_delay_s
from margnet.filters import FilterConfig
from margnet.filters.common import check_gain
from margnet.filters.ekf import EKFConfig, run_ekf
from margnet.filters.grd import GRDConfig, run_grd
from margnet.filters.metrics import orientation_rmse_deg
from margnet.io.database import open_database


@dataclass
class TuneConfig:
    """Grid and evaluation settings of the tuning run (all lists must be non-empty, values > 0)."""

    rate_hz: float = 100.0
    skip_s: float = 1.0
    max_scenarios: int = 0  # 0: all
    beta: list[float] = field(default_factory=lambda: [0.005, 0.01, 0.02, 0.033, 0.05, 0.075, 0.1, 0.15, 0.2,
                                                       0.3, 0.5])
    gyro_noise: list[float] = field(default_factory=lambda: [0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0])
    bias_noise: list[float] = field(default_factory=lambda: [1e-6, 1e-5, 1e-4, 1e-3])
    acc_noise: list[float] = field(default_factory=lambda: [0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0])
    mag_noise: list[float] = field(default_factory=lambda: [0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0])

    def __post_init__(self):
        check_gain("tune.rate_hz", self.rate_hz, positive=True)
        check_gain("tune.skip_s", self.skip_s)
        if isinstance(self.max_scenarios, bool) or int(self.max_scenarios) != self.max_scenarios \
                or self.max_scenarios < 0:
            raise ConfigError(f"tune.max_scenarios must be an integer >= 0, got {self.max_scenarios!r}")
        for k in ("beta", "gyro_noise", "bias_noise", "acc_noise", "mag_noise"):
            vals = list(getattr(self, k))
            if not vals:
                raise ConfigError(f"tune.{k} must not be empty")
            setattr(self, k, [check_gain(f"tune.{k}", v, positive=True) for v in vals])


@dataclass
class _Case:
    name: str
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    q_true: np.ndarray
    rate_hz: float
    skip: int


def prepare_cases(db_path: str | Path, cfg: TuneConfig) -> list[_Case]:
    """Decimated sensors and delay-aligned truth of every scenario (see the module doc)."""
    dcfg = ChannelConfig()
    cases = []
    with open_database(db_path) as db:
        raw = db.rate_hz
        d = decimation_factor(raw, cfg.rate_hz)
        delay = group_delay_s(d, raw, dcfg.antialias, dcfg.butter_order, dcfg.butter_cutoff)
        names = db.names[: cfg.max_scenarios] if cfg.max_scenarios else db.names
        for name in names:
            sc = db.load(name)
            if sc.marg.mag_uT is None:
                raise DataError(f"scenario {name!r} has no magnetometer", db_path)
            n = sc.marg.n
            idx = block_end_indices(n, d)
            if idx.size < 3:
                continue

            def dec(x, d=d):
                return decimate(x, d, dcfg.antialias, dcfg.butter_order, dcfg.butter_cutoff)

            ti = np.clip(np.round(idx - delay * raw).astype(int), 0, n - 1)
            rate = raw / d
            cases.append(_Case(name, dec(sc.marg.gyr_rads), dec(sc.marg.acc_mps2), dec(sc.marg.mag_uT),
                               frames.quat_canonical(sc.truth.quat_wxyz[ti]), rate,
                               min(int(round(cfg.skip_s * rate)), idx.size - 2)))
    if not cases:
        raise DataError("no scenario long enough to tune on", db_path)
    return cases


def _score(cases: list[_Case], run: Callable[[_Case], np.ndarray]) -> tuple[float, list[float]]:
    per = []
    for c in cases:
        q = run(c)
        per.append(orientation_rmse_deg(q[c.skip:], c.q_true[c.skip:]))
    return float(np.mean(per)), per


def tune(db_path: str | Path, cfg: TuneConfig | None = None, progress: Callable[[str, int, int], None] | None = None):
    """Grid search; returns ``(FilterConfig with the best GRD and EKF gains, report dict)``.

    ``progress(stage, done, total)`` is called after each grid point.
    """
    cfg = cfg or TuneConfig()
    cases = prepare_cases(db_path, cfg)
    report: dict = {"db": str(db_path), "config": to_dict(cfg), "scenarios": [c.name for c in cases],
                    "rate_hz": cases[0].rate_hz, "metric": "mean over scenarios of RMS geodesic error (deg)"}
    grd_rows = []
    for i, beta in enumerate(cfg.beta):
        g = GRDConfig(beta=beta)
        mean, per = _score(cases, lambda c, g=g: run_grd(c.gyr, c.acc, c.mag, c.rate_hz, g))
        grd_rows.append({"beta": beta, "rmse_deg": mean, "per_scenario": per})
        if progress:
            progress("GRD", i + 1, len(cfg.beta))
    best_grd = min(grd_rows, key=lambda r: r["rmse_deg"])
    grid = list(itertools.product(cfg.gyro_noise, cfg.bias_noise, cfg.acc_noise, cfg.mag_noise))
    ekf_rows = []
    base = EKFConfig()
    for i, (sg, sb, sa, sm) in enumerate(grid):
        e = replace(base, gyro_noise=sg, bias_noise=sb, acc_noise=sa, mag_noise=sm)
        mean, per = _score(cases, lambda c, e=e: run_ekf(c.gyr, c.acc, c.mag, c.rate_hz, e))
        ekf_rows.append({"gyro_noise": sg, "bias_noise": sb, "acc_noise": sa, "mag_noise": sm, "rmse_deg": mean,
                         "per_scenario": per})
        if progress:
            progress("EKF", i + 1, len(grid))
    best_ekf = min(ekf_rows, key=lambda r: r["rmse_deg"])
    fc = FilterConfig(
        grd=GRDConfig(beta=best_grd["beta"]),
        ekf=replace(base, **{k: best_ekf[k] for k in ("gyro_noise", "bias_noise", "acc_noise", "mag_noise")}),
    )
    report["grd"] = {"best": {k: v for k, v in best_grd.items() if k != "per_scenario"}, "grid": grd_rows}
    report["ekf"] = {"best": {k: v for k, v in best_ekf.items() if k != "per_scenario"}, "grid": ekf_rows}
    # how much the defaults shipped in the code lose against the winners on this database
    report["defaults"] = {
        "grd": _score(cases, lambda c: run_grd(c.gyr, c.acc, c.mag, c.rate_hz, GRDConfig()))[0],
        "ekf": _score(cases, lambda c: run_ekf(c.gyr, c.acc, c.mag, c.rate_hz, EKFConfig()))[0],
    }
    for k, best in (("grd", best_grd), ("ekf", best_ekf)):
        if not math.isfinite(best["rmse_deg"]):
            raise DataError(f"tuning produced a non-finite {k.upper()} score", db_path)
    return fc, report


def config_toml(fc) -> str:
    """A ``FilterConfig`` as TOML text (tables ``[ekf]``, ``[grd]``, ``[vqf]``; None values omitted)."""
    lines = []
    for sect, d in to_dict(fc).items():
        lines.append(f"[{sect}]")
        for k, v in d.items():
            if v is None:
                continue
            if isinstance(v, bool):
                lines.append(f"{k} = {'true' if v else 'false'}")
            elif isinstance(v, (list, tuple)):
                lines.append(f"{k} = [{', '.join(repr(float(x)) for x in v)}]")
            else:
                lines.append(f"{k} = {v!r}")
        lines.append("")
    return "\n".join(lines)
