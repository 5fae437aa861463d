"""6-DOF test bench (paper eq. 1-2): a serial chain carrying the MARG unit, PID per joint.

Kinematic chain (base to tip): three prismatic carriages along world x, y, z, then a
gimbal of three revolute joints: yaw about the vertical, pitch about the yawed y axis,
roll about the pitched x axis (the ZYX Euler chain, ``R = Rz(yaw) Ry(pitch) Rx(roll)``).
All gimbal axes intersect at the MARG unit, so the prismatic coordinates *are* the MARG
position and the gimbal angles *are* its ZYX Euler angles. Public arrays use the joint
order of :class:`margnet.core.records.Trajectory`: ``[x, y, z, roll, pitch, yaw]``; the kernels
use the chain order ``[x, y, z, yaw, pitch, roll]`` internally.

Dynamics. Each link ``i`` has mass ``m_i``, centre-of-mass offset ``c_i`` (m, link frame)
and inertia ``I_i`` about its CoM (kg m^2, link frame). With CoM Jacobians ``Jv_i`` and
angular Jacobians ``Jw_i`` the Lagrangian gives

    M(q) qdd + V(q, qd) = tau_a - tau_f
    M(q)     = sum_i m_i Jv_i^T Jv_i + Jw_i^T I_i^w Jw_i
    V(q, qd) = sum_i Jv_i^T m_i (Jv_i' qd - g) + Jw_i^T (I_i^w Jw_i' qd + w_i x I_i^w w_i)

(the Jacobian-transpose / Newton-Euler form of the Euler-Lagrange equations; the tests
check ``M`` and ``V`` against finite differences of the kinetic and potential energy).
A gimbal CoM offset couples rotation and translation and makes gravity torques, so the
gravity term of eq. 2 matters. Friction per joint: ``tau_f = Fs tanh(qd / vs) + Fv qd``
(static, smoothed so the ODE stays Lipschitz, plus viscous).

Control (eq. 2). ``control="pid"`` is eq. 2 literally: ``tau = Kp e + Ki int(e) - Kd qd + V``.
``control="pid_ff"`` (default) adds feed-forward, a computed-torque PID
``tau = M^ (qdd_d + Kd e' + Kp e + Ki int(e)) + V^ + tau_f^`` whose model ``M^, V^, tau_f^`` is
the plant's scaled by ``1 - model_error`` (an imperfect model, so the PID has real work).
Gains come from a per-joint closed-loop bandwidth ``w``: the error polynomial is
``(s + w)^3`` (``Kd = 3w, Kp = 3w^2, Ki = w^3``, in acceleration units; for ``"pid"`` they
are multiplied by the joint's nominal inertia). The controller is continuous: inside
an integration step the desired motion is the quintic Hermite interpolant of the
samples (exact for the ``(q_d, qd_d, qdd_d)`` triples of the trajectory).

Integration: classical RK4 on ``[q, qd, int(e)]`` with ``substeps`` steps per output
sample; the output acceleration is the ODE's right-hand side at the sample, so
position, velocity and acceleration are those of the simulated state.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit

from margnet.core.errors import ConfigError
from margnet.core.frames import GRAVITY_MPS2

#: storage order [x, y, z, roll, pitch, yaw] -> chain order [x, y, z, yaw, pitch, roll]
TO_CHAIN = np.array([0, 1, 2, 5, 4, 3])
#: chain order -> storage order (the permutation is its own inverse)
TO_STORAGE = TO_CHAIN
JOINTS = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclass
class LinkConfig:
    """One link of the chain. Units: kg, m (CoM offset, link frame), kg m^2 (principal inertia about the CoM)."""

    mass_kg: float
    com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia_kgm2: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _default_links() -> dict[str, LinkConfig]:
    # A gantry that carries a balanced-but-not-perfect gimbal; masses of a lab-size bench.
    return {
        "x": LinkConfig(8.0),
        "y": LinkConfig(5.0),
        "z": LinkConfig(3.0),
        "yaw": LinkConfig(0.6, (0.0, 0.0, 0.01), (0.010, 0.010, 0.008)),
        "pitch": LinkConfig(0.4, (0.003, 0.0, 0.002), (0.004, 0.006, 0.004)),
        "roll": LinkConfig(0.25, (0.002, 0.001, -0.004), (0.002, 0.003, 0.004)),
    }


@dataclass
class BenchConfig:
    """Test-bench parameters (masses, friction, controller, integrator).

    Friction and bandwidth lists are in storage order ``[x, y, z, roll, pitch, yaw]``;
    prismatic units N, N s/m, m/s; revolute N m, N m s/rad, rad/s.
    """

    links: dict[str, LinkConfig] = field(default_factory=_default_links)
    static_friction: tuple[float, ...] = (2.0, 2.0, 2.0, 0.02, 0.02, 0.02)
    viscous_friction: tuple[float, ...] = (5.0, 5.0, 5.0, 0.01, 0.01, 0.01)
    friction_vel: tuple[float, ...] = (0.01, 0.01, 0.01, 0.02, 0.02, 0.02)
    bandwidth_rads: tuple[float, ...] = (60.0, 60.0, 60.0, 80.0, 80.0, 80.0)
    control: Literal["pid_ff", "pid"] = "pid_ff"
    model_error: float = 0.05
    substeps: int = 1
    gravity_mps2: float = GRAVITY_MPS2

    def __post_init__(self):
        unknown = sorted(set(self.links) - set(JOINTS))
        if unknown:
            raise ConfigError(f"bench.links: unknown joint {unknown[0]!r} (valid: {', '.join(JOINTS)})")
        # a config may override some links only; the others keep their defaults
        self.links = {**_default_links(), **self.links}
        for k, lk in self.links.items():
            if isinstance(lk, dict):  # tolerate plain mappings (e.g. built by hand)
                self.links[k] = lk = LinkConfig(**lk)
            if lk.mass_kg <= 0 or min(lk.inertia_kgm2) < 0:
                raise ConfigError(f"bench.links.{k}: mass must be > 0 and inertias >= 0")
        for name in ("static_friction", "viscous_friction", "friction_vel", "bandwidth_rads"):
            v = getattr(self, name)
            if len(v) != 6 or min(v) < 0:
                raise ConfigError(f"bench.{name}: expected 6 non-negative values (x, y, z, roll, pitch, yaw)")
        if min(self.friction_vel) <= 0 or min(self.bandwidth_rads) <= 0:
            raise ConfigError("bench.friction_vel and bench.bandwidth_rads must be > 0")
        if not 0 <= self.model_error < 1:
            raise ConfigError(f"bench.model_error must be in [0, 1), got {self.model_error}")
        if self.substeps < 1:
            raise ConfigError(f"bench.substeps must be >= 1, got {self.substeps}")


@dataclass
class BenchParams:
    """Packed numeric parameters (chain order) handed to the numba kernels."""

    mass: np.ndarray  # (6,)
    com: np.ndarray  # (6, 3)
    inertia: np.ndarray  # (6, 3, 3)
    fs: np.ndarray
    fv: np.ndarray
    vs: np.ndarray
    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    gravity: float
    mode: int  # 0 = pid_ff, 1 = pid
    ff_scale: float

    @classmethod
    def from_config(cls, cfg: BenchConfig) -> BenchParams:
        order = ("x", "y", "z", "yaw", "pitch", "roll")
        mass = np.array([cfg.links[k].mass_kg for k in order], dtype=float)
        com = np.array([cfg.links[k].com_m for k in order], dtype=float)
        inertia = np.array([np.diag(cfg.links[k].inertia_kgm2) for k in order], dtype=float)
        ch = lambda v: np.asarray(v, dtype=float)[TO_CHAIN]  # noqa: E731
        w = ch(cfg.bandwidth_rads)
        kp, ki, kd = 3 * w**2, w**3, 3 * w
        mode = 0 if cfg.control == "pid_ff" else 1
        if mode == 1:
            # eq. 2 acts in torque units: scale the acceleration gains by the joint inertia at q = 0
            m0 = np.diag(mass_matrix(np.zeros(6), mass, com, inertia))
            kp, ki, kd = kp * m0, ki * m0, kd * m0
        return cls(mass, com, inertia, ch(cfg.static_friction), ch(cfg.viscous_friction), ch(cfg.friction_vel),
                   kp, ki, kd, float(cfg.gravity_mps2), mode, 1.0 - float(cfg.model_error))


# --- kernels (chain order) ----------------------------------------------------------------

@njit(cache=True)
def _rot(yaw, pitch, roll, R):
    """Fill R[0..2] with link rotations of the yaw, pitch and roll links (world frame)."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    R[0, 0, 0], R[0, 0, 1], R[0, 0, 2] = cy, -sy, 0.0
    R[0, 1, 0], R[0, 1, 1], R[0, 1, 2] = sy, cy, 0.0
    R[0, 2, 0], R[0, 2, 1], R[0, 2, 2] = 0.0, 0.0, 1.0
    # Rz Ry
    R[1, 0, 0], R[1, 0, 1], R[1, 0, 2] = cy * cp, -sy, cy * sp
    R[1, 1, 0], R[1, 1, 1], R[1, 1, 2] = sy * cp, cy, sy * sp
    R[1, 2, 0], R[1, 2, 1], R[1, 2, 2] = -sp, 0.0, cp
    # Rz Ry Rx
    R[2, 0, 0] = cy * cp
    R[2, 0, 1] = cy * sp * sr - sy * cr
    R[2, 0, 2] = cy * sp * cr + sy * sr
    R[2, 1, 0] = sy * cp
    R[2, 1, 1] = sy * sp * sr + cy * cr
    R[2, 1, 2] = sy * sp * cr - cy * sr
    R[2, 2, 0] = -sp
    R[2, 2, 1] = cp * sr
    R[2, 2, 2] = cp * cr


