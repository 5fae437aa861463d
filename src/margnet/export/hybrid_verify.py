"""The C default estimator against Python: check scenario, Python reference, ctypes driver, comparison.

:func:`hybrid_scenario` is a synthetic flight that starts still (so the bias calibration kicks in)
with a barometer; :func:`python_hybrid` is the same estimator in float64 (the dataset build +
:meth:`HybridEstimator.predict <margnet.nn.hybrid.HybridEstimator.predict>` on the decimated
channels); :class:`HybridLib` builds the exported C with ``templates/hybrid_harness.c`` as a shared
library; :func:`verify_hybrid` compares the two.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import tempfile
from pathlib import Path

import numpy as np

from margnet.core import frames
from margnet.core.errors import DataError
from margnet.core.records import MargRecord, Scenario, TruthRecord
from margnet.dataset import process_scenario
from margnet.export.c_model import MODEL_C
from margnet.export.cbuild import PEDANTIC, compile_c
from margnet.export.chain import FILTERS_C, ChainSettings
from margnet.export.csource import ExportError, c_array, render, template
from margnet.export.hybrid import HYBRID_C, HYBRID_RTOL
from margnet.features import channels as ch
from margnet.features.bias import bias_correct
from margnet.features.compute import needed_filters
from margnet.filters.synth import EARTH_FIELD_UT
from margnet.nn.hybrid import HybridEstimator

#: Flag bits of ``margnet_hybrid_step``.
NEW, HELD, CALIBRATED = 1, 2, 4


def _sines(rng, t: np.ndarray, amp: float, f_max: float, n_sines: int = 4) -> np.ndarray:
    out = np.zeros((t.shape[0], 3))
    for j in range(3):
        for _ in range(n_sines):
            out[:, j] += amp / n_sines * np.sin(2 * np.pi * rng.uniform(0.05, f_max) * t + rng.uniform(0, 2 * np.pi))
    return out


def hybrid_scenario(seconds: float, raw_rate_hz: float, seed: int = 0, still_s: float = 3.0,
                    pauses: tuple[tuple[float, float], ...] = (), altitude_m: float = 250.0,
                    acc_bias=(0.12, -0.08, 0.1)) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A synthetic flight for the checks: ``(gyr, acc, mag, baro)`` at the raw rate, (N, 3) and (N,).

    At rest (noise only) for ``still_s`` and during every ``(start, stop)`` of ``pauses``, elsewhere a
    smooth rotation (0.5 rad/s amplitude, from level) and world acceleration (1 m/s^2), ramped in and
    out over 0.5 s; a constant body-frame accelerometer bias (what the calibration removes) and a
    barometer (true height + ``altitude_m`` + 0.05 m noise).
    """
    rng = np.random.default_rng(seed)
    n = int(round(seconds * raw_rate_hz))
    dt = 1.0 / raw_rate_hz
    t = np.arange(n) * dt

    def ramp(x):
        return np.clip(x / 0.5, 0.0, 1.0) ** 2

    env = ramp(t - still_s)
    for a, b in pauses:
        env = env * np.maximum(ramp(a - t), ramp(t - b))
    w = _sines(rng, t, 0.5, 0.5) * env[:, None]
    a_ext = _sines(rng, t, 1.0, 1.0) * env[:, None]
    q = np.empty((n, 4))
    q[0] = [1.0, 0.0, 0.0, 0.0]
    steps = frames.quat_from_rotvec(w * dt)
    for k in range(n - 1):
        q[k + 1] = frames.quat_mul(q[k], steps[k])
        q[k + 1] /= np.linalg.norm(q[k + 1])
    sf = frames.quat_rotate_inv(q, a_ext - frames.G_WORLD_MPS2)
    acc = sf + np.asarray(acc_bias, dtype=float) + 0.05 * rng.standard_normal((n, 3))
    mag = frames.quat_rotate_inv(q, np.broadcast_to(EARTH_FIELD_UT, (n, 3))) + 0.3 * rng.standard_normal((n, 3))
    gyr = w + 0.005 * rng.standard_normal((n, 3))
    vz = np.cumsum(a_ext[:, 2]) * dt
    baro = altitude_m + np.cumsum(vz) * dt + 0.05 * rng.standard_normal(n)
    return gyr, acc, mag, baro


