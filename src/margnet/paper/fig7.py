"""Fig. 7 (paper section 2.5): rough estimation on original vs modelled sensor data.

For each real log (BROAD translation trials 10, 11, 14, 15 by default):

1. **b** = :func:`margnet.trajectories.rough.rough_estimate` on the original readings (positions ``Xb Yb Zb``,
   velocities ``VXb VYb VZb``);
2. the rough trajectory (:func:`margnet.trajectories.rough.to_trajectory`, 1 kHz) is replayed on the 6-DOF
   bench with the sensor model (:func:`margnet.sim.simulate.simulate_scenario`, the path of
   ``margnet simulate --from``), giving modelled readings;
3. **c** = the same rough estimator on the modelled readings (``Xc ...``), put on b's time grid
   (linear interpolation of the 1 kHz estimate);
4. position r per axis and over the axes concatenated (A), RMS difference and sample count N
   (the paper: r = 0.894, rms 18.5 m, N = 598 125), also for the velocities, plus the Pearson r
   of the two velocities' log power spectra (Welch) per axis -- a number for panel D.

**Z without a barometer.** BROAD has none, so in b the altitude is the 0.03 Hz double
high-pass chain of X and Y (``z_mode = "highpass"``); c ignores the simulated barometer
(``rough.use_baro`` forced off for the replay) so both go through the same chain. The replay
runs without magnetic disturbances by default (``sim.magnetic.disturbed_share = 0``): the
trials are undisturbed, and the comparison is about the rough stage, not the disturbance model.

Figures (Agg PNG): per trial and for the trials appended in time, panels A positions, B
regression of c on b with r / rms / N in the title, C velocities, D spectrograms of
``VXb VXc VYb VYc VZb VZc`` stacked as in the paper.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import DataError
from margnet.core.provenance import atomic_path, code_version
from margnet.io.broad import list_broad_trials, read_broad
from margnet.real.broadset import resolve_trials
from margnet.sim.magnetic import MagneticConfig
from margnet.sim.simulate import SimConfig, plan, simulate_scenario
from margnet.trajectories.rough import RoughConfig, compare_positions, rough_estimate, to_trajectory


def _sim_default() -> SimConfig:
    return SimConfig(magnetic=MagneticConfig(disturbed_share=0.0))


@dataclass
class Fig7Config:
    """Trials (names or numbers), rough estimator, simulator, seed, spectrogram settings (s, Hz)."""

    trials: list[str] = field(default_factory=lambda: ["10", "11", "14", "15"])
    rough: RoughConfig = field(default_factory=RoughConfig)
    sim: SimConfig = field(default_factory=_sim_default)
    seed: int = 0
    spec_window_s: float = 4.0
    spec_fmax_hz: float = 5.0

    def __post_init__(self):
        if not self.trials:
            raise ValueError("trials is empty")
        if not (self.spec_window_s > 0 and self.spec_fmax_hz > 0):
            raise ValueError("spec_window_s and spec_fmax_hz must be positive")


def replay(marg, cfg: Fig7Config, name: str, index: int = 0):
    """``(b RoughResult, modelled MargRecord, c RoughResult, scenario meta)`` for one real record."""
    b = rough_estimate(marg, cfg.rough)
    traj = to_trajectory(b, cfg.rough, name=name, kind="replay")
    sim = cfg.sim.resolved()
    tasks = plan(sim, cfg.seed, [traj])
    task = dataclasses.replace(tasks[0], name=f"{index:03d}_{name}")
    scn = simulate_scenario(task, sim)
    rc = dataclasses.replace(cfg.rough, use_baro=False)  # the original has no barometer: same Z chain
    c = rough_estimate(scn.marg, rc)
    return b, scn.marg, c, scn.meta


def _on_grid(t_dst, t_src, x):
    return np.column_stack([np.interp(t_dst, t_src, x[:, k]) for k in range(x.shape[1])])


def spectrum_r(vb, vc, fs: float, window_s: float, fmax_hz: float) -> dict[str, float]:
    """Pearson r of log10 Welch PSDs of two velocity sets, per axis, over (0, fmax]."""
    from scipy.signal import welch

    nper = int(round(window_s * fs))
    out = {}
    for k, ax in enumerate("XYZ"):
        f, pb = welch(vb[:, k], fs=fs, nperseg=nper)
        _, pc = welch(vc[:, k], fs=fs, nperseg=nper)
        sel = (f > 0) & (f <= fmax_hz)
        out[ax] = float(np.corrcoef(np.log10(pb[sel] + 1e-30), np.log10(pc[sel] + 1e-30))[0, 1])
    return out


def _metrics(pb, pc, vb, vc, fs, cfg: Fig7Config) -> dict[str, Any]:
    pos = compare_positions(pc, pb)
    vel = compare_positions(vc, vb)
    return {"r": pos["r"], "rms_m": pos["rms_m"], "n": pos["n"], "vel_r": vel["r"], "vel_rms_mps": vel["rms_m"],
            "spectrum_r": spectrum_r(vb, vc, fs, cfg.spec_window_s, cfg.spec_fmax_hz),
            "range_b_m": [float(v) for v in np.ptp(pb, axis=0)], "range_c_m": [float(v) for v in np.ptp(pc, axis=0)]}


def run_fig7(data_dir, out_dir, cfg: Fig7Config | None = None, on_trial=None, plots: bool = True) -> dict[str, Any]:
    """Fig. 7 on BROAD trials of ``data_dir``; writes PNGs into ``out_dir``; returns the JSON document."""
    cfg = cfg or Fig7Config()
    t0 = time.perf_counter()
    files = resolve_trials(list_broad_trials(data_dir), cfg.trials)
    out = Path(out_dir)
    doc: dict[str, Any] = {"data": str(data_dir), "config": to_dict(cfg), "code_version": code_version(),
                           "paper": {"r": 0.894, "rms_m": 18.5, "n": 598125}, "trials": {}, "figures": {}}
    series = []
    for i, f in enumerate(files):
        trial = read_broad(f)
        b, _, c, meta = replay(trial.marg, cfg, trial.name, i)
        fs = b.rate_hz
        pc = _on_grid(b.t_s, c.t_s, c.pos_m)
        vc = _on_grid(b.t_s, c.t_s, c.vel_mps)
        m = _metrics(b.pos_m, pc, b.vel_mps, vc, fs, cfg)
        m.update({"z_mode_b": b.meta["z_mode"], "z_mode_c": c.meta["z_mode"], "duration_s": float(b.t_s[-1]),
                  "tracking_rms": meta.get("tracking_rms"), "disturbed": meta.get("disturbed")})
        doc["trials"][trial.name] = m
        series.append((trial.name, b.t_s, b.pos_m, pc, b.vel_mps, vc, fs))
        if plots:
            p = out / f"fig7_{trial.name}.png"
            plot_fig7(p, b.t_s, b.pos_m, pc, b.vel_mps, vc, fs, m, trial.name, cfg)
            doc["figures"][trial.name] = str(p)
        if on_trial is not None:
            on_trial(i + 1, len(files), trial.name)
    if not series:
        raise DataError("no trial to compare", data_dir)
    # all trials appended in time: one long "flight", as the paper's single scenario
    fs = series[0][6]
    T, PB, PC, VB, VC = [], [], [], [], []
    off = 0.0
    for _, t, pb, pc, vb, vc, _ in series:
        T.append(t + off)
        off = T[-1][-1] + 1.0 / fs
        PB.append(pb), PC.append(pc), VB.append(vb), VC.append(vc)
    T, PB, PC, VB, VC = (np.concatenate(x) for x in (T, PB, PC, VB, VC))
    doc["overall"] = _metrics(PB, PC, VB, VC, fs, cfg)
    doc["overall"]["trials"] = [s[0] for s in series]
    if plots:
        p = out / "fig7.png"
        plot_fig7(p, T, PB, PC, VB, VC, fs, doc["overall"], " + ".join(s[0].split("_", 1)[0] for s in series), cfg)
        doc["figures"]["overall"] = str(p)
    doc["wall_s"] = time.perf_counter() - t0
    return doc


def plot_fig7(path, t, pb, pc, vb, vc, fs, m: dict, title: str, cfg: Fig7Config) -> None:
    """The four panels of Fig. 7 (see the module docstring) as a PNG, written atomically."""
    import matplotlib  # lazy: heavy, only the figure needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: heavy, only the figure needs it
    from scipy.signal import spectrogram

    fig, axs = plt.subplots(2, 2, figsize=(14, 8), constrained_layout=True)
    cols = ("tab:blue", "tab:orange", "tab:green")

    def original_vs_modelled(ax, b, c, prefix, ylabel, title):
        for k, ax_name in enumerate("XYZ"):
            ax.plot(t, b[:, k], color=cols[k], lw=0.8, label=f"{prefix}{ax_name}b")
            ax.plot(t, c[:, k], color=cols[k], lw=0.8, ls="--", label=f"{prefix}{ax_name}c")
        ax.set(xlabel="t (s)", ylabel=ylabel, title=title)
        ax.legend(ncol=3, fontsize=7)

    original_vs_modelled(axs[0, 0], pb, pc, "", "position (m)", "(A) rough position: original (b) vs modelled (c)")
    ax = axs[0, 1]
    step = max(1, pb.shape[0] // 20000)
    for k, ax_name in enumerate("XYZ"):
        ax.plot(pb[::step, k], pc[::step, k], ".", ms=1, color=cols[k], label=ax_name)
    lo, hi = float(min(pb.min(), pc.min())), float(max(pb.max(), pc.max()))
    ax.plot([lo, hi], [lo, hi], "k-", lw=0.6)
    ax.set(xlabel="original (m)", ylabel="modelled (m)",
           title=f"(B) r = {m['r']['A']:.3f}, rms = {m['rms_m']['A']:.3g} m, N = {m['n']}")
    ax.legend(markerscale=8, fontsize=7)
    original_vs_modelled(axs[1, 0], vb, vc, "V", "velocity (m/s)", "(C) rough velocity")
    ax = axs[1, 1]
    nper = int(round(cfg.spec_window_s * fs))
    rows, labels = [], []
    for k, ax_name in enumerate("XYZ"):
        for tag, v in (("b", vb), ("c", vc)):
            f, tt, s = spectrogram(v[:, k], fs=fs, nperseg=nper, noverlap=nper // 2)
            sel = f <= cfg.spec_fmax_hz
            rows.append(10 * np.log10(s[sel] + 1e-12))
            labels.append(f"V{ax_name}{tag}")
    img = np.vstack(rows[::-1])  # first row (VXb) on top
    vmax = float(np.percentile(img, 99.5))
    ax.imshow(img, aspect="auto", origin="lower", extent=(tt[0] + t[0], tt[-1] + t[0], 0, len(rows)),
              vmin=vmax - 60, vmax=vmax, cmap="viridis", interpolation="nearest")
    ax.set_yticks(np.arange(len(rows)) + 0.5, labels[::-1])
    ax.set(xlabel="t (s)", title=f"(D) velocity spectrograms, 0-{cfg.spec_fmax_hz:g} Hz per row (dB)")
    fig.suptitle(f"Fig. 7: {title}", fontsize=11)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png", metadata={"Software": None})
    plt.close(fig)
