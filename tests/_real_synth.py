"""Synthetic MARG logs of a known motion for the real-data tests (not a test module).

The truth is analytic (windowed sines: at rest for the first ``rest_s`` seconds, then
moving); accelerometer = specific force ``R^T (a - g_world)``, gyro = body rate,
magnetometer = ``R^T h_E``, barometer = true altitude.
"""

from __future__ import annotations

import numpy as np

from margnet.core.frames import G_WORLD_MPS2, euler_rates_to_body_rates, quat_from_euler, quat_rotate_inv
from margnet.core.records import MargRecord

#: Earth field in world ENU (uT): north and down components (Szeged-like inclination)
H_EARTH_UT = np.array([0.0, 21.0, -43.0])


def _window(t, t0, t1):
    """Quintic smoothstep 0 -> 1 over [t0, t1] (C2, so accelerations start from zero)."""
    s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def truth(duration_s=60.0, rate_hz=1000.0, rest_s=2.0, pos_amp=(1.0, 0.8, 0.3), ang_amp_deg=(20.0, 15.0, 60.0),
          seed=0):
    """Known motion: dict of t_s, pos_m, acc_mps2 (world), euler_rad, quat_wxyz, gyr_rads (body)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration_s * rate_hz)) / rate_hz
    w = _window(t, rest_s, rest_s + 2.0)

    def sig(amp):
        f = rng.uniform(0.15, 0.8, size=3)
        ph = rng.uniform(0, 2 * np.pi, size=3)
        return amp * w * np.mean([np.sin(2 * np.pi * fk * t + pk) - np.sin(pk) for fk, pk in zip(f, ph, strict=True)],
                               axis=0)

    pos = np.column_stack([sig(a) for a in pos_amp])
    eul = np.column_stack([sig(np.deg2rad(a)) for a in ang_amp_deg])
    dt = 1.0 / rate_hz
    vel = np.gradient(pos, dt, axis=0)
    acc = np.gradient(vel, dt, axis=0)
    eul_d = np.gradient(eul, dt, axis=0)
    q = quat_from_euler(eul)
    return {"t_s": t, "pos_m": pos, "vel_mps": vel, "acc_mps2": acc, "euler_rad": eul, "quat_wxyz": q,
            "gyr_rads": euler_rates_to_body_rates(eul, eul_d), "rate_hz": rate_hz}


def marg_from_truth(tr, acc_bias=(0.0, 0.0, 0.0), noise=0.0, seed=1, baro_noise_m=0.0) -> MargRecord:
    """Sensor readings of a truth dict (body FLU, SI), optionally biased / noisy."""
    rng = np.random.default_rng(seed)
    q = tr["quat_wxyz"]
    n = q.shape[0]
    sf = quat_rotate_inv(q, tr["acc_mps2"] - G_WORLD_MPS2) + np.asarray(acc_bias)
    mag = quat_rotate_inv(q, np.broadcast_to(H_EARTH_UT, (n, 3)))
    gyr = tr["gyr_rads"].copy()
    if noise:
        sf = sf + noise * 0.05 * rng.standard_normal((n, 3))
        gyr = gyr + noise * 0.005 * rng.standard_normal((n, 3))
        mag = mag + noise * 0.3 * rng.standard_normal((n, 3))
    baro = tr["pos_m"][:, 2] + baro_noise_m * rng.standard_normal(n)
    return MargRecord(t_s=tr["t_s"].copy(), acc_mps2=sf, gyr_rads=gyr, mag_uT=mag, rate_hz=tr["rate_hz"],
                      baro_m=baro, source="synthetic")


def crop_broad(src, dst, pre_s: float = 5.0, dur_s: float = 45.0):
    """Write a BROAD trial cut to ``dur_s`` seconds from ``pre_s`` before its movement phase as ``.hdf5``."""
    import h5py

    from margnet.io.broad import read_broad

    tr = read_broad(src)
    fs = tr.rate_hz
    k0 = max(0, int(np.argmax(tr.movement)) - int(pre_s * fs))
    sl = slice(k0, k0 + int(dur_s * fs))
    with h5py.File(dst, "w") as f:
        for key, a in (("imu_gyr", tr.marg.gyr_rads), ("imu_acc", tr.marg.acc_mps2), ("imu_mag", tr.marg.mag_uT),
                       ("opt_quat", tr.opt_quat), ("opt_pos", tr.opt_pos)):
            f[key] = a[sl]
        f["movement"] = tr.movement[sl].astype(np.uint8)
        f["sampling_rate"] = fs
    return dst
