"""``margnet estimate``: a trained model on a real log -> acceleration, velocity, position (world ENU).

Steps:

1. **Read** the log with :func:`margnet.io.logs.read_log` (Betaflight, BROAD, generic CSV/HDF5;
   without a mapping an HDF5 with ``ts`` s, ``acc`` m/s^2, ``gyr`` rad/s, optional ``mag`` uT,
   optional ``baro`` m). The readers reject wrong units, non-monotonic time, gaps and NaN in one
   line naming the file and column; the magnetometer is required only when the model's channels
   need it (``Mag`` or a 9-axis filter's channel; not the 6-axis ``EKF6a`` ...,
   :func:`margnet.features.channels.needs_mag`), so IMU-only logs work with IMU-only and 6-axis models, and the
   barometer only when they read ``Baro`` (the default estimator trained on a dataset with one).
2. **Channels** exactly as the model's dataset made them (:mod:`margnet.real.inputs`): the log is put
   on a uniform grid at its median rate (:func:`margnet.trajectories.rough.uniform`, only when it jitters),
   then :func:`margnet.dataset.record_channels` changes the rate to the NN rate (integer
   decimation with the dataset's anti-alias filter when the ratio is an integer -- a 1 kHz log
   gets the simulated database's exact path -- else polyphase resampling), runs the filters at
   the NN rate and computes IMUf. A median rate whose ratio to the NN rate is no small fraction
   (e.g. 99.87 Hz) is first interpolated to the nearest whole Hz.
3. **Acceleration** = the model's output (m/s^2, world ENU, gravity excluded): a paper network's,
   or the default estimator's (:mod:`margnet.nn.hybrid`; its causal filters run over the whole log).
4. **Velocity, position** by trapezoidal double integration
   (:func:`margnet.metrics.integration.double_integrate`) over windows:

   * ``reset = "rest"`` (default): zero-velocity updates. A sample is at rest when, over a
     centred ``rest_window_s`` window, the gyro norm stays below ``rest_gyr_rads`` and the
     accelerometer norm varies less than ``rest_acc_std_mps2`` (std); at rest the velocity is 0
     and the position holds; each motion segment is a window integrated from ``v = 0`` (the
     first from ``v0_mps``) and the position where the previous one stopped.
   * ``reset = "none"``: one window over the whole log from ``p0_m``, ``v0_mps``.
   * ``states``: windows start at given times with given states (e.g. from GNSS or a motion
     capture), each integrated until the next start. An optional ``heading_rad`` column gives the
     vehicle's heading: the 6-axis filters' channels (which have no heading of their own) are
     turned to the first state's heading at its sample (default: heading 0 at the first sample).
5. **Orientation** for the TUM file: the quaternion of a filter the model uses (6-axis ones
   included), else EKF (9-axis) or, without a magnetometer, VQF6 (heading from the states, else 0).

Outputs (``out_dir``): ``estimate.csv``, ``estimate.h5`` (same arrays with units, plus config,
model, code version), ``trajectory.tum`` (``t x y z qx qy qz qw``), ``estimate.png``.

One code path: :func:`estimate_log` reads the log (step 1) and hands the record to
:func:`estimate_record` (steps 2-5), which is also ``margnet.Estimator.estimate(record)``
(:mod:`margnet.real.estimator`) and returns an :class:`~margnet.core.records.EstimateRecord`.
"""

from __future__ import annotations

import csv
import io
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import ConfigError, DataError
from margnet.core.frames import GRAVITY_MPS2
from margnet.core.records import EstimateRecord, MargRecord
from margnet.features import channels as ch
from margnet.metrics.integration import double_integrate

FORMAT = "margnet-estimate/1"


@dataclass
class EstimateConfig:
    """Integration windows and rest detection (SI units in the names)."""

    reset: Literal["rest", "none"] = "rest"
    rest_window_s: float = 0.5
    rest_gyr_rads: float = 0.1
    rest_acc_std_mps2: float = 0.15
    min_rest_s: float = 0.3
    p0_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    v0_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    plot: bool = True

    def __post_init__(self):
        for k in ("rest_window_s", "rest_gyr_rads", "rest_acc_std_mps2"):
            if not getattr(self, k) > 0:
                raise ValueError(f"{k} must be positive")
        if self.min_rest_s < 0:
            raise ValueError("min_rest_s must be >= 0")
        for k, unit in (("p0_m", "m"), ("v0_mps", "m/s")):
            v = getattr(self, k)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                # a ConfigError, not a ValueError: `margnet estimate --p0/--v0` replaces these without a try
                raise ConfigError(f"{k} (--{k[:2]}) must be three finite numbers x,y,z ({unit}, world ENU), "
                                  f"got {tuple(v)}")


