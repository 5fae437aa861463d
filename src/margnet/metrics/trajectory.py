"""Trajectory errors as the ``evo`` package defines them, and TUM trajectory files.

Definitions (evo ``evo.core.metrics`` / ``geometry``, re-implemented with numpy)
-----------------------------------------------------------------------------
Poses are SE(3) matrices ``T = [R p; 0 1]`` (body -> world, ENU, m).

* **APE, translation part**: ``e_i = || p_est,i - p_ref,i ||`` (m) after an optional
  alignment of the estimate: ``"none"``; ``"se3"`` -- Umeyama least-squares rigid
  transform of the estimated positions onto the reference (evo ``--align``);
  ``"sim3"`` -- the same with scale (``--align --correct_scale``); ``"origin"`` --
  ``T_ref,0 T_est,0^-1`` applied to the estimate (``--align_origin``).
  **ATE** is the RMSE of this error with ``"se3"`` alignment (TUM RGB-D).
* **RPE**: for index pairs ``(i, j)`` ``E_ij = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` with
  ``Q`` reference and ``P`` estimated poses; *translation part* ``||trans(E_ij)||``
  (m), *rotation angle* ``|angle(rot(E_ij))|`` (deg). Pairs: ``delta`` frames apart,
  consecutive (``i = 0, delta, 2 delta, ...``; evo's default) or all pairs
  ``(i, i + delta)``. **RTE** is the RPE translation part.
* Statistics as evo: ``rmse``, ``mean``, ``median``, ``std`` (population, ddof = 0),
  ``min``, ``max``, ``sse``.

When no orientation is given (a position-only estimate such as double-integrated
acceleration) the identity is used for both trajectories: APE is unchanged and RPE
translation reduces to ``||(p_j - p_i) - (q_j - q_i)||``, the drift over the pair.

TUM files
---------
One pose per line, ``t x y z qx qy qz qw`` (s, m, unit quaternion **scalar last**),
space separated, ``#`` comments. Our quaternions are scalar first (``[w, x, y, z]``,
:mod:`margnet.core.frames`); :func:`write_tum` / :func:`read_tum` are the only crossings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from margnet.core.errors import DataError
from margnet.core.frames import quat_normalize, quat_to_matrix
from margnet.core.provenance import atomic_path

Alignment = Literal["none", "se3", "sim3", "origin"]


@dataclass
class PoseError:
    """An evo-style error series with its statistics.

    Attributes
    ----------
    name : str
        e.g. ``"APE translation (se3 alignment)"``.
    unit : str
        ``"m"`` or ``"deg"``.
    error : ndarray
        One value per pose (APE) or per pair (RPE).
    stats : dict
        ``rmse, mean, median, std, min, max, sse``.
    pairs : ndarray or None
        ``(M, 2)`` index pairs of an RPE.
    alignment : dict
        ``R`` (3x3), ``t`` (3,), ``scale`` applied to the estimate (identity when none).
    """

    name: str
    unit: str
    error: np.ndarray
    stats: dict[str, float]
    pairs: np.ndarray | None = None
    alignment: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready summary (statistics, not the error series)."""
        out = {"name": self.name, "unit": self.unit, "n": int(self.error.size), **self.stats}
        if self.alignment:
            out["alignment"] = {k: np.asarray(v).tolist() for k, v in self.alignment.items()}
        return out


def error_statistics(err) -> dict[str, float]:
    """evo's statistics of an error series: rmse, mean, median, std (ddof 0), min, max, sse."""
    e = np.asarray(err, dtype=np.float64)
    if e.size == 0:
        raise DataError("no errors to summarise")
    return {
        "rmse": float(np.sqrt(np.mean(e**2))),
        "mean": float(np.mean(e)),
        "median": float(np.median(e)),
        "std": float(np.std(e)),
        "min": float(np.min(e)),
        "max": float(np.max(e)),
        "sse": float(np.sum(e**2)),
    }