def python_hybrid(est: HybridEstimator, settings: ChainSettings, gyr, acc, mag, baro) -> dict:
    """The estimator in Python (float64) on the decimated channels of raw samples.

    Returns ``{"out" (M, 3), "a0" (M, 3) bias-handled base, "X" (M, n_in) the model's inputs,
    "calibrated" (bool), "k0" (the NN-rate sample from which the bias is subtracted, or None)}``.
    """
    gyr, acc, mag = (np.asarray(a, dtype=np.float64) for a in (gyr, acc, mag))
    n = gyr.shape[0]
    t = np.arange(n) / settings.raw_rate_hz
    z3, q = np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    truth = TruthRecord(t_s=t, pos_m=z3, vel_mps=z3, acc_mps2=z3, quat_wxyz=q, gyr_rads=gyr, sf_mps2=acc,
                        mag_uT=mag, joints=np.zeros((n, 6)), rate_hz=settings.raw_rate_hz)
    marg = MargRecord(t_s=t, acc_mps2=acc, gyr_rads=gyr, mag_uT=mag, rate_hz=settings.raw_rate_hz, source="hybrid",
                      baro_m=None if baro is None else np.asarray(baro, dtype=np.float64))
    cfg = dataclasses.replace(settings.dataset, filters=needed_filters(ch.parse(est.spec)))
    arrs = process_scenario(Scenario("hybrid", "check", truth, marg), settings.factor, cfg, settings.raw_rate_hz)
    X = np.concatenate([arrs[tok][:, keep] for tok, keep in ch.selection(est.spec)], axis=1)
    out = est.predict(X)
    a0 = est.features(X)[0].a0
    base = est.plan.base
    _, _, info = bias_correct(arrs[base], arrs[ch.quat_token(base)], arrs["Acc"], arrs["Gyr"], est.rate_hz, est.bias)
    k0 = int(round(info["calibration_s"] * est.rate_hz)) if info["calibrated"] else None
    return {"out": out, "a0": a0, "X": X, "calibrated": bool(info["calibrated"]), "k0": k0}