def detect_rest(acc, gyr, rate_hz: float, cfg: EstimateConfig | None = None) -> np.ndarray:
    """Rest mask (N,) from NN-rate accelerometer (m/s^2) and gyroscope (rad/s); see the module docstring."""
    from scipy.ndimage import maximum_filter1d, uniform_filter1d

    cfg = cfg or EstimateConfig()
    w = max(3, int(round(cfg.rest_window_s * rate_hz)) | 1)
    an = np.linalg.norm(np.asarray(acc, dtype=np.float64), axis=1)
    gn = np.linalg.norm(np.asarray(gyr, dtype=np.float64), axis=1)
    m1 = uniform_filter1d(an, w, mode="nearest")
    m2 = uniform_filter1d(an * an, w, mode="nearest")
    std = np.sqrt(np.maximum(m2 - m1 * m1, 0.0))
    rest = (maximum_filter1d(gn, w, mode="nearest") < cfg.rest_gyr_rads) & (std < cfg.rest_acc_std_mps2)
    # |acc| near gravity too: a steady turn or constant thrust is not rest
    rest &= np.abs(m1 - GRAVITY_MPS2) < 0.1 * GRAVITY_MPS2
    # drop rest runs too short to trust (a pause of a few samples inside a motion)
    keep = int(round(cfg.min_rest_s * rate_hz))
    if keep > 1:
        v = np.concatenate([[False], rest, [False]]).astype(np.int8)
        d = np.diff(v)
        for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
            if b - a < keep:
                rest[a:b] = False
    return rest