def umeyama_alignment(x, y, with_scale: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ``(R, t, c)`` minimising ``sum ||y_i - (c R x_i + t)||^2`` (Umeyama 1991).

    Parameters
    ----------
    x, y : array_like, shape (N, 3)
        Source (estimate) and destination (reference) points (m), row per point.
    with_scale : bool
        Estimate the scale ``c``; else ``c = 1``.

    Returns
    -------
    R : (3, 3) rotation (det +1), t : (3,) m, c : float
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise DataError(f"alignment needs two (N, 3) point sets, got {x.shape} and {y.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise DataError("alignment: non-finite positions")
    n = x.shape[0]
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    sigma_x = float(np.sum(xc**2)) / n
    cov = yc.T @ xc / n
    u, d, vt = np.linalg.svd(cov)
    # rank < 2 (all points on a line or one point) leaves the rotation undetermined
    if np.count_nonzero(d > np.finfo(float).eps * max(1.0, d[0])) < 2:
        raise DataError("alignment: degenerate point set (collinear or constant); Umeyama is undefined")
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2, 2] = -1.0  # a reflection would fit better: force a proper rotation (Kabsch)
    R = u @ s @ vt
    c = float(np.trace(np.diag(d) @ s) / sigma_x) if with_scale else 1.0
    t = my - c * R @ mx
    return R, t, c


def _poses(pos, quat_wxyz, name: str) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(pos, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise DataError(f"{name}: positions must be (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise DataError(f"{name}: positions hold non-finite values")
    if quat_wxyz is None:
        R = np.broadcast_to(np.eye(3), (p.shape[0], 3, 3)).copy()
    else:
        q = np.asarray(quat_wxyz, dtype=np.float64)
        if q.shape != (p.shape[0], 4):
            raise DataError(f"{name}: quaternions must be ({p.shape[0]}, 4), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise DataError(f"{name}: quaternions hold non-finite values")
        R = quat_to_matrix(q)
    return p, R


def _align(p_est, R_est, p_ref, R_ref, mode: Alignment):
    if mode == "none":
        return p_est, R_est, {}
    if mode == "origin":
        # evo align_origin: T = T_ref,0 T_est,0^-1 applied on the left of every estimated pose
        Ra = R_ref[0] @ R_est[0].T
        ta = p_ref[0] - Ra @ p_est[0]
        c = 1.0
    elif mode in ("se3", "sim3"):
        Ra, ta, c = umeyama_alignment(p_est, p_ref, with_scale=mode == "sim3")
    else:
        raise DataError(f"unknown alignment {mode!r} (valid: none, se3, sim3, origin)")
    p = c * p_est @ Ra.T + ta
    R = Ra @ R_est
    return p, R, {"R": Ra, "t": ta, "scale": c}


def ape(pos_ref, pos_est, *, align: Alignment = "none", quat_ref=None, quat_est=None) -> PoseError:
    """Absolute pose error, translation part (m), evo's definition.

    Parameters
    ----------
    pos_ref, pos_est : array_like, shape (N, 3)
        Reference and estimated positions (m), associated sample by sample.
    align : {"none", "se3", "sim3", "origin"}
        Alignment of the estimate onto the reference before the error (module docstring).
    quat_ref, quat_est : array_like, shape (N, 4), optional
        Orientations ``[w, x, y, z]``; used only by ``"origin"`` alignment.
    """
    p_ref, R_ref = _poses(pos_ref, quat_ref, "reference")
    p_est, R_est = _poses(pos_est, quat_est, "estimate")
    if p_ref.shape != p_est.shape:
        raise DataError(f"trajectories must have the same number of poses ({len(p_ref)} vs {len(p_est)})")
    p, _, al = _align(p_est, R_est, p_ref, R_ref, align)
    err = np.linalg.norm(p - p_ref, axis=1)
    return PoseError(f"APE translation ({align} alignment)", "m", err, error_statistics(err), alignment=al)


def rpe_pairs(n: int, delta: int, all_pairs: bool = False) -> np.ndarray:
    """evo's index pairs ``delta`` frames apart: consecutive (``0, delta, 2 delta, ...``) or all."""
    if delta < 1:
        raise DataError(f"RPE delta must be a positive number of frames, got {delta}")
    if all_pairs:
        i = np.arange(0, max(0, n - delta))
        pairs = np.stack([i, i + delta], axis=1)
    else:
        ids = np.arange(0, n, delta)
        pairs = np.stack([ids[:-1], ids[1:]], axis=1)
    if pairs.shape[0] == 0:
        raise DataError(f"RPE delta = {delta} frames leaves no pairs in {n} poses")
    return pairs


def rpe(pos_ref, pos_est, *, delta: int = 1, all_pairs: bool = False, quat_ref=None, quat_est=None,
        relation: Literal["translation", "rotation_deg"] = "translation", correct_scale: bool = False) -> PoseError:
    """Relative pose error over pairs ``delta`` frames apart, evo's definition.

    Parameters
    ----------
    pos_ref, pos_est : array_like, shape (N, 3)
        Positions (m).
    delta : int
        Pair distance in frames (samples); ``round(seconds * rate_hz)`` for a time delta.
    all_pairs : bool
        All pairs ``(i, i + delta)`` instead of consecutive ones.
    quat_ref, quat_est : array_like, shape (N, 4), optional
        Orientations ``[w, x, y, z]`` body -> world; identity when omitted.
    relation : {"translation", "rotation_deg"}
        Translation part (m) or rotation angle (deg) of the relative error pose.
    correct_scale : bool
        Scale the estimate by the Sim(3) Umeyama scale first (a rigid alignment cannot change RPE).
    """
    p_ref, R_ref = _poses(pos_ref, quat_ref, "reference")
    p_est, R_est = _poses(pos_est, quat_est, "estimate")
    if p_ref.shape != p_est.shape:
        raise DataError(f"trajectories must have the same number of poses ({len(p_ref)} vs {len(p_est)})")
    if correct_scale:
        _, _, c = umeyama_alignment(p_est, p_ref, with_scale=True)
        p_est = c * p_est
    pairs = rpe_pairs(p_ref.shape[0], int(delta), all_pairs)
    i, j = pairs[:, 0], pairs[:, 1]
    # relative motions expressed in frame i: rot = R_i^T R_j, trans = R_i^T (p_j - p_i)
    Rq = np.einsum("nki,nkj->nij", R_ref[i], R_ref[j])
    tq = np.einsum("nki,nk->ni", R_ref[i], p_ref[j] - p_ref[i])
    Rp = np.einsum("nki,nkj->nij", R_est[i], R_est[j])
    tp = np.einsum("nki,nk->ni", R_est[i], p_est[j] - p_est[i])
    # E = Q_rel^-1 P_rel: rot = Rq^T Rp, trans = Rq^T (tp - tq)
    if relation == "translation":
        err = np.linalg.norm(np.einsum("nki,nk->ni", Rq, tp - tq), axis=1)
        unit = "m"
    elif relation == "rotation_deg":
        RE = np.einsum("nki,nkj->nij", Rq, Rp)
        cos = np.clip((np.trace(RE, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
        err = np.degrees(np.arccos(cos))
        unit = "deg"
    else:
        raise DataError(f"unknown RPE relation {relation!r} (valid: translation, rotation_deg)")
    mode = "all pairs" if all_pairs else "consecutive pairs"
    return PoseError(f"RPE {relation} (delta = {delta} frames, {mode})", unit, err, error_statistics(err), pairs=pairs)


def rte(pos_ref, pos_est, *, delta: int, all_pairs: bool = True, quat_ref=None, quat_est=None) -> PoseError:
    """Relative translation error: RPE translation part (m) over ``delta`` frames (all pairs by default)."""
    return rpe(pos_ref, pos_est, delta=delta, all_pairs=all_pairs, quat_ref=quat_ref, quat_est=quat_est)


# --- TUM files ------------------------------------------------------------------------

TUM_HEADER = "# timestamp x y z qx qy qz qw"


def write_tum(path: str | Path, t_s, pos_m, quat_wxyz=None) -> Path:
    """Write a TUM trajectory ``t x y z qx qy qz qw`` atomically.

    Parameters
    ----------
    t_s : (N,) s, strictly increasing.  pos_m : (N, 3) m, world ENU.
    quat_wxyz : (N, 4) body -> world, scalar first (ours); identity when omitted
        (position-only estimates). Written scalar last, as TUM requires.

    Values are written with Python's shortest round-trip float repr, so
    :func:`read_tum` gives back the same float64 numbers.
    """
    t = np.asarray(t_s, dtype=np.float64)
    p = np.asarray(pos_m, dtype=np.float64)
    n = t.shape[0]
    if t.ndim != 1 or p.shape != (n, 3):
        raise DataError(f"TUM writer: need t (N,) and positions (N, 3), got {t.shape} and {p.shape}", path)
    if quat_wxyz is None:
        q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    else:
        q = np.asarray(quat_wxyz, dtype=np.float64)
        if q.shape != (n, 4):
            raise DataError(f"TUM writer: quaternions must be ({n}, 4), got {q.shape}", path)
    for name, a in (("time", t), ("positions", p), ("quaternions", q)):
        if not np.all(np.isfinite(a)):
            raise DataError(f"TUM writer: {name} hold non-finite values", path)
    if n and np.any(np.diff(t) <= 0):
        raise DataError("TUM writer: time is not strictly increasing", path)
    q = quat_normalize(q) if n else q
    rows = np.concatenate([t[:, None], p, q[:, 1:], q[:, :1]], axis=1)  # w last
    # one `%` format per row on tolist() floats (%r is repr): the same text as joining repr() of each
    # value, ~2x faster on the 10^5-10^6 rows of a long log
    fmt = " ".join(["%r"] * 8)
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join([TUM_HEADER] + [fmt % tuple(r) for r in rows.tolist()]) + "\n")
    return Path(path)


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a TUM trajectory file.

    Returns
    -------
    t_s : (N,) s, pos_m : (N, 3) m, quat_wxyz : (N, 4) scalar first, unit norm.

    Raises
    ------
    DataError
        Missing file, a line without 8 numbers, non-finite values, time not strictly
        increasing, or a quaternion whose norm is off 1 by more than 1e-3 (the file
        names the line).
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise DataError(f"cannot read TUM file: {e.strerror}", p) from None
    except UnicodeDecodeError:
        raise DataError("not a text file (TUM trajectories are text)", p) from None
    rows, linenos = [], []
    for k, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != 8:
            raise DataError(f"line {k}: expected 8 values 't x y z qx qy qz qw', got {len(parts)}", p)
        try:
            vals = [float(v) for v in parts]
        except ValueError:
            raise DataError(f"line {k}: not a number in {s[:60]!r}", p) from None
        rows.append(vals)
        linenos.append(k)
    if not rows:
        raise DataError("holds no poses", p)
    a = np.array(rows)
    bad = ~np.all(np.isfinite(a), axis=1)
    if bad.any():
        raise DataError(f"line {linenos[int(np.argmax(bad))]}: non-finite value", p)
    t = a[:, 0]
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise DataError(f"line {linenos[int(np.argmax(dt <= 0)) + 1]}: time is not strictly increasing", p)
    q = np.concatenate([a[:, 7:8], a[:, 4:7]], axis=1)  # back to w first
    norm = np.linalg.norm(q, axis=1)
    off = np.abs(norm - 1.0) > 1e-3
    if off.any():
        k = int(np.argmax(off))
        raise DataError(f"line {linenos[k]}: quaternion norm {norm[k]:.6g} is not 1", p)
    return t, a[:, 1:4], q / norm[:, None]
