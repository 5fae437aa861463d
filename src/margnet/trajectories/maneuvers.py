"""Synthetic quadcopter maneuvers: the built-in trajectory source of the simulator.

Every scenario is a chain of *segments* that each start and end with zero acceleration
and jerk, so they join smoothly:

* ``cruise`` -- velocity is a uniform quintic B-spline whose control points follow a
  bounded random walk. B-splines stay inside the convex hull of their control points,
  so ``|v| <= max_speed`` and ``|a| <= max_acc`` hold *by construction* (the derivative
  of a uniform B-spline is a B-spline of the control-point differences over the knot
  spacing); vertical acceleration is kept above ``-max_down_acc`` so the thrust never
  vanishes. Position is the spline's exact antiderivative.
* ``climb`` -- fast elevation: scripted vertical velocity plateaus with the same bounds.
* ``flip`` -- a 360 deg rotation about body x (roll) or y (pitch): thrust boost, thrust
  cut to ``flip_thrust_g`` while the septic angle profile turns 2 pi, then a recovery
  burst sized so the vertical velocity returns to zero. World acceleration is
  ``g_world + T(t) z_body(t)``, i.e. the body feels only thrust.
* ``loop`` -- a vertical loop in the heading plane at constant speed; the flight-path
  angle turns 2 pi with a smoothly ramped rate ``Omega`` chosen so the centripetal
  acceleration ``v Omega`` stays between 1.3 g and ``max_acc`` (thrust positive at the top).

Attitude comes from differential flatness: the thrust axis is
``z_b = (a - g_world + R K R^T v) / |.|`` with rotor drag ``K = diag(k, k, 0)`` (1/s), solved
by fixed-point iteration, plus the commanded yaw; roll and pitch follow from ``z_b``
and yaw for the ZYX chain (pitch by a full-range ``atan2`` so loops unwrap to 2 pi).
The accelerometer of such a body reads ``f = R^T (a - g_world) = T e_z - K v_body``:
the rotor-drag term a real quadcopter's accelerometer carries. Flips ignore drag for
their ~1 s (documented simplification).

Finally all six joints are unwrapped and re-fitted with quintic interpolating splines
on a 100 Hz knot grid, and ``q_d, qd_d, qdd_d`` are that spline and its derivatives
at the output rate: derivatives are exactly consistent with the positions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline
from scipy.ndimage import uniform_filter1d

from margnet.core.errors import ConfigError
from margnet.core.frames import GRAVITY_MPS2
from margnet.core.records import Trajectory

#: scenario classes and what they contain
KINDS: dict[str, str] = {
    "hover": "hovering with slow drift, small velocity wobble and yaw turns",
    "random": "random flight: bounded-jerk velocity splines at varying accelerations",
    "elevation": "fast elevation: vertical climbs / descents up to ~10 m/s with short holds",
    "roll": "rotations about X: repeated 360 deg roll flips with thrust cut and recovery",
    "flip": "360 deg pitch flips (rotation about Y) with thrust cut and recovery",
    "loop": "repeated vertical loops at 7-11 m/s",
    "mixed": "a random sequence of cruise, climb, flip and loop segments",
}
G = GRAVITY_MPS2


@dataclass
class ManeuverConfig:
    """Knobs of the maneuver generator (SI units; ``intensity`` scales speeds and accelerations)."""

    intensity: float = 1.0
    max_speed_mps: float = 15.0
    max_acc_mps2: float = 2.0 * G
    max_down_acc_mps2: float = 0.6 * G
    max_yaw_rate_rads: float = 2.0
    drag_coeff: tuple[float, float] = (0.2, 0.45)
    flip_thrust_g: float = 0.15
    flip_duration_s: tuple[float, float] = (0.6, 1.0)
    loop_speed_mps: tuple[float, float] = (7.0, 11.0)
    knot_spacing_s: tuple[float, float] = (0.35, 1.2)
    fit_knot_hz: float = 100.0
    # 1 = physical (differential flatness). < 1 scales the flat roll / pitch of cruise, climb and transit
    # segments: a *diagnostic* emulation of the paper's replayed rough attitude (an accelerometer-corrected
    # estimate that lags the true tilt), which leaves part of the acceleration in the body-frame specific
    # force. Not a quadcopter; see docs/sim.md.
    tilt_gain: float = 1.0

    def __post_init__(self):
        if not 0 < self.intensity <= 2:
            raise ConfigError(f"maneuvers.intensity must be in (0, 2], got {self.intensity}")
        for name in ("max_speed_mps", "max_acc_mps2", "max_down_acc_mps2", "max_yaw_rate_rads", "fit_knot_hz"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"maneuvers.{name} must be positive")
        if self.max_down_acc_mps2 >= G:
            raise ConfigError("maneuvers.max_down_acc_mps2 must be below g (the thrust would vanish)")
        for name in ("drag_coeff", "flip_duration_s", "loop_speed_mps", "knot_spacing_s"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ConfigError(f"maneuvers.{name}: need 0 <= low <= high, got ({lo}, {hi})")
        if min(self.flip_duration_s) <= 0 or min(self.knot_spacing_s) <= 0:
            raise ConfigError("maneuvers.flip_duration_s and knot_spacing_s must be positive")
        if self.loop_speed_mps[0] <= 0:
            raise ConfigError("maneuvers.loop_speed_mps must be positive")
        if self.loop_speed_mps[1] > self.max_speed_mps:
            raise ConfigError("maneuvers.loop_speed_mps exceeds max_speed_mps")
        if not 0 < self.flip_thrust_g < 1:
            raise ConfigError(f"maneuvers.flip_thrust_g must be in (0, 1), got {self.flip_thrust_g}")
        if self.max_acc_mps2 < 1.3 * G:
            raise ConfigError("maneuvers.max_acc_mps2 must be >= 1.3 g (loops need it)")
        if not 0 <= self.tilt_gain <= 1:
            raise ConfigError(f"maneuvers.tilt_gain must be in [0, 1], got {self.tilt_gain}")


@dataclass
class _Seg:
    """Design signals of one segment on the output grid (n samples, the first at the entry time)."""

    kind: str
    acc: np.ndarray  # (n, 3) world
    vel: np.ndarray  # (n, 3)
    pos: np.ndarray  # (n, 3), relative to the entry point
    yaw: np.ndarray  # (n,)
    rp: np.ndarray | None = None  # (n, 2) explicit roll, pitch (None: flatness)
    info: dict = field(default_factory=dict)


def septic(tau):
    """Smooth 0 -> 1 step with zero 1st..3rd derivatives at both ends; returns (s, ds/dtau, d2s/dtau2)."""
    t = np.clip(tau, 0.0, 1.0)
    # rounding takes the polynomial a few ulp past 1 just below t = 1; the step must stay in [0, 1]
    s = np.minimum(35 * t**4 - 84 * t**5 + 70 * t**6 - 20 * t**7, 1.0)
    ds = 140 * t**3 - 420 * t**4 + 420 * t**5 - 140 * t**6
    d2 = 420 * t**2 - 1680 * t**3 + 2100 * t**4 - 840 * t**5
    return s, ds, d2


def _cumtrapz(y, dt):
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * dt, axis=0)
    return out


class Generator:
    """Builds segments for one scenario from a seeded generator."""

    def __init__(self, cfg: ManeuverConfig, rng: np.random.Generator, rate_hz: float = 1000.0):
        self.cfg, self.rng = cfg, rng
        self.dt = 1.0 / rate_hz
        k = cfg.intensity
        self.vmax = min(cfg.max_speed_mps, cfg.max_speed_mps * k)
        self.amax = min(cfg.max_acc_mps2, cfg.max_acc_mps2 * k)
        self.adown = min(cfg.max_down_acc_mps2, cfg.max_down_acc_mps2 * k)
        self.drag = float(rng.uniform(*cfg.drag_coeff))

    # -- velocity splines ------------------------------------------------------------------
    def _spline_seg(self, kind, ctrl, h, v_in, yaw_ctrl=None, yaw_in=0.0):
        """Segment whose velocity is the uniform quintic B-spline of ``ctrl`` (m, 3), knot spacing h.

        Six copies of ``v_in`` lead the control points so the segment starts at ``v_in``
        with zero acceleration and jerk; six copies of the last point end it likewise.
        """
        k = 5
        c = np.vstack([np.repeat(v_in[None], k + 1, 0), ctrl, np.repeat(ctrl[-1:], k, 0)])
        n_c = c.shape[0]
        knots = (np.arange(n_c + k + 1) - k) * h  # domain [0, (n_c - k) h]
        span = (n_c - k) * h
        n = max(int(round(span / self.dt)), 2)
        t = np.arange(n) * self.dt
        sp = BSpline(knots, c, k, extrapolate=False)
        vel = sp(t)
        acc = sp.derivative()(t)
        anti = sp.antiderivative()
        pos = anti(t) - anti(0.0)
        if yaw_ctrl is None:
            yaw = np.full(n, yaw_in)
        else:
            yc = np.concatenate([np.full(k + 1, yaw_in), yaw_ctrl, np.full(k, yaw_ctrl[-1])])
            # pad / trim so the yaw spline spans the same domain
            if yc.shape[0] < n_c:
                yc = np.concatenate([yc, np.full(n_c - yc.shape[0], yc[-1])])
            yaw = BSpline(knots, yc[:n_c], k, extrapolate=False)(t)
        return _Seg(kind, acc, vel, pos, yaw, info={"h_s": h})

    def _walk(self, m, h, v_in, vmax, amax, vz_max=None, pull=0.3, horiz_scale=1.0):
        """Bounded random walk of ``m`` velocity control points (speed <= vmax, |dv| <= amax h)."""
        r = self.rng
        c = np.empty((m, 3))
        cur = v_in.astype(float).copy()
        target = np.zeros(3)
        for i in range(m):
            if i % 3 == 0:
                d = r.normal(size=3)
                d[:2] *= horiz_scale
                target = d / max(np.linalg.norm(d), 1e-9) * vmax * r.uniform(0.0, 1.0)
                if vz_max is not None:
                    target[2] = np.clip(target[2], -vz_max, vz_max)
            step = pull * (target - cur) + r.normal(size=3) * 0.15 * amax * h
            nrm = np.linalg.norm(step)
            if nrm > amax * h:
                step *= amax * h / nrm
            step[2] = max(step[2], -self.adown * h)
            nxt = cur + step
            sp = np.linalg.norm(nxt)
            if sp > vmax:  # projection onto the ball is non-expansive: |step| stays bounded
                nxt *= vmax / sp
            if vz_max is not None:
                nxt[2] = np.clip(nxt[2], -vz_max, vz_max)
            # the projection could make the vertical step more negative than allowed
            nxt[2] = max(nxt[2], cur[2] - self.adown * h)
            c[i] = cur = nxt
        return c

    def _yaw_walk(self, m, h, yaw_in, rate):
        r = self.rng
        y = np.empty(m)
        cur, tgt_rate = yaw_in, 0.0
        for i in range(m):
            if i % 4 == 0:
                tgt_rate = r.uniform(-rate, rate)
            cur += tgt_rate * h
            y[i] = cur
        return y

    def cruise(self, dur, v_in, yaw_in, style="random"):
        cfg, r = self.cfg, self.rng
        if style == "hover":
            h = r.uniform(0.8, 1.5)
            vmax, amax, rate = 0.6, 1.5, 0.3 * cfg.max_yaw_rate_rads
        else:
            h = r.uniform(*cfg.knot_spacing_s) / np.sqrt(cfg.intensity)
            vmax = self.vmax * r.uniform(0.4, 1.0)
            amax = self.amax * r.uniform(0.3, 1.0)
            rate = cfg.max_yaw_rate_rads * r.uniform(0.1, 1.0)
        m = max(int(np.ceil(dur / h)) - 6, 1)  # the spline spans (m + 6) h
        h = min(h, dur / (m + 6))  # short segments get a finer knot grid instead of running long
        ctrl = self._walk(m, h, v_in, vmax, amax, vz_max=0.5 * vmax)
        yaw = self._yaw_walk(m, h, yaw_in, rate)
        return self._spline_seg("cruise", ctrl, h, v_in, yaw, yaw_in)

    def transit(self, v_in, v_out, yaw_in):
        """Bounded-acceleration change of velocity from ``v_in`` to ``v_out`` (used before flips / loops)."""
        h = 0.3
        dv = v_out - v_in
        a = 0.5 * self.amax
        steps = max(int(np.ceil(np.linalg.norm(dv) / (a * h))), 1)
        if dv[2] < 0:
            steps = max(steps, int(np.ceil(-dv[2] / (self.adown * h))))
        ctrl = v_in + dv * (np.arange(1, steps + 1) / steps)[:, None]
        return self._spline_seg("transit", ctrl, h, v_in, None, yaw_in)

    def climb(self, v_in, yaw_in):
        """Fast elevation: ramp to a vertical speed, hold, come back (up or down)."""
        r = self.rng
        h = 0.35
        up = r.random() < 0.6
        vz = (r.uniform(4.0, 10.0) if up else -r.uniform(2.0, 6.0)) * min(1.0, self.cfg.intensity)
        a_up = min(self.amax, 1.5 * G)
        hold = int(r.integers(2, 8))

        def ramp(a, b):
            lim = a_up if b[2] > a[2] else self.adown
            steps = max(int(np.ceil(abs(b[2] - a[2]) / (0.8 * lim * h))), 1)
            return [a + (b - a) * s / steps for s in range(1, steps + 1)]

        level = np.array([v_in[0], v_in[1], 0.0])
        peak = np.array([v_in[0], v_in[1], vz])
        pts = ramp(v_in, peak) + [peak] * hold + ramp(peak, level)
        seg = self._spline_seg("climb", np.array(pts), h, v_in, None, yaw_in)
        seg.info.update(vz_mps=float(vz))
        return seg

    def flip(self, yaw_in, axis="roll"):
        """360 deg flip about body x (roll) or y (pitch), entered and left at rest with a = 0.

        Phases (septic edges of ``t_edge``): thrust boost (climb), thrust cut to
        ``flip_thrust_g`` while the angle turns 2 pi, recovery burst. The burst amplitude
        is solved so the vertical velocity ends at zero (it is linear in it); the burst
        is lengthened while the amplitude would exceed 0.8 ``max_acc``.
        """
        cfg, r, dt = self.cfg, self.rng, self.dt
        k = min(1.0, cfg.intensity)
        t_rot = r.uniform(*cfg.flip_duration_s) / max(k, 0.5)
        a_boost = r.uniform(0.6, 1.0) * G * k
        t_boost, t_edge = 0.35, 0.12
        sign = r.choice([-1.0, 1.0])
        t0 = t_boost + 2 * t_edge  # rotation start
        t1 = t0 + t_rot + t_edge  # recovery start
        T_min = cfg.flip_thrust_g * G

        def profile(t_arr):
            n = int(round((t1 + t_arr + t_edge) / dt))
            t = np.arange(n) * dt

            def plateau(a, b):
                return septic((t - a) / t_edge)[0] * (1 - septic((t - b) / t_edge)[0])

            ang = 2 * np.pi * sign * septic((t - t0) / t_rot)[0]
            c, s = np.cos(ang), np.sin(ang)
            # body z in the heading frame: roll turns it in the y-z plane, pitch in x-z
            zb = np.column_stack([np.zeros(n), -s, c]) if axis == "roll" else np.column_stack([s, np.zeros(n), c])
            thrust0 = G + a_boost * plateau(0.0, t_boost) - (G - T_min) * plateau(t0 - t_edge, t0 + t_rot)
            arrest = plateau(t1, t1 + t_arr)
            A = -np.trapezoid(thrust0 * zb[:, 2] - G, dx=dt) / np.trapezoid(arrest * zb[:, 2], dx=dt)
            return n, ang, zb, thrust0 + A * arrest, A

        t_arr = 0.35
        n, ang, zb, thrust, A = profile(t_arr)
        for _ in range(20):
            if A <= 0.8 * self.amax:
                break
            t_arr *= 1.2 * A / (0.8 * self.amax)
            n, ang, zb, thrust, A = profile(t_arr)
        acc_h = thrust[:, None] * zb
        acc_h[:, 2] -= G
        cy, sy = np.cos(yaw_in), np.sin(yaw_in)
        Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
        acc = acc_h @ Rz.T
        vel = _cumtrapz(acc, dt)
        pos = _cumtrapz(vel, dt)
        rp = np.zeros((n, 2))
        rp[:, 0 if axis == "roll" else 1] = ang
        return _Seg("flip", acc, vel, pos, np.full(n, yaw_in), rp,
                    info={"axis": axis, "sign": float(sign), "t_rot_s": float(t_rot), "recovery_mps2": float(A),
                          "duration_s": float(n * dt),
                          "peak_rate_rads": float(2 * np.pi * 35 / 16 / t_rot)})

    def loop(self, speed, yaw_in, n_loops=1):
        """Vertical loop(s) in the heading plane at constant ``speed``, entered from level flight."""
        r, dt = self.rng, self.dt
        acc_c = r.uniform(1.3 * G, min(self.cfg.max_acc_mps2, 1.9 * G))
        omega = acc_c / speed
        t_r = 0.6
        sign = 1.0  # nose-up loop (pitch decreases in FLU)
        total_angle = 2 * np.pi * n_loops
        t_c = total_angle / omega - t_r  # each ramp sweeps omega t_r / 2
        if t_c < 0:
            t_c, omega = 0.0, total_angle / t_r
        total = 2 * t_r + t_c
        n = int(round(total / dt))
        t = np.arange(n) * dt
        s_up = septic(t / t_r)
        s_dn = septic((t - t_r - t_c) / t_r)
        rate = omega * (s_up[0] - s_dn[0])
        gam = _cumtrapz(rate, dt)
        # rescale so the path angle ends exactly at 2 pi n (the grid integral is off by O(dt^2))
        f = total_angle / gam[-1]
        gam, rate = sign * gam * f, sign * rate * f
        cg, sg = np.cos(gam), np.sin(gam)
        v_h = speed * np.column_stack([cg, np.zeros(n), sg])
        a_h = speed * rate[:, None] * np.column_stack([-sg, np.zeros(n), cg])
        cy, sy = np.cos(yaw_in), np.sin(yaw_in)
        Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
        vel, acc = v_h @ Rz.T, a_h @ Rz.T
        pos = _cumtrapz(vel, dt)
        return _Seg("loop", acc, vel, pos, np.full(n, yaw_in),
                    info={"speed_mps": float(speed), "centripetal_mps2": float(acc_c), "loops": int(n_loops),
                          "radius_m": float(speed / omega)})


def flat_attitude(acc, vel, yaw, drag: float, iters: int = 4):
    """Roll and pitch (rad) of a quadcopter flying ``acc`` (world, m/s^2) at ``vel`` with heading ``yaw``.

    Thrust axis ``z_b ~ a - g_world + R K R^T v`` with rotor drag ``K = diag(k, k, 0)``;
    fixed-point iteration on ``R`` (converges fast: the drag term is a few m/s^2 against
    a thrust of ~g). Pitch uses a full-range atan2 (unwrapped by the caller) so that
    loops, where the thrust axis turns through the horizontal, stay continuous.
    """
    n = acc.shape[0]
    cy, sy = np.cos(yaw), np.sin(yaw)
    thrust = acc.copy()
    thrust[:, 2] += G
    roll = np.zeros(n)
    pitch = np.zeros(n)
    for _ in range(iters):
        # heading-frame thrust vector: t' = Rz(-yaw) t
        tx = cy * thrust[:, 0] + sy * thrust[:, 1]
        ty = -sy * thrust[:, 0] + cy * thrust[:, 1]
        tz = thrust[:, 2]
        pitch = np.arctan2(tx, tz)
        roll = np.arctan2(-ty, tx * np.sin(pitch) + tz * np.cos(pitch))
        if drag == 0:
            break
        R = _rot_zyx(roll, pitch, yaw)
        vb = np.einsum("nji,nj->ni", R, vel)
        vb[:, 2] = 0.0
        thrust = acc + np.einsum("nij,nj->ni", R, drag * vb)
        thrust[:, 2] += G
    return roll, pitch


def _rot_zyx(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
        np.stack([-sp, cp * sr, cp * cr], -1),
    ], -2)


def _plan(kind: str, dur: float, gen: Generator):
    """Sequence of segments filling at least ``dur`` seconds for scenario class ``kind``."""
    r = gen.rng
    segs: list[_Seg] = []
    v = np.zeros(3)
    yaw = float(r.uniform(-np.pi, np.pi))
    elapsed = 0.0

    def add(seg):
        nonlocal v, yaw, elapsed
        segs.append(seg)
        v = seg.vel[-1].copy()
        yaw = float(seg.yaw[-1])
        elapsed += seg.acc.shape[0] * gen.dt

    add(gen.cruise(r.uniform(2.0, 4.0), v, yaw, "hover"))  # every scenario starts from a hover
    while elapsed < dur:
        if kind == "hover":
            add(gen.cruise(dur - elapsed + 1.0, v, yaw, "hover"))
        elif kind == "random":
            add(gen.cruise(min(dur - elapsed + 1.0, r.uniform(10, 40)), v, yaw, "random"))
        elif kind == "elevation":
            add(gen.climb(v, yaw))
            if r.random() < 0.5:
                add(gen.cruise(r.uniform(2, 6), v, yaw, "hover"))
        elif kind in ("roll", "flip"):
            add(gen.transit(v, np.zeros(3), yaw))
            add(gen.cruise(r.uniform(1.0, 3.0), v, yaw, "hover"))
            add(gen.transit(v, np.zeros(3), yaw))
            for _ in range(int(r.integers(1, 3))):
                add(gen.flip(yaw, "roll" if kind == "roll" else "pitch"))
            if r.random() < 0.5:
                add(gen.cruise(r.uniform(3, 8), v, yaw, "random"))
        elif kind == "loop":
            lo, hi = gen.cfg.loop_speed_mps
            speed = r.uniform(lo, hi)
            head = np.array([np.cos(yaw), np.sin(yaw), 0.0]) * speed
            add(gen.transit(v, head, yaw))
            add(gen.loop(speed, yaw, int(r.integers(1, 4))))
            add(gen.transit(v, np.zeros(3), yaw))
            add(gen.cruise(r.uniform(2, 6), v, yaw, "random" if r.random() < 0.5 else "hover"))
        elif kind == "mixed":
            choice = r.choice(["random", "hover", "climb", "roll", "pitch", "loop"])
            if choice in ("random", "hover"):
                add(gen.cruise(r.uniform(4, 15), v, yaw, choice))
            elif choice == "climb":
                add(gen.climb(v, yaw))
            elif choice in ("roll", "pitch"):
                add(gen.transit(v, np.zeros(3), yaw))
                add(gen.flip(yaw, choice))
            else:
                lo, hi = gen.cfg.loop_speed_mps
                speed = r.uniform(lo, hi)
                add(gen.transit(v, np.array([np.cos(yaw), np.sin(yaw), 0.0]) * speed, yaw))
                add(gen.loop(speed, yaw, 1))
        else:  # pragma: no cover - validated by check_kind
            raise ConfigError(f"unknown scenario class {kind!r}")
    return segs


def check_kind(kind: str) -> str:
    """Return ``kind`` or raise a one-line ConfigError listing the valid classes."""
    if kind not in KINDS:
        raise ConfigError(f"unknown scenario class {kind!r} (valid: {', '.join(KINDS)})")
    return kind


def generate(kind: str, duration_s: float, seed, cfg: ManeuverConfig | None = None, rate_hz: float = 1000.0,
             name: str | None = None, p0=(0.0, 0.0, 0.0)) -> Trajectory:
    """One scenario's desired bench trajectory.

    Parameters
    ----------
    kind : str
        Scenario class, one of :data:`KINDS`.
    duration_s : float
        Length (s); the trajectory has ``round(duration_s * rate_hz)`` samples.
    seed : int or numpy SeedSequence / Generator
        Randomness of this scenario only.
    cfg : ManeuverConfig
        Limits and shapes.
    rate_hz : float
        Output sample rate (Hz), the bench's rate.

    Returns
    -------
    Trajectory
        ``q_d = [x, y, z, roll, pitch, yaw]`` (m, rad; unwrapped) with consistent
        ``qd_d``, ``qdd_d``; ``meta`` lists the segments and the drag coefficient.
    """
    cfg = cfg or ManeuverConfig()
    check_kind(kind)
    if not duration_s > 0:
        raise ConfigError(f"scenario duration must be positive, got {duration_s}")
    if not rate_hz >= cfg.fit_knot_hz:
        raise ConfigError(f"sample rate {rate_hz} Hz is below maneuvers.fit_knot_hz ({cfg.fit_knot_hz} Hz)")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    gen = Generator(cfg, rng, rate_hz)
    segs = _plan(kind, duration_s, gen)
    n = int(round(duration_s * rate_hz))
    dt = gen.dt
    # concatenate: each segment's first sample is the previous one's end, so drop it
    acc, vel, pos, yaw, rp, flat, gain = [], [], [], [], [], [], []
    p = np.asarray(p0, dtype=float)
    log = []
    t_cur = 0.0
    for i, s in enumerate(segs):
        sl = slice(0 if i == 0 else 1, None)
        acc.append(s.acc[sl])
        vel.append(s.vel[sl])
        pos.append(p + s.pos[sl])
        p = p + s.pos[-1]
        yaw.append(s.yaw[sl])
        m = s.acc[sl].shape[0]
        rp.append(np.zeros((m, 2)) if s.rp is None else s.rp[sl])
        flat.append(np.full(m, s.rp is None))
        gain.append(np.full(m, 1.0 if s.kind in ("loop", "flip") else cfg.tilt_gain))
        log.append({"kind": s.kind, "t0_s": round(t_cur, 6), **s.info})
        t_cur += m * dt
    acc, vel, pos = (np.concatenate(a)[:n] for a in (acc, vel, pos))
    yaw, rp, flat, gain = (np.concatenate(a)[:n] for a in (yaw, rp, flat, gain))
    roll, pitch = flat_attitude(acc, vel, yaw, gen.drag)
    if cfg.tilt_gain != 1.0:
        # 0.5-s moving average: the gain changes smoothly where loops and flips begin and end
        gain = uniform_filter1d(gain, max(int(0.5 * rate_hz), 1), mode="nearest")
        roll, pitch = gain * roll, gain * pitch
    roll = np.where(flat, roll, rp[:, 0])
    pitch = np.where(flat, pitch, rp[:, 1])
    q = np.column_stack([pos, np.unwrap(roll), np.unwrap(pitch), yaw])
    t = np.arange(n) * dt
    q_d, qd_d, qdd_d = _refit(t, q, rate_hz, cfg.fit_knot_hz)
    meta = {"drag_coeff": gen.drag, "intensity": cfg.intensity, "segments": log,
            "max_speed_mps": float(np.linalg.norm(vel, axis=1).max()),
            "max_acc_mps2": float(np.linalg.norm(acc, axis=1).max())}
    return Trajectory(name=name or kind, kind=kind, rate_hz=rate_hz, t_s=t, q_d=q_d, qd_d=qd_d, qdd_d=qdd_d,
                      meta=meta)


def _refit(t, q, rate_hz: float, knot_hz: float):
    """Quintic interpolating spline through ``q`` at ``knot_hz``; value and two derivatives on ``t``."""
    step = max(int(round(rate_hz / knot_hz)), 1)
    idx = np.arange(0, t.shape[0], step)
    if idx[-1] != t.shape[0] - 1:
        idx = np.append(idx, t.shape[0] - 1)
    if idx.shape[0] < 6:
        idx = np.arange(t.shape[0])
    sp = make_interp_spline(t[idx], q[idx], k=min(5, idx.shape[0] - 1))
    return sp(t), sp(t, 1), sp(t, 2)


def resample(tr: Trajectory, rate_hz: float) -> Trajectory:
    """A trajectory at another rate: quintic spline through ``q_d``, derivatives from the spline."""
    if abs(tr.rate_hz - rate_hz) < 1e-9 * rate_hz:
        return tr
    n = int(np.floor((tr.t_s[-1] - tr.t_s[0]) * rate_hz)) + 1
    t = tr.t_s[0] + np.arange(n) / rate_hz
    sp = make_interp_spline(tr.t_s, tr.q_d, k=5 if tr.n > 5 else tr.n - 1)
    return Trajectory(name=tr.name, kind=tr.kind, rate_hz=rate_hz, t_s=t - t[0], q_d=sp(t), qd_d=sp(t, 1),
                      qdd_d=sp(t, 2), meta={**tr.meta, "resampled_from_hz": tr.rate_hz})