def _runs(mask: np.ndarray) -> list[tuple[int, int, bool]]:
    """Contiguous runs ``(start, stop, value)`` of a boolean array."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0:
        return []
    edges = np.flatnonzero(np.diff(m.astype(np.int8))) + 1
    bounds = np.concatenate([[0], edges, [m.size]])
    return [(int(a), int(b), bool(m[a])) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def _integrate(t, a, k0: int, k1: int, v, p) -> tuple[np.ndarray, np.ndarray]:
    if k1 - k0 == 1:
        return np.asarray(v, dtype=float)[None, :], np.asarray(p, dtype=float)[None, :]
    return double_integrate(t[k0:k1], a[k0:k1], v, p)


def integrate_windows(t_s, acc, rest=None, starts=None, p0=(0.0, 0.0, 0.0), v0=(0.0, 0.0, 0.0)):
    """Velocity and position (world ENU) of ``acc`` with resets; also the window id of each sample.

    Parameters
    ----------
    t_s : (N,) s; acc : (N, 3) m/s^2
    rest : (N,) bool, optional -- zero-velocity samples: velocity 0, position held; each motion run
        is a window integrated from the rest sample before it (``v = 0``), the first one from
        ``p0``, ``v0`` when the log starts in motion
    starts : list of ``(index, p (3,), v (3,))``, optional -- windows from given states (``rest``
        is then ignored); samples before the first start are integrated from ``p0``, ``v0``

    Returns
    -------
    vel (N, 3) m/s, pos (N, 3) m, window (N,) int (-1 at rest)
    """
    t = np.asarray(t_s, dtype=np.float64)
    a = np.asarray(acc, dtype=np.float64)
    n = t.shape[0]
    vel = np.zeros((n, 3))
    pos = np.zeros((n, 3))
    win = np.full(n, -1, dtype=np.int64)
    p0 = np.asarray(p0, dtype=float)
    v0 = np.asarray(v0, dtype=float)
    if starts:
        ks = [int(k) for k, _, _ in starts]
        if any(b <= c for c, b in zip(ks, ks[1:], strict=False)):
            raise DataError("initial states must map to strictly increasing samples")
        wins = ([(0, ks[0], p0, v0)] if ks[0] > 0 else []) + [
            (k, ks[j + 1] if j + 1 < len(ks) else n, np.asarray(p, float), np.asarray(v, float))
            for j, (k, p, v) in enumerate(starts)]
        for j, (k0, k1, p, v) in enumerate(wins):
            vel[k0:k1], pos[k0:k1] = _integrate(t, a, k0, k1, v, p)
            win[k0:k1] = j
        return vel, pos, win
    r = np.zeros(n, dtype=bool) if rest is None else np.asarray(rest, dtype=bool)
    p_cur = p0
    j = 0
    for k0, k1, at_rest in _runs(r):
        if at_rest:
            pos[k0:k1] = p_cur
            continue
        # a motion run starts from the rest sample before it (v = 0 there), or from the given state
        s0 = k0 - 1 if k0 > 0 else 0
        v_init = np.zeros(3) if k0 > 0 else v0
        vv, pp = _integrate(t, a, s0, k1, v_init, p_cur)
        vel[k0:k1], pos[k0:k1] = vv[k0 - s0:], pp[k0 - s0:]
        win[k0:k1] = j
        j += 1
        p_cur = pp[-1]
    return vel, pos, win


STATE_COLUMNS = ("t_s", "px", "py", "pz", "vx", "vy", "vz")


def read_states(path, with_heading: bool = False) -> list[tuple]:
    """Initial states from a CSV with a header ``t_s,px,py,pz,vx,vy,vz[,heading_rad]`` (s, m, m/s, world ENU).

    The optional ``heading_rad`` column is the vehicle's heading (yaw, rad, ENU: 0 = body x east,
    counter-clockwise positive) at that state; the 6-axis filters, which have no heading of their
    own, take the first state's (:func:`margnet.features.compute.record_channels` ``heading_rad``).
    Returns ``(t_s, p (3,), v (3,))`` per row, with ``with_heading`` also its heading (None where
    the file has no heading column).
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise DataError(f"cannot read the initial-state file ({e.strerror})", p) from None
    rows = list(csv.reader(io.StringIO(text)))
    need = list(STATE_COLUMNS)
    head = [c.strip() for c in rows[0]] if rows else []
    if head not in (need, need + ["heading_rad"]):
        raise DataError(f"initial-state file needs the header {','.join(need)} (optionally ,heading_rad)", p)
    width = len(head)
    out = []
    for i, r in enumerate(rows[1:], start=2):
        if not r or all(not c.strip() for c in r):
            continue
        try:
            vals = [float(c) for c in r]
        except ValueError:
            raise DataError(f"line {i}: not a number", p) from None
        if len(vals) != width or not np.all(np.isfinite(vals)):
            raise DataError(f"line {i}: need {width} finite values", p)
        row = (vals[0], np.array(vals[1:4]), np.array(vals[4:7]))
        out.append(row + ((vals[7] if width == 8 else None),) if with_heading else row)
    if not out:
        raise DataError("initial-state file holds no state", p)
    ts = [s[0] for s in out]
    if any(b <= a for a, b in zip(ts, ts[1:], strict=False)):
        raise DataError("column 't_s': initial-state times must be strictly increasing", p)
    return out


def _prepare(rec: MargRecord, cfg_rate: float | None, path) -> tuple[MargRecord, dict]:
    """Uniform grid; a rate with no small-fraction ratio to the NN rate is interpolated to whole Hz."""
    from margnet.dataset import DatasetConfig
    from margnet.features.compute import resampler
    from margnet.trajectories.rough import uniform

    info: dict[str, Any] = {"input_rate_hz": float(rec.rate_hz)}
    m = uniform(rec)
    info["uniform_resampled"] = m is not rec
    if cfg_rate is not None and m.rate_hz < cfg_rate * (1 - 1e-3):
        raise DataError(f"log rate {m.rate_hz:.4g} Hz is below the model's NN rate {cfg_rate:g} Hz", path)
    try:
        resampler(m.rate_hz, DatasetConfig(rate_hz=cfg_rate) if cfg_rate else DatasetConfig())
    except ConfigError:
        new = float(round(m.rate_hz))
        tu = m.t_s[0] + np.arange(int(np.floor((m.t_s[-1] - m.t_s[0]) * new)) + 1) / new

        def lin(a):
            return None if a is None else np.column_stack([np.interp(tu, m.t_s, c) for c in np.asarray(a).T])

        baro = None if m.baro_m is None else np.interp(tu, m.t_s, np.asarray(m.baro_m, dtype=np.float64))
        m = MargRecord(t_s=tu, acc_mps2=lin(m.acc_mps2), gyr_rads=lin(m.gyr_rads), mag_uT=lin(m.mag_uT), rate_hz=new,
                       baro_m=baro, source=m.source)
        info["interpolated_to_hz"] = new
    info["rate_hz"] = float(m.rate_hz)
    return m, info


