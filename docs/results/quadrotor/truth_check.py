"""Per-flight check of the GNSS truth (docs/real.md): clock offset, its correlation, and the agreement
of the smoothed truth acceleration with the IMU's own world-frame acceleration in the same band.

    .venv/bin/python docs/results/quadrotor/truth_check.py [../shared/data/quadrotor/horizontal]
"""

import sys

import numpy as np

from margnet.core.frames import GRAVITY_MPS2, quat_from_euler, quat_rotate
from margnet.io.quadrotor import list_flights, read_flight
from margnet.real.gnss import band_limit, flight_truth

root = sys.argv[1] if len(sys.argv) > 1 else "../shared/data/quadrotor/horizontal"
print("| flight | s | offset s | offset r | r(X) | r(Y) | rms X/Y m/s2 |")
print("|---|---:|---:|---:|---:|---:|---|")
rs = []
for d in list_flights(root):
    marg, truth = read_flight(d)
    ft = flight_truth(marg, truth)
    aw = quat_rotate(quat_from_euler(np.radians(truth.meta["imu_euler_deg"])), marg.acc_mps2) - [0, 0, GRAVITY_MPS2]
    awf = band_limit(aw, marg.rate_hz, ft.cutoff_hz)[ft.valid]
    a = ft.acc_mps2[ft.valid]
    r = [np.corrcoef(a[:, j], awf[:, j])[0, 1] for j in (0, 1)]
    rms = np.sqrt(np.mean((a - awf)[:, :2] ** 2, axis=0))
    rs.append(r)
    print(f"| {d.name} | {marg.t_s[-1]:.1f} | {ft.offset_s:+.3f} | {ft.offset_r:.4f} | {r[0]:.3f} | {r[1]:.3f} | "
          f"{rms[0]:.2f} / {rms[1]:.2f} |")
rs = np.array(rs)
print(f"\nmedian r(X) {np.median(rs[:, 0]):.3f}, r(Y) {np.median(rs[:, 1]):.3f}; min {rs.min():.3f}")
