"""The paper's figures as PNG files (matplotlib, Agg backend, deterministic bytes).

Each function takes the plain JSON-ready structures that the experiments store in
``results.json`` and writes one PNG atomically; the same data give the same bytes
(no timestamps or software tag in the PNG metadata).

* :func:`fig_neurons` -- r(A) vs hidden neurons for CFNN1, CFNN2, FTDNN (Fig. 9).
* :func:`fig_error_growth` -- median Euclidean position error vs time (Fig. 10).
* :func:`fig_trajectory` -- position / velocity / acceleration per axis and the 3-D path (Figs. 11-13).
* :func:`fig_rate` -- r(X, Y, Z, A) vs sampling rate (Fig. A1).
* :func:`fig_channel_skip` -- r with each input channel skipped (Fig. A2).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: never open a window, works without a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from margnet.core.errors import DataError  # noqa: E402
from margnet.core.provenance import atomic_path  # noqa: E402

AXES = ("X", "Y", "Z", "A")
#: Fixed colours so a method keeps its colour across figures (paper: NN red, GRD green, EKF blue, truth black).
METHOD_COLORS = {"truth": "black", "GRDa": "tab:green", "EKFa": "tab:blue", "VQFa": "tab:purple", "Acc": "tab:gray"}
AXIS_COLORS = {"X": "tab:red", "Y": "tab:green", "Z": "tab:blue", "A": "black"}
_DPI = 110


def _color(method: str, k: int) -> str:
    if method in METHOD_COLORS:
        return METHOD_COLORS[method]
    return ["tab:red", "tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan"][k % 6]


def save_png(fig, path: str | Path) -> Path:
    """Save ``fig`` as PNG atomically with deterministic metadata, then close it."""
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=_DPI, metadata={"Software": None})
    finally:
        plt.close(fig)
    return path


def _series(values, n: int, what: str) -> np.ndarray:
    a = np.asarray(values, dtype=np.float64)
    if a.shape != (n,):
        raise DataError(f"figure: {what} has {a.size} values, expected {n}")
    return a


def _band(ax, x, stat: Mapping, color, label, style="-"):
    """Plot ``stat["mean"]`` with a +-sd band when ``stat["sd"]`` is given."""
    m = _series(stat["mean"], len(x), f"{label} mean")
    ax.plot(x, m, style, color=color, label=label, marker="o", ms=3)
    sd = stat.get("sd")
    if sd is not None and not all(v is None for v in sd):
        s = _series([np.nan if v is None else v for v in sd], len(x), f"{label} sd")
        ax.fill_between(x, m - s, m + s, color=color, alpha=0.15, linewidth=0)


def fig_neurons(curves: Mapping[str, Mapping], path: str | Path, title: str = "r(A) vs hidden neurons") -> Path:
    """Fig. 9: r(A) vs neurons per hidden layer, one colour per architecture.

    Parameters
    ----------
    curves : mapping arch -> {"hidden": [H...], "r": {split: {"mean": [...], "sd": [...] or None}}}
        ``split`` in ``train``, ``validation``, ``test``; test solid, validation dotted, train dashed
        (the train-test gap shows overfitting).
    """
    if not curves:
        raise DataError("figure: no curves for the neuron plot")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    styles = {"test": "-", "validation": ":", "train": "--"}
    for k, (arch, c) in enumerate(curves.items()):
        h = np.asarray(c["hidden"], dtype=float)
        color = ["tab:red", "tab:blue", "tab:green", "tab:orange"][k % 4]
        for split, style in styles.items():
            if split in c["r"]:
                _band(ax, h, c["r"][split], color, f"{arch} {split}", style)
    ax.set_xlabel("hidden neurons per layer H")
    ax.set_ylabel("Pearson r(A)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=len(curves))
    return save_png(fig, path)


def fig_error_growth(growth: Mapping, path: str | Path, title: str = "Median position error vs time") -> Path:
    """Fig. 10: median Euclidean position error (m) vs time since the window start (s).

    ``growth = {"t_s": [...], "median_m": {method: [...]}, "sd_m": {method: [...]} (optional)}``.
    """
    t = np.asarray(growth["t_s"], dtype=float)
    meds = growth.get("median_m") or {}
    if not meds:
        raise DataError("figure: no methods in the error-growth data")
    sds = growth.get("sd_m") or {}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, (m, v) in enumerate(meds.items()):
        _band(ax, t, {"mean": v, "sd": sds.get(m)}, _color(m, k), m)
        ax.lines[-1].set_marker("")
    ax.set_xlabel("time since window start (s)")
    ax.set_ylabel("median position error (m)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    return save_png(fig, path)


def fig_trajectory(t_s, truth: Mapping[str, np.ndarray], estimates: Mapping[str, Mapping[str, np.ndarray]],
                   path: str | Path, title: str = "") -> Path:
    """Figs. 11-13: pos / vel / acc per axis (left, 3 x 3) and the 3-D trajectory (right).

    Parameters
    ----------
    t_s : (L,) s.
    truth : {"pos": (L, 3) m, "vel": (L, 3) m/s, "acc": (L, 3) m/s^2}, world ENU.
    estimates : method -> the same keys (integrated from the true initial state).
    """
    t = np.asarray(t_s, dtype=float)
    n = t.size
    rows = (("pos", "Pos [m]"), ("vel", "Vel [m/s]"), ("acc", "Acc [m/s²]"))
    for name, d in [("truth", truth), *estimates.items()]:
        for key, _ in rows:
            if np.asarray(d[key]).shape != (n, 3):
                raise DataError(f"figure: {name} {key} has shape {np.asarray(d[key]).shape}, expected ({n}, 3)")
    fig = plt.figure(figsize=(14, 7.5))
    gs = fig.add_gridspec(3, 5)
    for r, (key, unit) in enumerate(rows):
        for c, axis in enumerate("XYZ"):
            ax = fig.add_subplot(gs[r, c])
            ax.plot(t, np.asarray(truth[key])[:, c], color="black", lw=1.2, label="truth")
            for k, (m, d) in enumerate(estimates.items()):
                ax.plot(t, np.asarray(d[key])[:, c], color=_color(m, k), lw=0.9, label=m)
            ax.set_title(f"{unit.split()[0]} {axis}", fontsize=9)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if c == 0:
                ax.set_ylabel(unit, fontsize=8)
            if r == 2:
                ax.set_xlabel("t (s)", fontsize=8)
    ax3 = fig.add_subplot(gs[:, 3:], projection="3d")
    p = np.asarray(truth["pos"])
    ax3.plot(p[:, 0], p[:, 1], p[:, 2], color="black", lw=1.5, label="truth")
    for k, (m, d) in enumerate(estimates.items()):
        q = np.asarray(d["pos"])
        ax3.plot(q[:, 0], q[:, 1], q[:, 2], color=_color(m, k), lw=1.0, label=m)
    ax3.scatter(*p[0], color="black", s=20)
    ax3.set_xlabel("X [m]")
    ax3.set_ylabel("Y [m]")
    ax3.set_zlabel("Z [m]")
    ax3.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return save_png(fig, path)


def fig_rate(rates_hz: Sequence[float], r: Mapping[str, Mapping], path: str | Path,
             title: str = "r vs sampling rate") -> Path:
    """Fig. A1: r(X), r(Y), r(Z), r(A) vs NN sampling rate (Hz).

    ``r = {"X": {"mean": [...], "sd": [...] or None}, ...}`` aligned with ``rates_hz``.
    """
    x = np.asarray(rates_hz, dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for axis in AXES:
        if axis in r:
            _band(ax, x, r[axis], AXIS_COLORS[axis], f"r({axis})")
    ax.set_xscale("log")
    ax.set_xticks(x)
    ax.set_xticklabels([f"{v:g}" for v in x], fontsize=7)
    ax.minorticks_off()
    ax.set_xlabel("sampling rate (Hz)")
    ax.set_ylabel("Pearson r")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    return save_png(fig, path)


def fig_channel_skip(channels: Sequence[str], nets: Mapping[str, Mapping[str, Sequence[float]]],
                     path: str | Path, title: str = "Channel skip test") -> Path:
    """Fig. A2: r(X, Y, Z, A) of each network with one input channel skipped.

    Parameters
    ----------
    channels : labels, the first being the full input (e.g. ``"all"``), then each skipped column.
    nets : network -> {"X": [...], "Y": [...], "Z": [...], "A": [...]} (means), aligned with ``channels``.
    """
    if not nets:
        raise DataError("figure: no networks for the channel-skip plot")
    n = len(channels)
    fig, axes = plt.subplots(len(nets), 1, figsize=(max(8, 0.55 * n + 2), 3.2 * len(nets)), squeeze=False)
    width = 0.2
    x = np.arange(n)
    for ax, (net, r) in zip(axes[:, 0], nets.items(), strict=True):
        lo, hi = 1.0, 0.0
        for k, axis in enumerate(AXES):
            v = _series(r[axis], n, f"{net} r({axis})")
            ax.bar(x + (k - 1.5) * width, v, width, color=AXIS_COLORS[axis], label=f"r({axis})")
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
        ax.set_xticks(x)
        ax.set_xticklabels(channels, rotation=60, fontsize=7)
        ax.set_ylim(max(0.0, lo - 0.05), min(1.0, hi + 0.04))
        ax.set_ylabel("Pearson r")
        ax.set_title(f"{net}: skipped channel", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=7, ncol=4, loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    return save_png(fig, path)
