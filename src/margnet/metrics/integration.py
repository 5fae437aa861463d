"""Velocity and position by double integration of an acceleration estimate (Table 7, Figs. 10-13).

Scheme
------
Within a window starting at sample ``k0`` the true initial state ``v0 = vel[k0]``,
``p0 = pos[k0]`` (world ENU) is taken from the ground truth and the estimated
world-frame external acceleration ``a`` (m/s^2) is integrated twice with the
**trapezoidal rule**, step by step over the actual sample times::

    v[k+1] = v[k] + (t[k+1] - t[k]) * (a[k] + a[k+1]) / 2
    p[k+1] = p[k] + (t[k+1] - t[k]) * (v[k] + v[k+1]) / 2

It is exact for piecewise-linear acceleration in ``v`` and for piecewise-linear
velocity in ``p``; for smooth signals its error is O(dt^2) (e.g. a = c t gives a
position error of exactly ``c T dt^2 / 12`` after T seconds). The paper says only
"simple double integration"; the trapezoid is the simplest second-order choice and
at 100 Hz its error is far below any estimator's (the ``truth`` row of the
report, integrating the true acceleration, measures this floor).

Windows
-------
``n_windows`` windows of the longest horizon (15 s by default) are drawn once,
seeded, uniformly among all start samples whose whole window lies inside one
scenario of the split (scenario boundaries are discontinuities of the database).
The same windows serve every horizon (the error after 5 s is read off the 15-s
windows at 5 s) and every method, so methods are compared on identical motion.
Table 7 reports, per method, horizon and axis, the median over windows of the
absolute position error at the horizon; Fig. 10 the median over windows of the
Euclidean position error as a function of time since the window start.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from margnet.core.errors import DataError
from margnet.metrics.trajectory import ape, rte


@dataclass
class WindowConfig:
    """Window sampling for the position experiment.

    Attributes
    ----------
    horizons_s : tuple of float
        Integration horizons (s) reported in Table 7; the windows are as long as the largest.
    n_windows : int
        Windows drawn from the split (the paper: 100).
    seed : int
        Seed of the window draw.
    curve_step_s : float
        Time step (s) of the stored error-growth curve (Fig. 10); a multiple of the sample period.
    rte_delta_s : float
        Pair distance (s) of the relative translation error.
    """

    horizons_s: tuple[float, ...] = (5.0, 10.0, 15.0)
    n_windows: int = 100
    seed: int = 0
    curve_step_s: float = 0.1
    rte_delta_s: float = 1.0

    def __post_init__(self):
        if not self.horizons_s or any(h <= 0 for h in self.horizons_s):
            raise ValueError("horizons_s must be positive")
        if self.n_windows < 1:
            raise ValueError("n_windows must be >= 1")
        if self.curve_step_s <= 0:
            raise ValueError("curve_step_s must be positive")


def double_integrate(t_s, acc, v0, p0) -> tuple[np.ndarray, np.ndarray]:
    """Trapezoidal double integration of acceleration from an initial state.

    Parameters
    ----------
    t_s : array_like, shape (L,)
        Sample times (s), strictly increasing (need not be uniform).
    acc : array_like, shape (..., L, 3)
        Acceleration (m/s^2); leading axes are independent windows.
    v0, p0 : array_like, shape (..., 3)
        Velocity (m/s) and position (m) at ``t_s[0]``.

    Returns
    -------
    vel, pos : ndarray, shape (..., L, 3)
        Velocity (m/s) and position (m); ``vel[..., 0, :] == v0``, ``pos[..., 0, :] == p0``.
    """
    t = np.asarray(t_s, dtype=np.float64)
    a = np.asarray(acc, dtype=np.float64)
    if t.ndim != 1 or a.ndim < 2 or a.shape[-1] != 3 or a.shape[-2] != t.shape[0]:
        raise DataError(f"double_integrate: need t (L,) and acc (..., L, 3), got {t.shape} and {a.shape}")
    dt = np.diff(t)
    if np.any(dt <= 0) or not np.all(np.isfinite(t)):
        raise DataError("double_integrate: time is not strictly increasing")
    if not np.all(np.isfinite(a)):
        raise DataError("double_integrate: acceleration holds non-finite values")
    v0 = np.asarray(v0, dtype=np.float64)[..., None, :]
    p0 = np.asarray(p0, dtype=np.float64)[..., None, :]
    h = dt[:, None] / 2.0
    zeros = np.zeros(a.shape[:-2] + (1, 3))
    vel = v0 + np.concatenate([zeros, np.cumsum(h * (a[..., 1:, :] + a[..., :-1, :]), axis=-2)], axis=-2)
    pos = p0 + np.concatenate([zeros, np.cumsum(h * (vel[..., 1:, :] + vel[..., :-1, :]), axis=-2)], axis=-2)
    return vel, pos


def sample_rate(t_s, name: str = "scenario", tol: float = 1e-3) -> float:
    """Uniform sample rate (Hz) of a time vector; DataError on gaps or non-monotonic time."""
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise DataError(f"{name}: need at least 2 time samples")
    dt = np.diff(t)
    if not np.all(np.isfinite(dt)) or np.any(dt <= 0):
        raise DataError(f"{name}: time is not strictly increasing")
    med = float(np.median(dt))
    if np.max(np.abs(dt - med)) > tol * med:
        k = int(np.argmax(np.abs(dt - med)))
        raise DataError(f"{name}: non-uniform sampling (step {dt[k]:.6g} s at index {k}, median {med:.6g} s)")
    return 1.0 / med


def draw_windows(lengths: Sequence[int], window_samples: int, n: int, seed: int) -> np.ndarray:
    """Seeded draw of distinct windows lying entirely inside one scenario.

    Parameters
    ----------
    lengths : sequence of int
        Samples per scenario.
    window_samples : int
        Steps per window (the window holds ``window_samples + 1`` samples).
    n : int
        Windows wanted; fewer are returned when the split holds fewer distinct ones.
    seed : int
        Seed of :func:`numpy.random.default_rng`.

    Returns
    -------
    ndarray, shape (m, 2), int
        ``[scenario index, start sample]`` rows, sorted, ``m = min(n, available)``.
    """
    counts = np.array([max(0, int(L) - int(window_samples)) for L in lengths], dtype=np.int64)
    total = int(counts.sum())
    if total == 0:
        raise DataError(f"no scenario is long enough for a window of {window_samples} steps "
                        f"(longest has {max(lengths, default=0)} samples)")
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(total, size=min(n, total), replace=False))
    edges = np.concatenate([[0], np.cumsum(counts)])
    sc = np.searchsorted(edges, pick, side="right") - 1
    return np.stack([sc, pick - edges[sc]], axis=1).astype(np.int64)


def _check_scenario(name: str, sc: Mapping[str, np.ndarray]) -> int:
    for key in ("t_s", "pos_m", "vel_mps"):
        if key not in sc:
            raise DataError(f"scenario {name!r}: missing {key!r} for integration")
    n = np.asarray(sc["t_s"]).shape[0]
    for key in ("pos_m", "vel_mps"):
        a = np.asarray(sc[key])
        if a.shape != (n, 3):
            raise DataError(f"scenario {name!r}: {key} has shape {a.shape}, expected ({n}, 3)")
        if not np.all(np.isfinite(a)):
            raise DataError(f"scenario {name!r}: {key} holds non-finite values")
    return n


def window_errors(
    scenarios: Mapping[str, Mapping[str, np.ndarray]],
    estimates: Mapping[str, Mapping[str, np.ndarray]],
    windows: np.ndarray,
    window_samples: int,
) -> dict[str, dict[str, np.ndarray]]:
    """Position and velocity errors along every window, for every method.

    Parameters
    ----------
    scenarios : mapping name -> arrays
        Ground truth per scenario: ``t_s`` (N,), ``pos_m`` (N, 3), ``vel_mps`` (N, 3).
    estimates : mapping method -> (mapping name -> (N, 3) acceleration, m/s^2)
        Every method must cover every scenario a window falls in.
    windows : ndarray, shape (W, 2)
        ``[scenario index into scenarios (in order), start]`` rows (:func:`draw_windows`).
    window_samples : int
        Steps per window.

    Returns
    -------
    dict method -> {"pos": (W, L, 3) m, "vel": (W, L, 3) m/s, "pos_est", "pos_ref": (W, L, 3) m}
        Estimated minus true, ``L = window_samples + 1`` (row 0 is zero), and the estimated
        and true positions themselves.
    """
    names = list(scenarios)
    L = int(window_samples) + 1
    idx = np.arange(L)
    t_w, p_true, v_true = [], [], []
    for s, k0 in windows:
        name = names[int(s)]
        sc = scenarios[name]
        n = _check_scenario(name, sc)
        if k0 < 0 or k0 + L > n:
            raise DataError(f"scenario {name!r}: window [{k0}, {k0 + L}) is outside its {n} samples")
        t = np.asarray(sc["t_s"], dtype=np.float64)[k0 + idx]
        t_w.append(t - t[0])
        p_true.append(np.asarray(sc["pos_m"], dtype=np.float64)[k0 + idx])
        v_true.append(np.asarray(sc["vel_mps"], dtype=np.float64)[k0 + idx])
    P, V = np.array(p_true), np.array(v_true)
    out: dict[str, dict[str, np.ndarray]] = {}
    for method, per_sc in estimates.items():
        acc = []
        for s, k0 in windows:
            name = names[int(s)]
            if name not in per_sc:
                raise DataError(f"method {method!r}: no estimate for scenario {name!r}")
            a = np.asarray(per_sc[name], dtype=np.float64)
            n = np.asarray(scenarios[name]["t_s"]).shape[0]
            if a.shape != (n, 3):
                raise DataError(f"method {method!r}, scenario {name!r}: estimate has shape {a.shape}, "
                                f"expected ({n}, 3)")
            acc.append(a[k0 + idx])
        vel = np.empty_like(V)
        pos = np.empty_like(P)
        # windows may differ in their (nominally equal) time stamps: integrate each on its own grid
        for w in range(len(windows)):
            vel[w], pos[w] = double_integrate(t_w[w], acc[w], V[w, 0], P[w, 0])
        out[method] = {"pos": pos - P, "vel": vel - V, "pos_est": pos, "pos_ref": P}
    return out


def position_experiment(
    scenarios: Mapping[str, Mapping[str, np.ndarray]],
    estimates: Mapping[str, Mapping[str, np.ndarray]],
    cfg: WindowConfig | None = None,
) -> dict:
    """Table 7 and the Fig. 10 curve: window errors summarised by medians.

    Parameters
    ----------
    scenarios : mapping name -> arrays
        The split's scenarios in split order (``t_s``, ``pos_m``, ``vel_mps``).
    estimates : mapping method -> (mapping name -> (N, 3) acceleration)
        E.g. ``{"GRDa": ..., "EKFa": ..., "CFNN2H34": ..., "truth": ...}``.
    cfg : WindowConfig

    Returns
    -------
    dict (JSON-ready)
        ``rate_hz``, ``horizons_s``, ``n_windows``, ``seed``, ``windows`` (``[name, start_s]``),
        ``table7`` (method -> ``"5s"`` -> median ``|err|`` per axis [x, y, z], m),
        ``table7_vel`` (same for velocity, m/s), ``growth`` (``t_s`` and per-method median
        Euclidean position error, m), ``trajectory`` (method -> median over windows of the
        evo ATE = APE translation RMSE without alignment -- the windows start from the true
        state, an alignment would hide the drift -- and of the RTE mean over all pairs
        ``rte_delta_s`` apart, m).
    """
    cfg = cfg or WindowConfig()
    if not scenarios:
        raise DataError("position experiment: no scenarios")
    if not estimates:
        raise DataError("position experiment: no methods to evaluate")
    rates = [sample_rate(sc["t_s"], f"scenario {name!r}") for name, sc in scenarios.items()]
    rate = float(np.median(rates))
    if max(abs(r - rate) for r in rates) > 1e-3 * rate:
        raise DataError("position experiment: scenarios have different sample rates")
    steps = {h: round(h * rate) for h in cfg.horizons_s}
    for h, s in steps.items():
        if abs(s - h * rate) > 1e-6 * max(1.0, h * rate):
            raise DataError(f"horizon {h} s is not a whole number of samples at {rate:g} Hz")
    window_samples = max(steps.values())
    lengths = [np.asarray(sc["t_s"]).shape[0] for sc in scenarios.values()]
    windows = draw_windows(lengths, window_samples, cfg.n_windows, cfg.seed)
    errs = window_errors(scenarios, estimates, windows, window_samples)
    stride = round(cfg.curve_step_s * rate)
    if stride < 1 or abs(stride - cfg.curve_step_s * rate) > 1e-6 * max(1.0, cfg.curve_step_s * rate):
        raise DataError(f"curve_step_s {cfg.curve_step_s} s is not a whole number of samples at {rate:g} Hz")
    keep = np.arange(0, window_samples + 1, stride)
    names = list(scenarios)
    res = {
        "rate_hz": rate,
        "horizons_s": [float(h) for h in cfg.horizons_s],
        "n_windows": int(len(windows)),
        "seed": int(cfg.seed),
        "windows": [[names[int(s)], float(k0 / rate)] for s, k0 in windows],
        "table7": {},
        "table7_vel": {},
        "growth": {"t_s": (keep / rate).tolist(), "median_m": {}},
        "trajectory": {},
    }
    delta = max(1, round(cfg.rte_delta_s * rate))
    for method, e in errs.items():
        res["table7"][method] = {_hkey(h): np.median(np.abs(e["pos"][:, s]), axis=0).tolist() for h, s in steps.items()}
        res["table7_vel"][method] = {_hkey(h): np.median(np.abs(e["vel"][:, s]), axis=0).tolist()
                                     for h, s in steps.items()}
        res["growth"]["median_m"][method] = np.median(np.linalg.norm(e["pos"][:, keep], axis=-1), axis=0).tolist()
        ates = [ape(e["pos_ref"][w], e["pos_est"][w]).stats["rmse"] for w in range(len(windows))]
        rtes = [rte(e["pos_ref"][w], e["pos_est"][w], delta=min(delta, window_samples)).stats["mean"]
                for w in range(len(windows))]
        res["trajectory"][method] = {"ate_m": float(np.median(ates)), "rte_m": float(np.median(rtes)),
                                     "rte_delta_s": round(min(delta, window_samples) / rate, 9)}
    return res


def _hkey(h: float) -> str:
    """Table 7 horizon key: ``5.0 -> "5s"``, ``2.5 -> "2.5s"``."""
    return f"{h:g}s"


def integrate_window(sc: Mapping[str, np.ndarray], acc_est, start: int, n_samples: int) -> dict[str, np.ndarray]:
    """Integrate one estimate over ``n_samples`` steps from ``start`` (Figs. 11-13).

    Returns ``t_s`` (from 0), and estimated ``acc``, ``vel``, ``pos`` (world ENU, SI).
    """
    n = _check_scenario("window", sc)
    if start < 0 or start + n_samples + 1 > n:
        raise DataError(f"window [{start}, {start + n_samples + 1}) is outside the scenario's {n} samples")
    sl = slice(start, start + n_samples + 1)
    t = np.asarray(sc["t_s"], dtype=np.float64)[sl]
    a = np.asarray(acc_est, dtype=np.float64)[sl]
    vel, pos = double_integrate(t, a, np.asarray(sc["vel_mps"])[start], np.asarray(sc["pos_m"])[start])
    return {"t_s": t - t[0], "acc": a, "vel": vel, "pos": pos}