@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def _dynamics(q, qd, mass, com, inertia, g, M, V, W):
    """Mass matrix ``M`` (6x6) and bias ``V = C qd + G`` (6,) of the chain at ``(q, qd)``.

    ``W`` is a :func:`_work` buffer tuple, so the hot loop does not allocate.
    """
    R, ax, w, wd, Jv, Jw, Iw, vec = W[0], W[1], W[2], W[3], W[4], W[5], W[6], W[7]
    _rot(q[3], q[4], q[5], R)
    # joint axes of the revolute joints (world): yaw about z, pitch about R_yaw y, roll about R_pitch x
    ax[0, 0], ax[0, 1], ax[0, 2] = 0.0, 0.0, 1.0
    for k in range(3):
        ax[1, k] = R[0, k, 1]
        ax[2, k] = R[1, k, 0]
    # angular velocities of the three gimbal links and their rates at qdd = 0
    tmp, r, F, N, t1, t2 = vec[0], vec[1], vec[2], vec[3], vec[4], vec[5]
    for k in range(3):
        w[0, k] = ax[0, k] * qd[3]
        wd[0, k] = 0.0
    for k in range(3):
        w[1, k] = w[0, k] + ax[1, k] * qd[4]
    _cross(w[0], ax[1], tmp)
    for k in range(3):
        wd[1, k] = tmp[k] * qd[4]
    for k in range(3):
        w[2, k] = w[1, k] + ax[2, k] * qd[5]
    _cross(w[1], ax[2], tmp)
    for k in range(3):
        wd[2, k] = wd[1, k] + tmp[k] * qd[5]

    for i in range(6):
        V[i] = 0.0
        for j in range(6):
            M[i, j] = 0.0
    # prismatic links 0..2: CoM moves with joints 0..i only
    for i in range(3):
        for j in range(i + 1):
            M[j, j] += mass[i]
    # the rails carry the x and y carriages' weight; the z joint lifts its carriage (and,
    # through Jv below, the gimbal links)
    V[2] += mass[2] * g
    for li in range(3):
        Ri = R[li]
        m = mass[3 + li]
        for k in range(3):
            r[k] = Ri[k, 0] * com[3 + li, 0] + Ri[k, 1] * com[3 + li, 1] + Ri[k, 2] * com[3 + li, 2]
        # inertia in the world frame: Ri I Ri^T
        Il = inertia[3 + li]
        for a in range(3):
            for b in range(3):
                s = 0.0
                for c in range(3):
                    for d in range(3):
                        s += Ri[a, c] * Il[c, d] * Ri[b, d]
                Iw[a, b] = s
        # Jacobians: prismatic columns are the world axes, revolute columns axis x r
        for a in range(3):
            for j in range(6):
                Jv[a, j] = 0.0
                Jw[a, j] = 0.0
            Jv[a, a] = 1.0
        for j in range(li + 1):
            _cross(ax[j], r, tmp)
            for a in range(3):
                Jv[a, 3 + j] = tmp[a]
                Jw[a, 3 + j] = ax[j, a]
        # CoM acceleration at qdd = 0: wd x r + w x (w x r); force incl. gravity (g_world = -g z)
        _cross(wd[li], r, t1)
        _cross(w[li], r, tmp)
        _cross(w[li], tmp, t2)
        for a in range(3):
            F[a] = m * (t1[a] + t2[a])
        F[2] += m * g
        # moment: Iw wd + w x Iw w
        for a in range(3):
            tmp[a] = Iw[a, 0] * w[li, 0] + Iw[a, 1] * w[li, 1] + Iw[a, 2] * w[li, 2]
        _cross(w[li], tmp, t1)
        for a in range(3):
            N[a] = Iw[a, 0] * wd[li, 0] + Iw[a, 1] * wd[li, 1] + Iw[a, 2] * wd[li, 2] + t1[a]
        ncol = 4 + li
        for i in range(ncol):
            s = 0.0
            for a in range(3):
                s += Jv[a, i] * F[a] + Jw[a, i] * N[a]
            V[i] += s
            for j in range(i, ncol):
                s = 0.0
                for a in range(3):
                    s += m * Jv[a, i] * Jv[a, j]
                    for b in range(3):
                        s += Jw[a, i] * Iw[a, b] * Jw[b, j]
                M[i, j] += s
    for i in range(6):
        for j in range(i):
            M[i, j] = M[j, i]


