"""Figures: valid, deterministic PNGs from the results structures; bad input raises."""

from __future__ import annotations

import numpy as np
import pytest

from margnet.core.errors import DataError
from margnet.paper import figures

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _png_size(path):
    b = path.read_bytes()
    assert b[:8] == PNG_MAGIC
    return int.from_bytes(b[16:20], "big"), int.from_bytes(b[20:24], "big")


def _curve(h, base):
    m = base + 0.1 * (1 - np.exp(-np.asarray(h) / 20))
    return {"mean": m.tolist(), "sd": [0.003] * len(h)}


def test_neurons_and_growth_are_deterministic(tmp_path):
    h = list(range(10, 55, 5))
    curves = {a: {"hidden": h, "r": {"train": _curve(h, b + 0.005), "validation": _curve(h, b), "test": _curve(h, b)}}
              for a, b in (("CFNN1", 0.75), ("CFNN2", 0.78), ("FTDNN", 0.72))}
    p1 = figures.fig_neurons(curves, tmp_path / "a" / "fig9.png")
    p2 = figures.fig_neurons(curves, tmp_path / "b" / "fig9.png")
    assert p1.read_bytes() == p2.read_bytes()
    w, hgt = _png_size(p1)
    assert w > 500 and hgt > 300
    t = np.linspace(0, 15, 151)
    growth = {"t_s": t.tolist(), "median_m": {"GRDa": (0.5 * t**2).tolist(), "EKFa": (0.1 * t**2).tolist(),
                                               "CFNN2H34": (0.03 * t**2).tolist()},
              "sd_m": {"CFNN2H34": (0.01 * t**2).tolist()}}
    g = figures.fig_error_growth(growth, tmp_path / "fig10.png")
    assert _png_size(g)[0] > 500
    # different data, different picture
    growth["median_m"]["GRDa"] = (0.6 * t**2).tolist()
    assert figures.fig_error_growth(growth, tmp_path / "fig10b.png").read_bytes() != g.read_bytes()


def test_trajectory_rate_channels(tmp_path):
    t = np.linspace(0, 30, 3001)
    pos = np.stack([np.sin(t), np.cos(t), 0.1 * t], 1)
    truth = {"pos": pos, "vel": np.gradient(pos, t, axis=0), "acc": np.gradient(np.gradient(pos, t, axis=0), t, axis=0)}
    est = {"CFNN2H34": {k: v * 1.05 for k, v in truth.items()}, "GRDa": {k: v + 0.2 for k, v in truth.items()}}
    p = figures.fig_trajectory(t, truth, est, tmp_path / "fig11.png", title="scenario 000")
    assert _png_size(p)[0] > 1000
    rates = [20, 25, 31.25, 40, 50, 62.5, 83.3, 100, 125, 166.7, 250]
    r = {ax: {"mean": np.linspace(0.85, 0.83, 11).tolist(), "sd": None} for ax in "XYZA"}
    assert _png_size(figures.fig_rate(rates, r, tmp_path / "figA1.png"))[0] > 500
    chans = ["all", "AX", "AY", "AZ"]
    nets = {n: {ax: [0.87, 0.8, 0.85, 0.7] for ax in "XYZA"} for n in ("CFNN2H15", "CFNN2H25")}
    assert _png_size(figures.fig_channel_skip(chans, nets, tmp_path / "figA2.png"))[1] > 400


def test_bad_figure_input(tmp_path):
    t = np.linspace(0, 1, 11)
    good = {"pos": np.zeros((11, 3)), "vel": np.zeros((11, 3)), "acc": np.zeros((11, 3))}
    with pytest.raises(DataError, match="expected \\(11, 3\\)"):
        figures.fig_trajectory(t, good, {"m": dict(good, vel=np.zeros((10, 3)))}, tmp_path / "x.png")
    with pytest.raises(DataError, match="expected 2"):
        figures.fig_channel_skip(["all", "AX"], {"n": {ax: [0.8] for ax in "XYZA"}}, tmp_path / "y.png")
    with pytest.raises(DataError, match="no methods"):
        figures.fig_error_growth({"t_s": [0, 1], "median_m": {}}, tmp_path / "z.png")
    assert not list(tmp_path.glob("*.png"))
