"""Scenario builders shared by several test modules (not a test module).

* :func:`motion_scenario`: a database scenario from a closed-form motion, with noisy sensors;
* :func:`gentle_flight`: a gentle sum-of-sines flight (the default estimator's tests);
* :func:`sines_scenario`: sum-of-sines translation and attitude (the experiment / CLI tests);
* :func:`synthetic_scenario`: a scenario from :func:`margnet.filters.synth.synthetic_marg` output.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from margnet.core.frames import G_WORLD_MPS2, euler_rates_to_body_rates, quat_from_euler, quat_rotate_inv
from margnet.core.records import MargRecord, Scenario, TruthRecord

#: Earth field, world ENU (uT), roughly central Europe.
EARTH_UT = np.array([0.0, 20.0, -43.0])


def motion_scenario(name: str, t, pos, vel, acc, rpy, gyr, rng, earth_uT, *, rate: float, kind: str = "test",
                    meta: dict | None = None, acc_bias: float = 0.0) -> Scenario:
    """Scenario of a known motion (world ENU pos_m, vel_mps, acc_mps2; ZYX rpy rad; body gyr rad/s).

    Sensors: specific force ``R^T (a - g)`` + N(0, 0.05) m/s^2 (+ ``acc_bias``), gyro + N(0, 0.002)
    rad/s, magnetometer ``R^T earth_uT`` + N(0, 0.3) uT, barometer altitude + N(0, 0.1) m, drawn
    from ``rng`` in that order.
    """
    q = quat_from_euler(rpy)
    sf = quat_rotate_inv(q, acc - G_WORLD_MPS2)
    mag = quat_rotate_inv(q, np.broadcast_to(earth_uT, (len(t), 3)))
    truth = TruthRecord(t_s=t, pos_m=pos, vel_mps=vel, acc_mps2=acc, quat_wxyz=q, gyr_rads=gyr, sf_mps2=sf,
                        mag_uT=mag, joints=np.hstack([pos, rpy]), rate_hz=rate)
    acc_m = sf + 0.05 * rng.normal(size=sf.shape)
    if acc_bias:
        acc_m = acc_m + acc_bias
    marg = MargRecord(t_s=t, acc_mps2=acc_m, gyr_rads=gyr + 0.002 * rng.normal(size=gyr.shape),
                      mag_uT=mag + 0.3 * rng.normal(size=mag.shape), rate_hz=rate,
                      baro_m=pos[:, 2] + 0.1 * rng.normal(size=len(t)))
    return Scenario(name=name, kind=kind, truth=truth, marg=marg, meta={} if meta is None else meta)


def sines_scenario(name: str, seconds: float, rng, rate: float = 1000.0) -> Scenario:
    """Sum-of-sines translation and attitude (closed form), noisy sensors, accelerometer biased by 0.1 m/s^2."""
    t = np.arange(int(round(seconds * rate))) / rate
    w = 2 * np.pi * rng.uniform(0.1, 0.6, size=(3, 3))
    amp, ph = rng.uniform(0.3, 2.0, size=(3, 3)), rng.uniform(0, 6.3, (3, 3))
    arg = w[None] * t[:, None, None] + ph[None]
    pos, vel, acc = (amp * np.sin(arg)).sum(-1), (amp * w * np.cos(arg)).sum(-1), (-amp * w**2 * np.sin(arg)).sum(-1)
    fr, ar, pr = 2 * np.pi * rng.uniform(0.1, 0.4, 3), np.array([0.4, 0.3, 1.5]), rng.uniform(0, 6.3, 3)
    rpy, rpy_dot = ar * np.sin(fr * t[:, None] + pr), ar * fr * np.cos(fr * t[:, None] + pr)
    gyr = euler_rates_to_body_rates(rpy, rpy_dot)
    return motion_scenario(name, t, pos, vel, acc, rpy, gyr, rng, EARTH_UT, rate=rate, kind="eval-test",
                           acc_bias=0.1)


def synthetic_scenario(name: str, rec: MargRecord, q, a, kind: str = "synthetic", meta: dict | None = None) -> Scenario:
    """Scenario of ``rec, q, a = synthetic_marg(...)``: zero position / velocity, zero barometer.

    The database format needs a barometer channel, hence the zeros.
    """
    n = rec.n
    z = np.zeros((n, 3))
    truth = TruthRecord(t_s=rec.t_s, pos_m=z, vel_mps=z, acc_mps2=a, quat_wxyz=q, gyr_rads=rec.gyr_rads,
                        sf_mps2=rec.acc_mps2, mag_uT=rec.mag_uT, joints=np.zeros((n, 6)), rate_hz=rec.rate_hz)
    marg = dataclasses.replace(rec, baro_m=np.zeros(n))
    return Scenario(name=name, kind=kind, truth=truth, marg=marg, meta={} if meta is None else meta)


def gentle_flight(name: str, seconds: float, rng, rate: float = 1000.0):
    """A gentle simulated flight: sum-of-sines translation (0.1-0.5 m, periods 2-6 s) and attitude, noisy sensors."""
    t = np.arange(int(round(seconds * rate))) / rate
    w = 2 * np.pi / rng.uniform(2.0, 6.0, size=(3, 2))
    amp, ph = rng.uniform(0.1, 0.5, size=(3, 2)), rng.uniform(0, 6.3, (3, 2))
    arg = w[None] * t[:, None, None] + ph[None]
    pos, vel, acc = (amp * np.sin(arg)).sum(-1), (amp * w * np.cos(arg)).sum(-1), (-amp * w**2 * np.sin(arg)).sum(-1)
    fr, ar, pr = 2 * np.pi / rng.uniform(3.0, 8.0, 3), np.array([0.2, 0.2, 1.0]), rng.uniform(0, 6.3, 3)
    rpy, rpy_dot = ar * np.sin(fr * t[:, None] + pr), ar * fr * np.cos(fr * t[:, None] + pr)
    return motion_scenario(name, t, pos, vel, acc, rpy, euler_rates_to_body_rates(rpy, rpy_dot), rng, EARTH_UT,
                           rate=rate, acc_bias=0.05)