@njit(cache=True)
def _work():
    """Scratch buffers of :func:`_dynamics`, :func:`_rhs` and :func:`_chol_solve`."""
    return (np.zeros((3, 3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 6)),
            np.zeros((3, 6)), np.zeros((3, 3)), np.zeros((6, 3)), np.zeros((6, 6)), np.zeros((6, 6)))


@njit(cache=True)
def _chol_solve(M, b, x, L, y):
    """Solve the SPD 6x6 system ``M x = b`` by Cholesky into ``x`` (``L`` (6,6), ``y`` (6,) scratch)."""
    n = 6
    for i in range(n):
        for j in range(i + 1):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True)
def _hermite5(s, h, p0, v0, a0, p1, v1, a1, out):
    """Quintic Hermite interpolant at fraction ``s`` of a step ``h``: position, velocity, acceleration."""
    s2, s3, s4, s5 = s * s, s * s * s, s**4, s**5
    h0 = 1 - 10 * s3 + 15 * s4 - 6 * s5
    h1 = s - 6 * s3 + 8 * s4 - 3 * s5
    h2 = 0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5
    h3 = 0.5 * s3 - s4 + 0.5 * s5
    h4 = -4 * s3 + 7 * s4 - 3 * s5
    h5 = 10 * s3 - 15 * s4 + 6 * s5
    d0 = -30 * s2 + 60 * s3 - 30 * s4
    d1 = 1 - 18 * s2 + 32 * s3 - 15 * s4
    d2 = s - 4.5 * s2 + 6 * s3 - 2.5 * s4
    d3 = 1.5 * s2 - 4 * s3 + 2.5 * s4
    d4 = -12 * s2 + 28 * s3 - 15 * s4
    d5 = 30 * s2 - 60 * s3 + 30 * s4
    e0 = -60 * s + 180 * s2 - 120 * s3
    e1 = -36 * s + 96 * s2 - 60 * s3
    e2 = 1 - 9 * s + 18 * s2 - 10 * s3
    e3 = 3 * s - 12 * s2 + 10 * s3
    e4 = -24 * s + 84 * s2 - 60 * s3
    e5 = 60 * s - 180 * s2 + 120 * s3
    for j in range(p0.shape[0]):
        out[0, j] = h0 * p0[j] + h1 * h * v0[j] + h2 * h * h * a0[j] + h3 * h * h * a1[j] + h4 * h * v1[j] \
            + h5 * p1[j]
        out[1, j] = (d0 * p0[j] + d5 * p1[j]) / h + d1 * v0[j] + d4 * v1[j] + (d2 * a0[j] + d3 * a1[j]) * h
        out[2, j] = (e0 * p0[j] + e5 * p1[j]) / (h * h) + (e1 * v0[j] + e4 * v1[j]) / h + e2 * a0[j] + e3 * a1[j]