def _needs_mag(toks) -> bool:
    """Whether a model's tokens need a magnetometer (``Mag``, a 9-axis filter's channel; not the 6-axis ones)."""
    return any(ch.needs_mag(t) for t in toks)


def estimate_record(model, rec: MargRecord, cfg: EstimateConfig | None = None, states=None, *, log=None,
                    index: int = 1, t0: float | None = None) -> EstimateRecord:
    """Run ``model`` on one MARG record (steps 2-5 of the module docstring).

    Parameters
    ----------
    model : a loaded model with a channel spec (a network ``Estimator`` or the default ``HybridEstimator``)
    rec : MargRecord, SI units, body FLU (e.g. from :func:`margnet.io.logs.read_log`)
    cfg : EstimateConfig
    states : path of an initial-state CSV (:func:`read_states`) or a list of ``(t_s, p, v)`` or
        ``(t_s, p, v, heading_rad)``, optional; the first state's heading (where given) is the 6-axis
        filters' heading at that sample (they have none of their own; default: 0 at the first sample)
    log, index : the file the record was read from and its 1-based log index (recorded in ``meta``;
        default: ``rec.source``)
    t0 : ``time.perf_counter()`` at the start of the job (``meta["wall_s"]``), default now
    """
    from margnet.features.compute import align_heading
    from margnet.filters import run_filter
    from margnet.real.inputs import model_channels, model_dataset_config, model_tokens, predict_arrays

    cfg = cfg or EstimateConfig()
    t0 = time.perf_counter() if t0 is None else t0
    est = model
    where = log if log is not None else (rec.source or None)
    toks = model_tokens(est)
    if rec.mag_uT is None and _needs_mag(toks):
        raise DataError(f"missing channel 'mag': the model's channels {est.spec} need a magnetometer, "
                        f"the record has none", where)
    if rec.baro_m is None and "Baro" in toks:
        raise DataError(f"missing channel 'baro': the model's channels {est.spec} need a barometer, "
                        f"the record has none", where)
    dcfg, dinfo = model_dataset_config(est)
    rate = dcfg.rate_hz if dcfg.rate_hz is not None else None
    if rate is None:
        raise ConfigError("the model's dataset config gives a decimation factor but no NN rate; a log needs a rate")
    m, pinfo = _prepare(rec, rate, where)
    st = None
    if states is not None:
        st = read_states(states, with_heading=True) if isinstance(states, (str, Path)) else [tuple(x) for x in states]
        if not st or any(len(x) not in (3, 4) for x in st):
            raise DataError("initial states must be (t_s, p, v) or (t_s, p, v, heading_rad) rows", states)
    heading = st[0][3] if st and len(st[0]) == 4 else None
    # the attitude for the TUM file: a filter the model reads (6-axis ones included), else EKF, else VQF6
    att = next((f for f in (ch.filter_of(x) for x in toks) if f is not None), None)
    extra = ([f"{att}q"] if f"{att}q" not in toks else []) if att else (["EKFq"] if m.mag_uT is not None else [])
    label = f"log {Path(log).name}" if log is not None else f"record {rec.source or ''}".strip()
    arrs, dcfg, _ = model_channels(est, m, extra_tokens=extra, path=where, where=label)
    # the outputs are at the NN rate: the raw-rate arrays are no longer needed, and are freed here
    # when the caller handed the record over (estimate_log passes read_log's result directly)
    source, plausibility, has_mag = rec.source, rec.meta.get("plausibility", {}), m.mag_uT is not None
    del rec, m
    t = np.round(arrs["t_s"] - arrs["t_s"][0], 9)  # ns: no float noise such as 0.009999... in the CSV
    starts = None
    if st is not None:
        starts = []
        for ts, p, v, *_ in st:
            k = int(np.searchsorted(t, ts - 0.5 / rate))
            if k >= t.shape[0]:
                raise DataError(f"initial state at t = {ts:g} s is after the log's end ({t[-1]:.3f} s)", states)
            starts.append((k, p, v))
    if heading is not None:
        # the 6-axis filters' heading from the first state: record_channels(heading_rad=, heading_index=)
        # aligns its output the same way (align_heading), so this is the channels it would compute
        align_heading(arrs, float(heading), starts[0][0])
    acc = predict_arrays(est, arrs, where)
    if att or extra:
        quat = arrs[f"{att or 'EKF'}q"]
        att_name = att or "EKF"
    else:
        q6 = {"VQF6q": run_filter("VQF6", MargRecord(t_s=arrs["t_s"], acc_mps2=arrs["Acc"], gyr_rads=arrs["Gyr"],
                                                      mag_uT=None, rate_hz=float(rate)), dcfg.filter_config).quat_wxyz}
        if heading is not None:
            align_heading(q6, float(heading), starts[0][0])
        quat, att_name = q6["VQF6q"], "VQF6"
    rest = detect_rest(arrs["Acc"], arrs["Gyr"], float(rate), cfg) if cfg.reset == "rest" and not starts else None
    vel, pos, win = integrate_windows(t, acc, rest=rest, starts=starts, p0=cfg.p0_m, v0=cfg.v0_mps)
    meta = {
        "format": FORMAT, "log": str(log) if log is not None else source, "log_index": index,
        "source": source, "model": str(est.path) if est.path is not None else "",
        "spec": est.spec, "columns": ch.columns(est.spec), "rate_hz": float(rate), "attitude": att_name,
        "has_mag": has_mag, "reset": "states" if starts else cfg.reset, "heading_rad": heading,
        "windows": int(win.max() + 1) if win.size else 0, "rest_fraction": float(np.mean(win < 0)),
        "config": to_dict(cfg), "dataset_config": {"source": dinfo["source"], "config": to_dict(dcfg)},
        "prepare": pinfo, "plausibility": plausibility,
        "duration_s": float(t[-1]), "samples": int(t.shape[0]),
        "wall_s": time.perf_counter() - t0,
    }
    return EstimateRecord(t_s=t, acc_mps2=acc, vel_mps=vel, pos_m=pos, quat_wxyz=quat, window=win,
                          rest=win < 0 if rest is not None else np.zeros(t.shape[0], dtype=bool), meta=meta)