class HybridLib:
    """The exported C estimator of a directory, built as a shared library and driven through ctypes."""

    def __init__(self, c_dir: str | Path, cc: str | None = None, flags=()):
        self._tmp = tempfile.TemporaryDirectory(prefix="margnet-hybrid-")
        d = Path(c_dir)
        h = Path(self._tmp.name) / "hybrid_harness.c"
        h.write_text(template("hybrid_harness.c"))
        so = Path(self._tmp.name) / "libmargnet_hybrid.so"
        srcs = [h, d / HYBRID_C, d / FILTERS_C] + ([d / MODEL_C] if (d / MODEL_C).is_file() else [])
        compile_c(srcs, so, d, cc, tuple(flags) or PEDANTIC, shared=True)
        self.lib = ctypes.CDLL(str(so))
        self.lib.margnet_hybrid_h_state_bytes.restype = ctypes.c_size_t
        fp = np.ctypeslib.ndpointer(np.float32, flags="C_CONTIGUOUS")
        self.lib.margnet_hybrid_h_run.restype = ctypes.c_long
        self.lib.margnet_hybrid_h_run.argtypes = [ctypes.c_long, fp, fp, fp, fp, fp, fp,
                                                  np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS")]

    @property
    def state_bytes(self) -> int:
        """``sizeof(margnet_hybrid_state)`` as the compiler laid it out."""
        return int(self.lib.margnet_hybrid_h_state_bytes())

    def run(self, gyr, acc, mag, baro=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Feed raw samples from a fresh state (``baro`` (N,) or None: zeros).

        Returns ``(out (M, 3), a0 (M, 3), flags (N,))``: outputs and the bias-handled base at the NN
        rate (float32 -> float64), ``margnet_hybrid_step``'s return value per raw sample.
        """
        arrs = [np.ascontiguousarray(a, dtype=np.float32) for a in (gyr, acc, mag)]
        n = arrs[0].shape[0]
        for a in arrs:
            if a.shape != (n, 3):
                raise DataError(f"inputs must be (N, 3) arrays of equal length, got {a.shape}")
        b = np.zeros(n, dtype=np.float32) if baro is None else np.ascontiguousarray(baro, dtype=np.float32)
        if b.shape != (n,):
            raise DataError(f"baro must be (N,), got {b.shape}")
        out = np.zeros((n, 3), dtype=np.float32)
        a0 = np.zeros((n, 3), dtype=np.float32)
        flags = np.zeros(n, dtype=np.int32)
        m = self.lib.margnet_hybrid_h_run(n, *arrs, b, out, a0, flags)
        return out[:m].astype(np.float64), a0[:m].astype(np.float64), flags

    def close(self) -> None:
        self._tmp.cleanup()


def first_calibrated(flags: np.ndarray) -> int | None:
    """NN-rate index of the first output flagged ``MARGNET_HYBRID_CALIBRATED`` (None: never)."""
    nn = np.asarray(flags)[(np.asarray(flags) & NEW) != 0]
    hit = np.flatnonzero(nn & CALIBRATED)
    return int(hit[0]) if hit.size else None


def differences(c_out: np.ndarray, py_out: np.ndarray) -> dict:
    """``max_rel_err`` (max |c - py| / max |py|), ``max_abs_err`` (m/s^2) and per axis abs errors."""
    if c_out.shape != py_out.shape:
        raise ExportError(f"C gave {c_out.shape[0]} outputs, Python {py_out.shape[0]}")
    if not np.all(np.isfinite(c_out)):
        return {"max_rel_err": math.inf, "max_abs_err": math.inf, "axis_max_abs_err": [math.inf] * 3}
    err = np.abs(c_out - py_out)
    scale = float(np.max(np.abs(py_out)))
    return {"max_rel_err": float(err.max() / scale) if scale > 0 else float(err.max()),
            "max_abs_err": float(err.max()), "axis_max_abs_err": [float(v) for v in err.max(axis=0)]}


def verify_hybrid(est: HybridEstimator, settings: ChainSettings, c_dir: str | Path, seconds: float = 30.0,
                  seed: int = 0, cc: str | None = None, **scenario) -> dict:
    """Run the C estimator and Python on :func:`hybrid_scenario`; returns the differences.

    Returns
    -------
    dict with ``max_rel_err``, ``max_abs_err``, ``axis_max_abs_err`` (outputs), ``a0_max_abs_err``
    (bias-handled base), ``calibrated_at`` ``{"c", "python"}`` (NN-rate sample, None: never),
    ``outputs``, ``state_bytes`` (compiler's sizeof), ``seconds``, ``rtol``.
    """
    gyr, acc, mag, baro = hybrid_scenario(seconds, settings.raw_rate_hz, seed, **scenario)
    py = python_hybrid(est, settings, gyr, acc, mag, baro)
    lib = HybridLib(c_dir, cc)
    try:
        c_out, c_a0, flags = lib.run(gyr, acc, mag, baro)
        size = lib.state_bytes
    finally:
        lib.close()
    res = differences(c_out, py["out"])
    res.update({"a0_max_abs_err": differences(c_a0, py["a0"])["max_abs_err"],
                "calibrated_at": {"c": first_calibrated(flags), "python": py["k0"]},
                "outputs": int(py["out"].shape[0]), "state_bytes": size, "seconds": float(seconds),
                "rtol": HYBRID_RTOL})
    return res


def bench_source(settings: ChainSettings, seed: int = 0) -> str:
    """A C99 ``main`` timing ``margnet_hybrid_step`` per raw sample (``templates/hybrid_bench.c``).

    Samples: ``64 D`` raw samples of :func:`hybrid_scenario` from 5 s on (moving, so the initial still
    run ends at once: the steady state), cycled; median and minimum over the repetitions of the mean
    time per call (:func:`margnet.export.cbuild.measure` builds and runs it).
    """
    D = settings.factor
    gyr, acc, mag, baro = hybrid_scenario(5.0 + 64 * D / settings.raw_rate_hz, settings.raw_rate_hz, seed)
    k = int(round(5.0 * settings.raw_rate_hz))
    raw = np.concatenate([gyr, acc, mag, (baro - baro[0])[:, None]], axis=1)[k:k + 64 * D]
    return render("hybrid_bench.c", raw_samples=c_array("raw_samples", raw).rstrip("\n"), n_raw=raw.shape[0])