@njit(cache=True)
def _rhs(x, des, mass, com, inertia, g, fs, fv, vs, kp, ki, kd, mode, ff_scale, dx, M, V, W):
    """Closed-loop state derivative; x = [q(6), qd(6), int e(6)], des = [q_d; qd_d; qdd_d] (3, 6)."""
    q = x[0:6]
    qd = x[6:12]
    z = x[12:18]
    _dynamics(q, qd, mass, com, inertia, g, M, V, W)
    B = W[8]
    tf, tau, u, rhs, acc, y = B[0], B[1], B[2], B[3], B[4], B[5]
    for j in range(6):
        tf[j] = fs[j] * np.tanh(qd[j] / vs[j]) + fv[j] * qd[j]
    if mode == 0:
        for j in range(6):
            e = des[0, j] - q[j]
            ed = des[1, j] - qd[j]
            u[j] = des[2, j] + kd[j] * ed + kp[j] * e + ki[j] * z[j]
        for i in range(6):
            s = 0.0
            for j in range(6):
                s += M[i, j] * u[j]
            tau[i] = ff_scale * (s + V[i] + tf[i])
    else:
        for j in range(6):
            e = des[0, j] - q[j]
            tau[j] = kp[j] * e + ki[j] * z[j] - kd[j] * qd[j] + V[j]
    for j in range(6):
        rhs[j] = tau[j] - tf[j] - V[j]
    _chol_solve(M, rhs, acc, W[9], y)
    for j in range(6):
        dx[j] = qd[j]
        dx[6 + j] = acc[j]
        dx[12 + j] = des[0, j] - q[j]


