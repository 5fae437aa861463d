"""Validation of a model on BROAD's real recordings with optical ground truth (``margnet validate broad``).

Per trial (every file of the folder with a movement phase, or a chosen subset):

* channels the model needs and the baselines' (EKFa, GRDa, VQFa) at the model's NN rate, the
  model's dataset way (:mod:`margnet.real.inputs`, :func:`margnet.real.broadset.broad_scenario`);
* truth: the optical acceleration (:mod:`margnet.real.optical`); samples count where the truth is
  valid and the trial is in its movement phase;
* ``r``: Pearson r (X, Y, Z, A) of every method against the truth *in the truth's band*: each
  estimate goes through the same FIR ``g`` that the Savitzky-Golay differentiation applies to
  the optical position (:func:`margnet.real.optical.band_limit`, -3 dB at 9.9 Hz at 100 Hz), so
  estimator noise above the band the optics can resolve does not count against it;
  ``r_raw`` is the same without that filter;
* ``pos_err_5s`` / ``pos_err_10s``: windows start every ``window_step_s`` inside the movement
  phase where the truth is valid at the start and at both horizons; each method's (unfiltered)
  acceleration is integrated twice (trapezoid, :func:`margnet.metrics.integration.double_integrate`)
  from the optical position and velocity at the start; the error is ``|p_est - p_opt|`` per axis
  at the horizon, median over windows (Table 7's statistic). ``integration_floor`` does the
  same with the optical acceleration itself (the error of the scheme and of the truth).

Overall: r over the valid movement samples of all trials concatenated (as the paper's r over
a split), position errors the median over the windows of all trials pooled. ``overall`` also holds
the rows of ``margnet evaluate`` / ``validate flights``: ``overall["model"]`` gains ``pos_err_m``
(``{"5", "10", "15"}``: median error over ``row_windows`` x trials seeded windows of 15 s inside the
valid movement runs, :func:`margnet.metrics.evaluate.rows_for`, every method on the same windows) and
``overall["baselines"]`` = ``{name: ROW}`` for the baselines and their ``+bias`` variants
(:func:`margnet.features.bias.correct_channels`), ``ROW = {"r", "r_raw", "pos_err_m"}``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import DataError
from margnet.core.provenance import code_version
from margnet.features import channels as ch
from margnet.features.bias import BaroConfig, BiasConfig, correct_channels
from margnet.io.broad import list_broad_trials, read_broad
from margnet.io.h5 import get_json_attr, h5_open
from margnet.metrics.correlation import r_xyza
from margnet.metrics.evaluate import horizon_key, rows_for
from margnet.metrics.integration import WindowConfig, double_integrate
from margnet.nn import Estimator
from margnet.real.broadset import BroadDatasetConfig, broad_scenario, resolve_trials, segments, trial_kind
from margnet.real.inputs import model_dataset_config, model_tokens, predict_arrays
from margnet.real.optical import OpticalConfig, band_limit

BASELINES = ("EKFa", "GRDa", "VQFa")


@dataclass
class ValidateConfig:
    """Scoring settings (s; horizons of the position errors)."""

    optical: OpticalConfig = field(default_factory=OpticalConfig)
    horizons_s: tuple[float, ...] = (5.0, 10.0)
    window_step_s: float = 1.0
    baselines: list[str] = field(default_factory=lambda: list(BASELINES))
    row_horizons_s: tuple[float, ...] = (5.0, 10.0, 15.0)
    row_windows: int = 100

    def __post_init__(self):
        if not self.horizons_s or any(h <= 0 for h in self.horizons_s):
            raise ValueError("horizons_s must be positive")
        if not self.window_step_s > 0:
            raise ValueError("window_step_s must be positive")
        bad = [b for b in self.baselines if b not in BASELINES]
        if bad:
            raise ValueError(f"unknown baseline {bad[0]!r} (valid: {', '.join(BASELINES)})")


def bias_handled(chans: dict[str, np.ndarray], token: str, rate_hz: float, bias: BiasConfig,
                 baro: BaroConfig | None) -> np.ndarray:
    """:func:`~margnet.features.bias.correct_channels` of any filter acceleration token (6-axis ones included)."""
    return correct_channels(chans, token, rate_hz, bias, baro)


def rows_in_band(truth: dict[str, dict], est: dict[str, dict], band: dict[str, np.ndarray], y: np.ndarray,
                 wcfg: WindowConfig, horizons) -> tuple[dict[str, dict], int]:
    """ROW per method (:func:`~margnet.metrics.evaluate.rows_for`) with ``r`` of the band-limited ``band[m]``
    against ``y`` (the truth samples of ``truth``'s runs, in order) and ``r_raw`` of the estimate itself;
    a horizon no run is long enough for is None."""
    fit = [h for h in horizons if any(np.asarray(s["t_s"]).shape[0] > round(h * _rate(s)) for s in truth.values())]
    rows, n = ({}, 0)
    if fit:
        rows, n = rows_for(truth, est, WindowConfig(horizons_s=tuple(fit), n_windows=wcfg.n_windows, seed=wcfg.seed))
    out = {}
    for m in est:
        pe = rows[m]["pos_err_m"] if m in rows else {}
        raw = rows[m]["r"] if m in rows else r_xyza(y, np.concatenate([est[m][s] for s in truth]), m)
        out[m] = {"r": r_xyza(y, band[m], m), "r_raw": raw,
                  "pos_err_m": {horizon_key(h): pe.get(horizon_key(h)) for h in horizons}}
    return out, n


def _rate(sc) -> float:
    t = np.asarray(sc["t_s"])
    return 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 1.0


def hkey(h: float) -> str:
    """JSON key of a horizon: ``5.0 -> "pos_err_5s"``."""
    return f"pos_err_{h:g}s"


def window_starts(valid: np.ndarray, movement: np.ndarray, steps: list[int], stride: int) -> np.ndarray:
    """Start samples (every ``stride``) whose window lies in the movement phase with a valid truth at the ends."""
    n = valid.shape[0]
    H = max(steps)
    k = np.arange(0, max(0, n - H), max(1, int(stride)))
    ok = valid[k] & movement[k] & movement[k + H]
    for s in steps:
        ok &= valid[k + s]
    return k[ok]


def window_errors(t_s, acc, pos, vel, starts: np.ndarray, steps: list[int]) -> np.ndarray:
    """``|p_est - p_true|`` (W, len(steps), 3) of acceleration ``acc`` integrated from the true state at each start."""
    H = max(steps)
    if starts.size == 0:
        return np.zeros((0, len(steps), 3))
    idx = starts[:, None] + np.arange(H + 1)[None, :]
    tt = np.asarray(t_s, dtype=np.float64)[: H + 1] - float(t_s[0])
    _, p = double_integrate(tt, np.asarray(acc)[idx], np.asarray(vel)[starts], np.asarray(pos)[starts])
    st = np.asarray(steps)
    return np.abs(p[:, st, :] - np.asarray(pos)[starts[:, None] + st[None, :]])


def _medians(err: np.ndarray, horizons) -> dict[str, Any]:
    return {hkey(h): (np.median(err[:, i], axis=0).tolist() if err.shape[0] else None)
            for i, h in enumerate(horizons)}


def _r(y, est, name: str) -> dict[str, float] | None:
    try:
        return r_xyza(y, est, name)
    except DataError:  # too few samples or a constant series: r undefined, not a failure of the run
        return None


def model_trial_splits(est) -> dict[str, str]:
    """``trial -> split`` when the model was trained on a BROAD dataset file that is still readable."""
    path = (est.meta.get("dataset") or {}).get("path") if isinstance(est.meta.get("dataset"), dict) else None
    if not path or not Path(path).is_file():
        return {}
    try:
        with h5_open(path, "dataset file") as f:
            ts = get_json_attr(f, "trial_splits", {}) or {}
    except DataError:
        return {}
    return {t: s for s, lst in ts.items() for t in lst}


def validate_broad(model, data_dir, cfg: ValidateConfig | None = None, trials: list[str] | None = None,
                   unseen: bool = False, on_trial: Callable[[int, int, str], None] | None = None) -> dict[str, Any]:
    """Score ``model`` (an Estimator or a model path) and the baselines on BROAD trials; the JSON document.

    Parameters
    ----------
    model : Estimator or path of a model file
    data_dir : folder of BROAD-format ``.mat`` / ``.hdf5`` trials
    cfg : scoring settings
    trials : trial names or numbers (default: every trial with a movement phase)
    unseen : skip the trials the model was trained or early-stopped on (BROAD-trained models)

    Returns
    -------
    dict
        ``trials`` (name -> per-method ``{"r", "r_raw", "pos_err_5s", "pos_err_10s"}`` plus
        ``kind``, ``split``, ``samples``, ``windows``), ``overall`` (the same over all trials), and
        provenance (``model``, ``spec``, ``data``, ``dataset_config``, ``config``, ``code_version``).
    """
    cfg = cfg or ValidateConfig()
    t0 = time.perf_counter()
    est = model if isinstance(model, Estimator) else Estimator.load(model)
    dcfg, dinfo = model_dataset_config(est)
    toks = model_tokens(est)
    seen = model_trial_splits(est)
    files = resolve_trials(list_broad_trials(data_dir), list(trials or []))
    if unseen:
        files = [f for f in files if seen.get(f.stem) not in ("train", "validation")]
        if not files:
            raise DataError("every selected trial was used to train the model (--unseen)", data_dir)
    methods = ["model", *cfg.baselines]
    bcfg = BroadDatasetConfig(dataset=dcfg, optical=cfg.optical)
    doc: dict[str, Any] = {
        "model": str(est.path) if est.path else None, "spec": est.spec, "data": str(data_dir),
        "dataset_config": {"source": dinfo["source"], "config": to_dict(dcfg)}, "config": to_dict(cfg),
        "code_version": code_version(), "methods": methods, "trials": {}, "overall": {},
    }
    pooled_y, pooled, pooled_band = [], {m: [] for m in methods}, {m: [] for m in methods}
    pooled_err = {m: [] for m in [*methods, "integration_floor"]}
    bias, baro = BiasConfig(), BaroConfig()
    row_methods = [*methods, *(b + "+bias" for b in cfg.baselines)]
    row_truth: dict[str, dict] = {}
    row_est: dict[str, dict] = {m: {} for m in row_methods}
    row_band: dict[str, list] = {m: [] for m in row_methods}
    rate = None
    for i, f in enumerate(files):
        trial = read_broad(f)
        if not trial.movement.any():
            continue
        sc = broad_scenario(trial, bcfg, tokens=list(dict.fromkeys(
            toks + list(cfg.baselines) + [ch.quat_token(b) for b in cfg.baselines] + ["Acc", "Gyr"])))
        rate = sc["meta"]["rate_hz"]
        est_acc = {"model": predict_arrays(est, sc, f)}
        for b in cfg.baselines:
            est_acc[b] = sc[b]
        for b in cfg.baselines:
            est_acc[b + "+bias"] = bias_handled(sc, b, rate, bias, baro)
        y = sc["target"]
        mask = sc["valid"] & sc["movement"]
        steps = [round(h * rate) for h in cfg.horizons_s]
        starts = window_starts(sc["valid"], sc["movement"], steps, round(cfg.window_step_s * rate))
        entry: dict[str, Any] = {"kind": trial_kind(trial.name), "split": seen.get(trial.name),
                                 "samples": int(mask.sum()), "windows": int(starts.size)}
        for m in methods:
            err = window_errors(sc["t_s"], est_acc[m], sc["pos_m"], sc["vel_mps"], starts, steps)
            band = band_limit(est_acc[m], rate, cfg.optical)[mask]
            raw = est_acc[m][mask]
            entry[m] = {"r": _r(y[mask], band, f"{trial.name} {m}"), "r_raw": _r(y[mask], raw, f"{trial.name} {m}"),
                        **_medians(err, cfg.horizons_s)}
            pooled[m].append(raw)
            pooled_band[m].append(band)
            pooled_err[m].append(err)
        err = window_errors(sc["t_s"], y, sc["pos_m"], sc["vel_mps"], starts, steps)
        entry["integration_floor"] = _medians(err, cfg.horizons_s)
        pooled_err["integration_floor"].append(err)
        pooled_y.append(y[mask])
        runs = segments(mask, 2)
        keep = np.zeros(mask.shape, dtype=bool)
        for k, (a, b) in enumerate(runs):
            keep[a:b] = True
            row_truth[f"{trial.name}#{k}"] = {"t_s": sc["t_s"][a:b], "pos_m": sc["pos_m"][a:b],
                                              "vel_mps": sc["vel_mps"][a:b], "target": y[a:b]}
            for m in row_methods:
                row_est[m][f"{trial.name}#{k}"] = est_acc[m][a:b]
        for m in row_methods:
            row_band[m].append(band_limit(est_acc[m], rate, cfg.optical)[keep])
        doc["trials"][trial.name] = entry
        if on_trial is not None:
            on_trial(i + 1, len(files), trial.name)
    if not doc["trials"]:
        raise DataError("no selected trial has a movement phase", data_dir)
    Y = np.concatenate(pooled_y)
    ov: dict[str, Any] = {"samples": int(Y.shape[0]), "trials": len(doc["trials"]),
                          "windows": int(sum(e["windows"] for e in doc["trials"].values()))}
    for m in methods:
        ov[m] = {"r": _r(Y, np.concatenate(pooled_band[m]), f"overall {m}"),
                 "r_raw": _r(Y, np.concatenate(pooled[m]), f"overall {m}"),
                 **_medians(np.concatenate(pooled_err[m]), cfg.horizons_s)}
    ov["integration_floor"] = _medians(np.concatenate(pooled_err["integration_floor"]), cfg.horizons_s)
    ykeep = np.concatenate([s["target"] for s in row_truth.values()])
    wcfg = WindowConfig(horizons_s=tuple(cfg.row_horizons_s), n_windows=cfg.row_windows * len(doc["trials"]))
    rows, n_rows = rows_in_band(row_truth, row_est, {m: np.concatenate(v) for m, v in row_band.items()}, ykeep,
                                wcfg, cfg.row_horizons_s)
    ov["model"]["pos_err_m"] = rows["model"]["pos_err_m"]
    ov["baselines"] = {m: rows[m] for m in row_methods if m != "model"}
    ov["row_windows"] = int(n_rows)
    doc["overall"] = ov
    doc["rate_hz"] = rate
    doc["wall_s"] = time.perf_counter() - t0
    return doc