def estimate_log(log, model, cfg: EstimateConfig | None = None, mapping=None, states=None, index: int = 1) -> dict:
    """Read ``log`` and run ``model`` on it (:func:`estimate_record`); returns its fields as a dict:
    ``t_s``, ``acc_mps2``, ``vel_mps``, ``pos_m``, ``quat_wxyz``, ``window``, ``rest`` and ``meta``.

    Parameters
    ----------
    log : log file (any reader of :mod:`margnet.io.logs`)
    model : a loaded model (either kind) or a model file
    mapping : generic mapping (path or LogMapping), optional
    states : path of an initial-state CSV (:func:`read_states`) or a list of ``(t_s, p, v)``, optional
    index : 1-based log index in multi-log files
    """
    from margnet.io.logs import read_log
    from margnet.nn import Estimator
    from margnet.real.inputs import model_tokens

    t0 = time.perf_counter()
    est = Estimator.load(model) if isinstance(model, (str, Path)) else model
    toks = model_tokens(est)
    need = ("acc", "gyr") + (("mag",) if _needs_mag(toks) else ()) + (("baro",) if "Baro" in toks else ())
    # the record straight into estimate_record (no reference held here), which frees its raw-rate
    # arrays once the NN-rate channels are made: they do not sit beside the network's working set
    return estimate_record(est, read_log(log, mapping, index=index, required=need), cfg, states, log=log,
                           index=index, t0=t0).to_dict()


CSV_COLUMNS = ("t_s", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2", "vel_x_mps", "vel_y_mps", "vel_z_mps",
               "pos_x_m", "pos_y_m", "pos_z_m", "window", "rest")


