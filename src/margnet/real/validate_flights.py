"""``margnet validate flights``: a model and the filters on real flights with truth, ROW by ROW.

For every flight of a folder (:mod:`margnet.real.flights`: the quadrotor layout, logs with truth,
other layouts through a mapping file):

* channels the model's dataset way (:mod:`margnet.real.inputs`: NN rate, anti-alias, filters from
  the model file), over the whole flight, the 6-axis filters' heading set to the truth's where the
  truth is first valid (the initial state); the truth at the same instants;
* methods: the model; the baselines ``EKF6a``, ``GRD6a``, ``VQF6a`` (the 9-axis ``EKFa``, ``GRDa``,
  ``VQFa`` when every flight has a magnetometer) and their ``+bias`` variants (the default
  estimator's causal hover calibration, and baro fusion for Z where the flights have a barometer:
  :func:`margnet.features.bias.correct_channels`), every estimate computed over the whole flight;
* ``ROW`` as ``margnet evaluate`` (:func:`margnet.metrics.evaluate.rows_for`): position error per
  axis after 5 / 10 / 15 s, median over ``n_windows`` seeded windows inside the flight's valid span,
  every method integrated from the true state over the *same* windows; a horizon no valid run of a
  flight can hold is ``null``. ``r`` is computed in the truth's band: every estimate passes the same
  zero-phase low-pass at the truth's cutoff (:func:`margnet.real.gnss.band_limit`; none where the log
  gave its own acceleration) before the correlation over the valid samples; ``r_raw`` without it.
* ``overall``: r over all flights' valid samples, position errors over ``n_windows`` x flights windows
  drawn over all of them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import ConfigError, DataError
from margnet.core.provenance import code_version
from margnet.features import channels as ch
from margnet.features.bias import BaroConfig, BiasConfig
from margnet.metrics.evaluate import horizon_key
from margnet.metrics.integration import WindowConfig
from margnet.nn import Estimator
from margnet.real.broadset import segments
from margnet.real.flights import FlightsConfig, discover, flight_channels, read_source, select
from margnet.real.gnss import GnssConfig, band_limit
from margnet.real.inputs import model_dataset_config, model_tokens, predict_arrays
from margnet.real.validate import bias_handled, model_trial_splits, rows_in_band

BASELINES_6 = ("EKF6a", "GRD6a", "VQF6a")
BASELINES_9 = ("EKFa", "GRDa", "VQFa")
TRUTH_KEYS = ("t_s", "pos_m", "vel_mps", "target")


@dataclass
class FlightValidateConfig:
    """Scoring settings: truth (``gnss``), windows (per flight; overall ``n_windows`` x flights), bias rows."""

    gnss: GnssConfig = field(default_factory=GnssConfig)
    horizons_s: tuple[float, ...] = (5.0, 10.0, 15.0)
    n_windows: int = 100
    seed: int = 0
    bias_rows: bool = True

    def __post_init__(self):
        if not self.horizons_s or any(not h > 0 for h in self.horizons_s):
            raise ValueError("horizons_s must be positive")
        if self.n_windows < 1:
            raise ValueError("n_windows must be >= 1")


def _split_rows(rows: dict[str, dict]) -> dict[str, Any]:
    return {"model": rows["model"], "baselines": {m: r for m, r in rows.items() if m != "model"}}


def validate_flights(model, data, cfg: FlightValidateConfig | None = None, mapping=None,
                     flights: list[str] | None = None, unseen: bool = False,
                     on_flight: Callable[[int, int, str], None] | None = None) -> dict[str, Any]:
    """Score ``model`` (an estimator or a model file) and the filter baselines on the flights in ``data``.

    Returns
    -------
    dict
        ``{"flights": {name: {"model": ROW, "baselines": {...}, "samples", "windows", "split", "offset_s",
        "offset_r"}}, "overall": {"model": ROW, "baselines": {...}, "samples", "windows", "flights"}}`` plus
        provenance (``model``, ``spec``, ``data``, ``baselines``, ``band_hz``, ``dataset_config``,
        ``config``, ``code_version``, ``rate_hz``, ``wall_s``).

    Raises
    ------
    DataError
        A model whose inputs need a magnetometer (or a barometer) on flights without one, named.
    """
    cfg = cfg or FlightValidateConfig()
    t0 = time.perf_counter()
    est = model if hasattr(model, "predict") else Estimator.load(model)
    toks = model_tokens(est)
    dcfg, dinfo = model_dataset_config(est)
    found = discover([data], mapping)
    if any(f.kind == "broad" for f in found):
        raise ConfigError(f"{data}: a BROAD folder; use margnet validate broad")
    found = select(found, list(flights or []))
    seen = model_trial_splits(est)
    if unseen:
        found = [f for f in found if seen.get(f.name) not in ("train", "validation")]
        if not found:
            raise DataError("every selected flight was used to train the model (--unseen)", data)
    fcfg = FlightsConfig(dataset=dcfg, gnss=cfg.gnss)
    recs = [(f, *read_source(f, fcfg, mapping)) for f in found]
    for f, marg, _ in recs:
        for key, what, have in (("mag", "magnetometer", marg.mag_uT), ("baro", "barometer", marg.baro_m)):
            need = [t for t in toks if (ch.needs_mag(t) if key == "mag" else t == "Baro")]
            if need and have is None:
                hint = " (train a magnetometer-free model, on 6-axis channels such as AccGyrVQF6aIMUf)"
                raise DataError(f"missing channel {key!r}: the model's inputs {est.spec} need a {what} "
                                f"({', '.join(need)}), flight {f.name} has none" + (hint if key == "mag" else ""),
                                f.path)
    nine = all(m.mag_uT is not None for _, m, _ in recs)
    baselines = list(BASELINES_9 if nine else BASELINES_6)
    bias, baro = BiasConfig(), BaroConfig()
    want = list(dict.fromkeys(toks + baselines + [ch.quat_token(b) for b in baselines] + ["Acc", "Gyr"]))
    wcfg = WindowConfig(horizons_s=tuple(cfg.horizons_s), n_windows=cfg.n_windows, seed=cfg.seed)
    doc: dict[str, Any] = {"model": str(getattr(est, "path", "") or ""), "spec": est.spec, "data": str(data),
                           "mapping": None if mapping is None else str(mapping), "baselines": baselines,
                           "dataset_config": {"source": dinfo["source"], "config": to_dict(dcfg)},
                           "config": to_dict(cfg), "code_version": code_version(), "flights": {}}
    pool_truth: dict[str, dict] = {}
    pool_est: dict[str, dict] = {}
    pool_band: dict[str, list] = {}
    pool_y, bands, rate = [], set(), None
    for i, (f, marg, ft) in enumerate(recs):
        tk = want + (["Baro"] if marg.baro_m is not None else [])
        arrs, info = flight_channels(marg, ft, dcfg, tk, path=f.path, where=f"flight {f.name!r}")
        rate = info["rate_hz"]
        full = {"model": predict_arrays(est, arrs, f.path)}
        for b in baselines:
            full[b] = arrs[b]
            if cfg.bias_rows:
                full[b + "+bias"] = bias_handled(arrs, b, rate, bias, baro)
        bands.add(ft.cutoff_hz)
        band = {m: (band_limit(a, rate, ft.cutoff_hz) if ft.cutoff_hz else a) for m, a in full.items()}
        v = arrs["valid"]
        runs = segments(v, 2)
        truth = {f"{f.name}#{k}": {key: arrs[key][a:b] for key in TRUTH_KEYS} for k, (a, b) in enumerate(runs)}
        est_m = {m: {f"{f.name}#{k}": a[s:e] for k, (s, e) in enumerate(runs)} for m, a in full.items()}
        mask = np.zeros(v.shape, dtype=bool)
        for a, b in runs:
            mask[a:b] = True
        y = arrs["target"][mask]
        rows, n = rows_in_band(truth, est_m, {m: a[mask] for m, a in band.items()}, y, wcfg, cfg.horizons_s)
        doc["flights"][f.name] = {**_split_rows(rows), "samples": int(mask.sum()), "windows": int(n),
                                  "split": seen.get(f.name), "offset_s": float(ft.offset_s),
                                  "offset_r": None if not np.isfinite(ft.offset_r) else float(ft.offset_r),
                                  "has_mag": marg.mag_uT is not None}
        pool_truth.update(truth)
        for m in full:
            pool_est.setdefault(m, {}).update(est_m[m])
            pool_band.setdefault(m, []).append(band[m][mask])
        pool_y.append(y)
        if on_flight is not None:
            on_flight(i + 1, len(recs), f.name)
    if not doc["flights"]:
        raise DataError("no flights to validate", data)
    Y = np.concatenate(pool_y)
    ocfg = WindowConfig(horizons_s=wcfg.horizons_s, n_windows=cfg.n_windows * len(doc["flights"]), seed=cfg.seed)
    rows, n = rows_in_band(pool_truth, pool_est, {m: np.concatenate(v) for m, v in pool_band.items()}, Y, ocfg,
                   cfg.horizons_s)
    doc["overall"] = {**_split_rows(rows), "samples": int(Y.shape[0]), "windows": int(n),
                      "flights": len(doc["flights"])}
    doc["band_hz"] = sorted(bands, key=lambda b: (b is None, b or 0))
    doc["rate_hz"] = rate
    doc["wall_s"] = time.perf_counter() - t0
    return doc


def format_rows(entry: dict, horizons_s) -> list[str]:
    """Plain-text lines of one flight / overall: one method per line (r X Y Z A, position error x/y/z per horizon)."""
    hs = [horizon_key(h) for h in horizons_s]
    lines = [f"{'method':<12} {'rX':>6} {'rY':>6} {'rZ':>6} {'rA':>6}  "
             + "  ".join(f"{h + 's pos err x/y/z (m)':>22}" for h in hs)]
    for name, row in [("model", entry["model"]), *entry["baselines"].items()]:
        r = row["r"]
        pe = "  ".join(f"{('/'.join(f'{v:.2f}' for v in row['pos_err_m'][h]) if row['pos_err_m'][h] else '-'):>22}"
                       for h in hs)
        lines.append(f"{name:<12} {r['X']:6.3f} {r['Y']:6.3f} {r['Z']:6.3f} {r['A']:6.3f}  {pe}")
    return lines
