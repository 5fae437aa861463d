"""Statistics of a database next to a real quadcopter's envelope, and a Fig. 4-like figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from margnet.core.frames import GRAVITY_MPS2, quat_to_euler
from margnet.core.provenance import atomic_path
from margnet.io.database import open_database
from margnet.sim.bench import JOINTS
from margnet.sim.simulate import overall_tracking

#: Stated envelope of small (250-300 mm) multirotors, for comparison only (not measured here).
#: Sources: Betaflight 4.x default "Actual" rates top out at 670 deg/s per axis and freestyle
#: tunes use ~800-1200 deg/s; Betaflight configures MPU6000/6050 class gyros at +-2000 deg/s
#: and accelerometers at +-16 g; thrust-to-weight ratios of 3-8 bound the specific force to
#: ~3-8 g; sport flight speeds of such frames are ~15-30 m/s.
REAL_ENVELOPE = {
    "gyr_max_dps": [670.0, 1200.0],
    "acc_max_mps2": [2.0 * GRAVITY_MPS2, 5.0 * GRAVITY_MPS2],
    "sf_max_g": [3.0, 8.0],
    "speed_max_mps": [15.0, 30.0],
    "note": "stated from flight-controller defaults and typical frames (Betaflight 4.x rates, MPU6050 ranges), "
            "not measured in this project",
}


_UNIT = {"acc": "mps2", "gyr": "rads", "mag": "uT"}


def database_stats(path: str | Path) -> dict:
    """Per-axis acceleration std / max, angular-rate max, speed max, saturation and tracking of a database."""
    acc_sum = np.zeros(3)
    acc_sq = np.zeros(3)
    n_tot = 0
    acc_max = np.zeros(3)
    acc_norm_max = gyr_norm_max = speed_max = sf_max = 0.0
    gyr_max = np.zeros(3)
    sat = {"acc": 0, "gyr": 0, "mag": 0}
    classes: dict[str, dict] = {}
    tracking = []
    disturbed = 0
    with open_database(path) as db:
        cfg = db.attrs["config"]
        sens = cfg.get("sensors", {})
        acc_fs = sens.get("acc_range_g", 16.0) * GRAVITY_MPS2
        gyr_fs = np.radians(sens.get("gyr_range_dps", 2000.0))
        mag_fs = sens.get("mag_range_uT", 800.0)
        for name in db.names:
            m = db.meta(name)
            acc = db.array(name, "truth/acc_mps2")
            gyr = db.array(name, "truth/gyr_rads")
            vel = db.array(name, "truth/vel_mps")
            sf = db.array(name, "truth/sf_mps2")
            n = acc.shape[0]
            n_tot += n
            acc_sum += acc.sum(0)
            acc_sq += (acc**2).sum(0)
            acc_max = np.maximum(acc_max, np.abs(acc).max(0))
            acc_norm_max = max(acc_norm_max, float(np.linalg.norm(acc, axis=1).max()))
            gyr_max = np.maximum(gyr_max, np.abs(gyr).max(0))
            gyr_norm_max = max(gyr_norm_max, float(np.linalg.norm(gyr, axis=1).max()))
            speed_max = max(speed_max, float(np.linalg.norm(vel, axis=1).max()))
            sf_max = max(sf_max, float(np.linalg.norm(sf, axis=1).max()))
            for key, fs in (("acc", acc_fs), ("gyr", gyr_fs), ("mag", mag_fs)):
                s = db.array(name, f"sensors/{key}_{_UNIT[key]}")
                sat[key] += int(np.sum(np.abs(s) >= fs * (1 - 1e-6)))
            c = classes.setdefault(m["kind"], {"n": 0, "duration_s": 0.0})
            c["n"] += 1
            c["duration_s"] += m["duration_s"]
            if m["tracking_rms"]:
                tracking.append((n, m["tracking_rms"]))
            disturbed += bool(m["meta"].get("disturbed", False))
        mean = acc_sum / n_tot
        std = np.sqrt(np.maximum(acc_sq / n_tot - mean**2, 0.0))
        out = {
            "database": str(path), "scenarios": len(db.names), "duration_s": n_tot / db.rate_hz, "samples": n_tot,
            "classes": classes, "disturbed_scenarios": disturbed,
            "acc_std_mps2": std.round(4).tolist(), "acc_max_mps2": acc_max.round(3).tolist(),
            "acc_norm_max_mps2": round(acc_norm_max, 3),
            "gyr_max_dps": np.degrees(gyr_max).round(1).tolist(),
            "gyr_norm_max_dps": round(float(np.degrees(gyr_norm_max)), 1),
            "speed_max_mps": round(speed_max, 3), "sf_max_g": round(sf_max / GRAVITY_MPS2, 3),
            "saturated_fraction": {k: v / (3 * n_tot) for k, v in sat.items()},
            "tracking_rms": overall_tracking(tracking) if tracking else {},
            "real_envelope": REAL_ENVELOPE,
        }
    return out


def format_stats(s: dict) -> str:
    """Plain-text table of :func:`database_stats` next to the stated real envelope."""
    env = s["real_envelope"]
    f3 = lambda v: "[" + ", ".join(f"{x:.2f}" for x in v) + "]"  # noqa: E731
    span = lambda k: f"{env[k][0]:.0f}-{env[k][1]:.0f}"  # noqa: E731
    rows = [
        ("scenarios / duration", f"{s['scenarios']} / {s['duration_s']:.1f} s", ""),
        ("acc std x,y,z (m/s^2)", f3(s["acc_std_mps2"]), ""),
        ("acc max |x|,|y|,|z| (m/s^2)", f3(s["acc_max_mps2"]), span("acc_max_mps2")),
        ("acc max norm (m/s^2)", f"{s['acc_norm_max_mps2']:.2f}", ""),
        ("specific force max (g)", f"{s['sf_max_g']:.2f}", span("sf_max_g")),
        ("rate max |x|,|y|,|z| (deg/s)", f3(s["gyr_max_dps"]), span("gyr_max_dps")),
        ("speed max (m/s)", f"{s['speed_max_mps']:.2f}", span("speed_max_mps")),
        ("saturated samples acc/gyr/mag", "/".join(f"{v:.1e}" for v in s["saturated_fraction"].values()), "0"),
    ]
    tr = s.get("tracking_rms") or {}
    if tr:
        rows.append(("tracking RMS x,y,z (m)", "[" + ", ".join(f"{tr[j]:.2e}" for j in JOINTS[:3]) + "]", ""))
        rows.append(("tracking RMS r,p,y (rad)", "[" + ", ".join(f"{tr[j]:.2e}" for j in JOINTS[3:]) + "]", ""))
    rows.append(("disturbed scenarios", str(s["disturbed_scenarios"]), ""))
    for k, v in s["classes"].items():
        rows.append((f"class {k}", f"{v['n']} scenarios, {v['duration_s']:.0f} s", ""))
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    lines = [f"{'quantity':<{w0}}  {'database':<{w1}}  real quadcopter (stated)"]
    lines += [f"{a:<{w0}}  {b:<{w1}}  {c}".rstrip() for a, b, c in rows]
    return "\n".join(lines)


FIG4_CLASSES = ("elevation", "random", "roll", "loop")


def fig4(path: str | Path, png: str | Path, classes=FIG4_CLASSES, max_s: float = 30.0) -> list[str]:
    """Fig. 4-like PNG: rows GYR (deg/s), ACC (m/s^2), RPY (deg); one column per scenario class.

    Uses the first scenario of each class present (its first ``max_s`` seconds) and the
    *sensor* gyro / accelerometer (what a flight log shows) with the true attitude.
    Returns the scenario names plotted.
    """
    import matplotlib  # lazy: heavy, only the figure needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: heavy, only the figure needs it

    with open_database(path) as db:
        picks = []
        for c in classes:
            name = next((n for n in db.names if db.kind(n) == c), None)
            if name is not None:
                picks.append(name)
        if not picks:
            picks = db.names[:4]
        fig, axes = plt.subplots(3, len(picks), figsize=(4.2 * len(picks), 7.5), squeeze=False, sharex="col")
        for j, name in enumerate(picks):
            t = db.array(name, "t_s")
            k = t <= t[0] + max_s
            gyr = np.degrees(db.array(name, "sensors/gyr_rads")[k])
            acc = db.array(name, "sensors/acc_mps2")[k]
            rpy = np.degrees(quat_to_euler(db.array(name, "truth/quat_wxyz")[k]))
            for i, (y, lab) in enumerate(((gyr, "GYR [deg/s]"), (acc, "ACC [m/s$^2$]"), (rpy, "RPY [deg]"))):
                ax = axes[i, j]
                for a, col, ax_name in zip(range(3), ("tab:red", "tab:green", "tab:blue"),
                                           ("X", "Y", "Z") if i < 2 else ("roll", "pitch", "yaw"), strict=True):
                    ax.plot(t[k], y[:, a], lw=0.6, color=col, label=ax_name)
                if j == 0:
                    ax.set_ylabel(lab)
                if i == 0:
                    ax.set_title(f"{db.kind(name)} ({name})")
                if j == len(picks) - 1:
                    ax.legend(loc="upper right", fontsize=7)
                ax.grid(alpha=0.3)
            axes[2, j].set_xlabel("time [s]")
        fig.tight_layout()
        png = Path(png)
        with atomic_path(png) as tmp:
            fig.savefig(tmp, dpi=110, format="png", metadata={"Software": None})
        plt.close(fig)
    return picks