def _write_csv(fh, t, a, v, p, window, rest, chunk: int = 1 << 16) -> None:
    """``estimate.csv``: the header, then one row per sample, floats as ``repr`` (shortest round trip).

    The bytes :mod:`csv`'s writer gave with ``repr(float(x))`` cells (``\\r\\n`` line ends), ~2x faster:
    one ``%`` format per row on ``tolist()`` values (Python floats, so ``%r`` is ``repr``), written
    ``chunk`` rows at a time so the text never holds more than a chunk. The float formatting itself
    (~0.7 us a number) is what remains.
    """
    fh.write(",".join(CSV_COLUMNS) + "\r\n")
    row = ",".join(["%r"] * 10 + ["%d", "%d"]) + "\r\n"
    for s in range(0, t.shape[0], chunk):
        e = min(t.shape[0], s + chunk)
        vals = np.column_stack([t[s:e], a[s:e], v[s:e], p[s:e]]).tolist()
        tail = zip(np.asarray(window[s:e], dtype=np.int64).tolist(), np.asarray(rest[s:e], dtype=np.int64).tolist(),
                   strict=True)
        fh.write("".join([row % (*x, w, r) for x, (w, r) in zip(vals, tail, strict=True)]))


def write_outputs(res: dict | EstimateRecord, out_dir, plot: bool = True) -> dict[str, str]:
    """``estimate.csv``, ``estimate.h5``, ``trajectory.tum`` (and ``estimate.png``) in ``out_dir``, atomically.

    ``res``: :func:`estimate_log`'s dict or an :class:`~margnet.core.records.EstimateRecord`.
    """
    if isinstance(res, EstimateRecord):
        res = res.to_dict()
    from margnet.core.provenance import atomic_path, code_version
    from margnet.io.h5 import h5_create, put, put_json_attr
    from margnet.metrics.trajectory import write_tum

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    t, a, v, p = res["t_s"], res["acc_mps2"], res["vel_mps"], res["pos_m"]
    files = {"csv": str(d / "estimate.csv"), "h5": str(d / "estimate.h5"), "tum": str(d / "trajectory.tum")}
    with atomic_path(files["csv"]) as tmp, open(tmp, "w", newline="") as fh:
        _write_csv(fh, t, a, v, p, res["window"], res["rest"])
    with h5_create(files["h5"]) as f:
        f.attrs["format"] = FORMAT
        f.attrs["code_version"] = code_version()
        put_json_attr(f, "meta", res["meta"])
        put(f, "t_s", t, unit="s")
        put(f, "acc_mps2", a, unit="m/s2", frame="world ENU, gravity excluded")
        put(f, "vel_mps", v, unit="m/s", frame="world ENU")
        put(f, "pos_m", p, unit="m", frame="world ENU")
        put(f, "quat_wxyz", res["quat_wxyz"], unit="1", frame=f"body -> world ENU ({res['meta']['attitude']})")
        put(f, "window", res["window"], unit="1")
        put(f, "rest", res["rest"].astype(np.uint8), unit="1")
    write_tum(files["tum"], t, p, res["quat_wxyz"])
    if plot:
        files["png"] = str(d / "estimate.png")
        plot_estimate(res, files["png"])
    return files


def plot_estimate(res: dict, path) -> None:
    """Acceleration, velocity and position vs time, and the horizontal path (PNG, Agg, atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from margnet.core.provenance import atomic_path

    t = res["t_s"]
    fig, axs = plt.subplots(2, 2, figsize=(12, 7), constrained_layout=True)
    for ax, key, lab in ((axs[0, 0], "acc_mps2", "acceleration (m/s$^2$)"), (axs[0, 1], "vel_mps", "velocity (m/s)"),
                         (axs[1, 0], "pos_m", "position (m)")):
        for k, c in enumerate("XYZ"):
            ax.plot(t, res[key][:, k], lw=0.8, label=c)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    r = res["rest"]
    if r.any():
        axs[0, 1].fill_between(t, 0, 1, where=r, transform=axs[0, 1].get_xaxis_transform(), color="0.85",
                               label="rest", zorder=0)
    ax = axs[1, 1]
    ax.plot(res["pos_m"][:, 0], res["pos_m"][:, 1], lw=0.8)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    m = res["meta"]
    fig.suptitle(f"{Path(m['log']).name}: {m['spec']} ({Path(m['model']).name}), reset {m['reset']}", fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png", metadata={"Software": None})
    plt.close(fig)
