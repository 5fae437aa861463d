"""One evaluation for every model and baseline: per-axis r and position error after 5/10/15 s.

A *row* is the unit every table is made of (``margnet evaluate``, ``validate broad``,
``validate flights``)::

    ROW = {"r": {"X", "Y", "Z", "A"}, "pos_err_m": {"5": [x, y, z], "10": [...], "15": [...]}}

``r`` is Pearson's r of the estimate against the true external acceleration over the
whole split (:func:`margnet.core.stats.r_xyza`); ``pos_err_m`` holds the median over
integration windows of the absolute position error per world axis (m) after each
horizon, every method integrated over the *same* windows from the true initial state
(:mod:`margnet.metrics.integration`). A median over windows is what a user who dead-reckons
from a known start sees; r alone hides slow bias, which dominates position.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from margnet.core.errors import DataError
from margnet.core.stats import r_xyza
from margnet.metrics.integration import WindowConfig, draw_windows, sample_rate, window_errors

#: The filter baselines every evaluation reports (when the dataset carries them).
FILTER_BASELINES = ("EKFa", "GRDa", "VQFa")


def horizon_key(h: float) -> str:
    """JSON key of a horizon: ``5.0 -> "5"``, ``2.5 -> "2.5"`` (seconds)."""
    return f"{h:g}"


@dataclass
class EvaluationRows:
    """Rows of a model and its baselines on one split.

    Attributes
    ----------
    split : str
        Dataset split (or ``"flights"`` / ``"trials"`` for real-data validation).
    windows : int
        Integration windows every row was measured on.
    horizons_s : tuple of float
        Horizons of ``pos_err_m`` (s).
    model : dict or None
        The model's ROW.
    baselines : dict
        Method name -> ROW (``EKFa``, ``GRDa``, ``VQFa``, and ``...+bias`` variants).
    """

    split: str
    windows: int
    horizons_s: tuple[float, ...]
    model: dict | None
    baselines: dict[str, dict]

    def to_dict(self) -> dict:
        """The JSON layout of ``margnet evaluate --json``."""
        out = {"split": self.split, "windows": int(self.windows), "model": self.model, "baselines": self.baselines}
        return out

    def rows(self) -> list[tuple[str, dict]]:
        """``(name, ROW)`` in print order: the model first, then the baselines."""
        head = [("model", self.model)] if self.model is not None else []
        return head + list(self.baselines.items())


def rows_for(
    scenarios: Mapping[str, Mapping[str, np.ndarray]],
    estimates: Mapping[str, Mapping[str, np.ndarray]],
    cfg: WindowConfig | None = None,
) -> tuple[dict[str, dict], int]:
    """ROW of every method on the same windows.

    Parameters
    ----------
    scenarios : mapping name -> arrays
        Ground truth per scenario: ``t_s`` (N,) s, ``pos_m``, ``vel_mps``, ``target`` (N, 3) world ENU.
    estimates : mapping method -> (mapping name -> (N, 3) acceleration, m/s^2)
    cfg : WindowConfig
        Horizons, number of windows and their seed.

    Returns
    -------
    rows : dict method -> ROW
    n_windows : int
    """
    cfg = cfg or WindowConfig()
    if not scenarios:
        raise DataError("evaluation: no scenarios")
    names = list(scenarios)
    rates = [sample_rate(scenarios[n]["t_s"], f"scenario {n!r}") for n in names]
    rate = float(np.median(rates))
    steps = {h: round(h * rate) for h in cfg.horizons_s}
    window_samples = max(steps.values())
    lengths = [np.asarray(scenarios[n]["t_s"]).shape[0] for n in names]
    windows = draw_windows(lengths, window_samples, cfg.n_windows, cfg.seed)
    errs = window_errors(scenarios, estimates, windows, window_samples)
    truth = np.concatenate([np.asarray(scenarios[n]["target"], dtype=np.float64) for n in names])
    rows = {}
    for method, per_sc in estimates.items():
        est = np.concatenate([np.asarray(per_sc[n], dtype=np.float64) for n in names])
        rows[method] = {
            "r": r_xyza(truth, est, method),
            "pos_err_m": {horizon_key(h): np.median(np.abs(errs[method]["pos"][:, s]), axis=0).tolist()
                          for h, s in steps.items()},
        }
    return rows, int(len(windows))


def evaluate_dataset(
    ds,
    predict: Callable[[np.ndarray, np.ndarray], np.ndarray] | None,
    spec: str | None,
    split: str = "test",
    cfg: WindowConfig | None = None,
    baselines: Sequence[str] = FILTER_BASELINES,
    corrected: Mapping[str, Callable[[Mapping[str, np.ndarray], str, np.ndarray], np.ndarray]] | None = None,
) -> EvaluationRows:
    """Rows of a model and of the filter baselines on a dataset split.

    Parameters
    ----------
    ds : margnet.dataset.Dataset
        An open dataset.
    predict : callable ``(X (N, d), seg (N,)) -> (N, 3)`` or None
        The model (e.g. ``Estimator.predict``); None evaluates the baselines alone.
    spec : str or None
        Channel spec of the model's inputs.
    split : str
        ``train``, ``validation`` or ``test``.
    cfg : WindowConfig
        Integration windows.
    baselines : sequence of str
        Filter channels to report (skipped where the dataset lacks them).
    corrected : mapping suffix -> callable ``(scenario arrays, baseline name, acc (N, 3)) -> acc (N, 3)``
        Post-processing applied to every baseline, reported as ``"<baseline><suffix>"``
        (e.g. ``{"+bias": ...}``), so that the gain of a network is separated from the
        gain of a calibration step applied to the plain filter.
    """
    names = ds.split_names(split)
    if not names:
        raise DataError(f"{ds.path}: split {split!r} holds no scenarios")
    scen = {n: ds.scenario(n) for n in names}
    estimates: dict[str, dict[str, np.ndarray]] = {}
    if predict is not None:
        X, _Y, seg = ds.arrays(spec, split)
        pred = np.asarray(predict(X, seg), dtype=np.float64)
        if pred.shape != (X.shape[0], 3) or not np.all(np.isfinite(pred)):
            raise DataError(f"{ds.path}: the model's predictions on {split} are not finite (N, 3)")
        estimates["model"] = {n: pred[seg == i] for i, n in enumerate(names)}
    present = [b for b in baselines if b in ds.tokens]
    for b in present:
        estimates[b] = {n: scen[n][b] for n in names}
    for suffix, fn in (corrected or {}).items():
        for b in present:
            estimates[b + suffix] = {n: np.asarray(fn(scen[n], b, scen[n][b]), dtype=np.float64) for n in names}
    rows, n_windows = rows_for(scen, estimates, cfg)
    model = rows.pop("model", None)
    cfg = cfg or WindowConfig()
    return EvaluationRows(split=split, windows=n_windows, horizons_s=tuple(cfg.horizons_s), model=model, baselines=rows)


def format_rows(ev: EvaluationRows) -> list[str]:
    """Plain-text lines, one per method: r X Y Z A, then position error per horizon (m, x/y/z)."""
    hs = [horizon_key(h) for h in ev.horizons_s]
    head = f"{'method':<14} {'rX':>6} {'rY':>6} {'rZ':>6} {'rA':>6}  " + "  ".join(f"{h + 's pos err x/y/z (m)':>22}"
                                                                              for h in hs)
    lines = [head]
    for name, row in ev.rows():
        r = row["r"]
        pe = "  ".join(f"{'/'.join(f'{v:.2f}' for v in row['pos_err_m'][h]):>22}" for h in hs)
        lines.append(f"{name:<14} {r['X']:6.3f} {r['Y']:6.3f} {r['Z']:6.3f} {r['A']:6.3f}  {pe}")
    return lines