@njit(cache=True)
def _init_integral(x, qdd0, mass, com, inertia, g, fs, fv, vs, ki, kd, mode, ff_scale, M, V, W):
    """Bumpless start: preset the integral states so that ``qdd(0) = qdd_d(0)`` despite the model error.

    A real bench is already running when a recording starts; without this the first
    ~50 ms would show a start-up transient of the integrators in the true acceleration.
    """
    q = x[0:6]
    qd = x[6:12]
    _dynamics(q, qd, mass, com, inertia, g, M, V, W)
    B = W[8]
    tf, rhs, sol, y = B[0], B[1], B[2], B[5]
    for j in range(6):
        tf[j] = fs[j] * np.tanh(qd[j] / vs[j]) + fv[j] * qd[j]
    if mode == 0:
        # ff (M (qdd_d + Ki z) + V + tf) - tf - V = M qdd_d  =>  Ki z = (1/ff - 1)(qdd_d + M^-1 (V + tf))
        for j in range(6):
            rhs[j] = V[j] + tf[j]
        _chol_solve(M, rhs, sol, W[9], y)
        for j in range(6):
            x[12 + j] = (1.0 / ff_scale - 1.0) * (qdd0[j] + sol[j]) / ki[j]
    else:
        # Ki z - Kd qd + V - tf - V = M qdd_d  =>  Ki z = M qdd_d + Kd qd + tf
        for j in range(6):
            s = tf[j] + kd[j] * qd[j]
            for k in range(6):
                s += M[j, k] * qdd0[k]
            x[12 + j] = s / ki[j]


@njit(cache=True)
def _simulate(qd_, qdd_, qddd_, dt, substeps, mass, com, inertia, g, fs, fv, vs, kp, ki, kd, mode, ff_scale,
              Q, QD, QDD):
    """Integrate the closed loop over the samples of (q_d, qd_d, qdd_d) (chain order)."""
    n = qd_.shape[0]
    x = np.zeros(18)
    for j in range(6):
        x[j] = qd_[0, j]
        x[6 + j] = qdd_[0, j]
    M = np.empty((6, 6))
    V = np.empty(6)
    W = _work()
    _init_integral(x, qddd_[0], mass, com, inertia, g, fs, fv, vs, ki, kd, mode, ff_scale, M, V, W)
    k1 = np.empty(18)
    k2 = np.empty(18)
    k3 = np.empty(18)
    k4 = np.empty(18)
    xt = np.empty(18)
    des = np.empty((3, 6))
    h = dt / substeps
    for i in range(n):
        for j in range(6):
            des[0, j] = qd_[i, j]
            des[1, j] = qdd_[i, j]
            des[2, j] = qddd_[i, j]
        _rhs(x, des, mass, com, inertia, g, fs, fv, vs, kp, ki, kd, mode, ff_scale, k1, M, V, W)
        for j in range(6):
            Q[i, j] = x[j]
            QD[i, j] = x[6 + j]
            QDD[i, j] = k1[6 + j]
        if i == n - 1:
            break
        for s in range(substeps):
            s0 = s / substeps
            if s > 0:
                _hermite5(s0, dt, qd_[i], qdd_[i], qddd_[i], qd_[i + 1], qdd_[i + 1], qddd_[i + 1], des)
                _rhs(x, des, mass, com, inertia, g, fs, fv, vs, kp, ki, kd, mode, ff_scale, k1, M, V, W)
            _hermite5(s0 + 0.5 / substeps, dt, qd_[i], qdd_[i], qddd_[i], qd_[i + 1], qdd_[i + 1], qddd_[i + 1], des)
            for j in range(18):
                xt[j] = x[j] + 0.5 * h * k1[j]
            _rhs(xt, des, mass, com, inertia, g, fs, fv, vs, kp, ki, kd, mode, ff_scale, k2, M, V, W)
            for j in range(18):
                xt[j] = x[j] + 0.5 * h * k2[j]
            _rhs(xt, des, mass, com, inertia, g, fs, fv, vs, kp, ki, kd, mode, ff_scale, k3, M, V, W)
            if s == substeps - 1:
                for j in range(6):
                    des[0, j] = qd_[i + 1, j]
                    des[1, j] = qdd_[i + 1, j]
                    des[2, j] = qddd_[i + 1, j]
            else:
                _hermite5(s0 + 1.0 / substeps, dt, qd_[i], qdd_[i], qddd_[i], qd_[i + 1], qdd_[i + 1],
                          qddd_[i + 1], des)
            for j in range(18):
                xt[j] = x[j] + h * k3[j]
            _rhs(xt, des, mass, com, inertia, g, fs, fv, vs, kp, ki, kd, mode, ff_scale, k4, M, V, W)
            for j in range(18):
                x[j] += h / 6.0 * (k1[j] + 2 * k2[j] + 2 * k3[j] + k4[j])


# --- public API ---------------------------------------------------------------------------

def mass_matrix(q_chain, mass, com, inertia, qd_chain=None, gravity: float = GRAVITY_MPS2):
    """``(M, V)`` at one state in chain order (for tests and diagnostics); ``M`` alone if ``qd`` is None."""
    M = np.empty((6, 6))
    V = np.empty(6)
    qd = np.zeros(6) if qd_chain is None else np.asarray(qd_chain, dtype=float)
    _dynamics(np.asarray(q_chain, dtype=float), qd, mass, com, inertia, float(gravity), M, V, _work())
    return M if qd_chain is None else (M, V)


@dataclass
class BenchResult:
    """Simulated bench motion at the output rate, storage order ``[x, y, z, roll, pitch, yaw]``."""

    t_s: np.ndarray
    q: np.ndarray  # (N, 6) m, rad
    qd: np.ndarray  # (N, 6) m/s, rad/s
    qdd: np.ndarray  # (N, 6) m/s^2, rad/s^2
    tracking_rms: dict[str, float]  # per joint (m or rad) and "max_pos_m" / "max_ang_rad"


def run_bench(t_s, q_d, qd_d, qdd_d, cfg: BenchConfig | None = None) -> BenchResult:
    """Track a desired joint trajectory (storage order, uniform time) with the bench.

    The bench starts on the trajectory (``q(0) = q_d(0)``, ``qd(0) = qd_d(0)``).
    """
    cfg = cfg or BenchConfig()
    p = BenchParams.from_config(cfg)
    t = np.asarray(t_s, dtype=float)
    dt = float(t[1] - t[0])
    n = t.shape[0]
    Q, QD, QDD = (np.empty((n, 6)) for _ in range(3))
    c = TO_CHAIN
    _simulate(np.ascontiguousarray(q_d[:, c]), np.ascontiguousarray(qd_d[:, c]), np.ascontiguousarray(qdd_d[:, c]),
              dt, int(cfg.substeps), p.mass, p.com, p.inertia, p.gravity, p.fs, p.fv, p.vs, p.kp, p.ki, p.kd,
              p.mode, p.ff_scale, Q, QD, QDD)
    q, qd, qdd = Q[:, TO_STORAGE], QD[:, TO_STORAGE], QDD[:, TO_STORAGE]
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qdd))):
        raise ConfigError("bench integration diverged (reduce bench.bandwidth_rads or raise bench.substeps)")
    rms = np.sqrt(np.mean((q - q_d) ** 2, axis=0))
    tracking = {name: float(v) for name, v in zip(JOINTS, rms, strict=True)}
    tracking["max_pos_m"] = float(rms[:3].max())
    tracking["max_ang_rad"] = float(rms[3:].max())
    return BenchResult(t_s=t, q=q, qd=qd, qdd=qdd, tracking_rms=tracking)
