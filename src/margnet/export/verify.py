"""The C chain against the Python pipeline: ctypes driver, Python reference, timing harness.

:class:`ChainLib` builds the exported chain with ``templates/margnet_harness.c`` as a shared
library; :func:`python_chain` is the same chain in float64 (the dataset build +
``Estimator.predict``); :func:`verify_chain` compares the two on :func:`check_scenario`.
:func:`bench_source` renders ``templates/margnet_bench.c``, the timing ``main`` that
:func:`margnet.export.cbuild.measure` builds and runs.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import tempfile
from pathlib import Path

import numpy as np

from margnet.core.errors import DataError
from margnet.core.records import MargRecord, Scenario, TruthRecord
from margnet.dataset import process_scenario
from margnet.export.c_model import MODEL_C, CModel
from margnet.export.cbuild import PEDANTIC, compile_c
from margnet.export.chain import CHAIN_C, FILTERS_C, CChain, ChainSettings, needs
from margnet.export.csource import ExportError, c_array, flit, render, render_lines, template
from margnet.features import channels as ch
from margnet.features.imuf import decimate
from margnet.filters import EKFConfig, GRDConfig
from margnet.filters.synth import synthetic_marg
from margnet.nn.estimator import Estimator


class ChainLib:
    """The C chain of a directory, built as a shared library and driven through ctypes.

    Parameters
    ----------
    c_dir : directory written by the export (model + chain files)
    n_in : ``MARGNET_N_IN`` of the model
    cc : C compiler (default ``gcc``); flags are :data:`~margnet.export.cbuild.STRICT_FLAGS` + ``flags``
    """

    def __init__(self, c_dir: str | Path, n_in: int, cc: str | None = None, flags=()):
        self._tmp = tempfile.TemporaryDirectory(prefix="margnet-chain-")
        d = Path(c_dir)
        h = Path(self._tmp.name) / "margnet_harness.c"
        h.write_text(template("margnet_harness.c"))
        so = Path(self._tmp.name) / "libmargnet_chain.so"
        compile_c([h, d / CHAIN_C, d / FILTERS_C, d / MODEL_C], so, d, cc, tuple(flags) or PEDANTIC, shared=True)
        self.lib = ctypes.CDLL(str(so))
        self.lib.margnet_h_state_bytes.restype = ctypes.c_size_t
        fp = np.ctypeslib.ndpointer(np.float32, flags="C_CONTIGUOUS")
        self.lib.margnet_h_run.restype = ctypes.c_long
        self.lib.margnet_h_run.argtypes = [ctypes.c_long, fp, fp, fp, fp, fp,
                                           np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS")]
        self.n_in = int(n_in)

    @property
    def state_bytes(self) -> int:
        """``sizeof(margnet_state)`` as the compiler laid it out."""
        return int(self.lib.margnet_h_state_bytes())

    def run(self, gyr, acc, mag) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Feed raw samples (N, 3) from a fresh state.

        Returns
        -------
        out : (M, 3) acceleration outputs (float32 -> float64), one per NN-rate sample
        inputs : (M, MARGNET_N_IN) the network input of each output
        flags : (N,) margnet_step's return value per raw sample
        """
        arrs = [np.ascontiguousarray(a, dtype=np.float32) for a in (gyr, acc, mag)]
        n = arrs[0].shape[0]
        for a in arrs:
            if a.shape != (n, 3):
                raise DataError(f"chain inputs must be (N, 3) arrays of equal length, got {a.shape}")
        out = np.zeros((n, 3), dtype=np.float32)
        inputs = np.zeros((n, self.n_in), dtype=np.float32)
        flags = np.zeros(n, dtype=np.int32)
        m = self.lib.margnet_h_run(n, *arrs, out, inputs, flags)
        return out[:m].astype(np.float64), inputs[:m].astype(np.float64), flags

    def close(self) -> None:
        self._tmp.cleanup()


def python_chain(est: Estimator, settings: ChainSettings, gyr, acc, mag) -> tuple[np.ndarray, np.ndarray]:
    """The same chain in Python (float64): :func:`margnet.dataset.process_scenario` + ``Estimator.predict``.

    Returns ``(out (M, 3), X (M, n_ch))``: the model's outputs and raw inputs at the NN rate.
    """
    use = needs(est.spec)
    gyr, acc, mag = (np.asarray(a, dtype=np.float64) for a in (gyr, acc, mag))
    n = gyr.shape[0]
    t = np.arange(n) / settings.raw_rate_hz
    z3, q = np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    truth = TruthRecord(t_s=t, pos_m=z3, vel_mps=z3, acc_mps2=z3, quat_wxyz=q, gyr_rads=gyr, sf_mps2=acc,
                        mag_uT=mag, joints=np.zeros((n, 6)), rate_hz=settings.raw_rate_hz)
    marg = MargRecord(t_s=t, acc_mps2=acc, gyr_rads=gyr, mag_uT=mag, rate_hz=settings.raw_rate_hz, source="chain")
    filters = [f for f in ("EKF", "GRD") if use[f.lower()]]
    cfg = dataclasses.replace(settings.dataset, filters=filters)
    arrs = process_scenario(Scenario("chain", "check", truth, marg), settings.factor, cfg, settings.raw_rate_hz)
    X = np.concatenate([arrs[tok][:, keep] for tok, keep in ch.selection(est.spec)], axis=1)
    return est.predict(X), X


def check_scenario(seconds: float, raw_rate_hz: float, seed: int = 0):
    """A synthetic MARG sequence at the raw rate for chain checks: ``(gyr, acc, mag)`` (N, 3) each.

    Moderate rotation (0.5 rad/s amplitude) from near level, so the Euler channels stay
    away from their +-pi wrap, where float32 and float64 could land on different sides.
    """
    n = int(round(seconds * raw_rate_hz))
    rec, _q, _a = synthetic_marg(n, raw_rate_hz, seed, rate_amp_rads=0.5, acc_amp_mps2=1.0,
                                 q0_wxyz=[1.0, 0.0, 0.0, 0.0])
    return rec.gyr_rads, rec.acc_mps2, rec.mag_uT


def compare(c_out: np.ndarray, py_out: np.ndarray) -> float:
    """Relative error ``max |c - py| / max |py|`` (one scale for all samples and axes)."""
    if c_out.shape != py_out.shape:
        raise ExportError(f"C chain gave {c_out.shape[0]} outputs, Python {py_out.shape[0]}")
    scale = float(np.max(np.abs(py_out)))
    if not np.all(np.isfinite(c_out)):
        return math.inf
    return float(np.max(np.abs(c_out - py_out)) / scale) if scale > 0 else float(np.max(np.abs(c_out)))


def verify_chain(est: Estimator, settings: ChainSettings, c_dir: str | Path, seconds: float = 30.0,
                 seed: int = 0, cc: str | None = None) -> dict:
    """Run the C chain and the Python chain on :func:`check_scenario`; returns the errors.

    Returns
    -------
    dict with ``max_rel_err`` (outputs), ``input_max_abs_err`` (per column name), ``outputs``,
    ``state_bytes`` (compiler's sizeof), ``seconds``.
    """
    gyr, acc, mag = check_scenario(seconds, settings.raw_rate_hz, seed)
    py_out, X = python_chain(est, settings, gyr, acc, mag)
    lib = ChainLib(c_dir, X.shape[1] * len(est.arch.delays), cc)
    try:
        c_out, c_in, _flags = lib.run(gyr, acc, mag)
        size = lib.state_bytes
    finally:
        lib.close()
    cols = ch.columns(est.spec)
    xin = c_in[:, :X.shape[1]]
    in_err = {c: float(np.max(np.abs(xin[:, j] - X[:, j]))) if xin.shape == X.shape else math.inf
              for j, c in enumerate(cols)}
    return {"max_rel_err": compare(c_out, py_out), "input_max_abs_err": in_err, "outputs": int(py_out.shape[0]),
            "state_bytes": size, "seconds": float(seconds)}


# --- timing harness ----------------------------------------------------------------------------


def bench_source(model: CModel, chain: CChain | None, settings: ChainSettings, seed: int = 0) -> str:
    """A C99 ``main`` timing margnet_forward, the GRD and EKF steps and margnet_step (ns per call).

    Inputs cycle through 64 self-test vectors (network) and 64 NN-rate / ``64 D`` raw samples of a
    synthetic sequence (filters, chain); each figure is the median over the repetitions of the
    mean time per call, plus the minimum (``*_min``), from ``clock_gettime(CLOCK_MONOTONIC)``.
    """
    D = settings.factor
    rate = settings.rate_hz
    gyr, acc, mag = check_scenario(64 * D / settings.raw_rate_hz, settings.raw_rate_hz, seed)
    raw = np.concatenate([gyr, acc, mag], axis=1)[: 64 * D]
    nn = np.concatenate([decimate(a, D) for a in (gyr, acc, mag)], axis=1)[:64]
    fc = settings.dataset.filter_config
    g: GRDConfig = fc.grd
    e: EKFConfig = fc.ekf
    vecs = model.test_in[:64]
    with_chain = chain is not None
    return render("margnet_bench.c",
                  chain_include=['#include "margnet_chain.h"'] if with_chain else [],
                  vec=c_array("vec", vecs).rstrip("\n"), nn_samples=c_array("nn_samples", nn).rstrip("\n"),
                  raw_samples=c_array("raw_samples", raw).rstrip("\n") if with_chain else "",
                  n_vectors=vecs.shape[0], dt=flit(1.0 / rate), grd_beta=flit(g.beta), grd_field_k=flit(g.field_k),
                  ekf_qg=flit(e.gyro_noise ** 2), ekf_qb=flit(e.bias_noise ** 2), ekf_ra2=flit(e.acc_noise ** 2),
                  ekf_rm2=flit(e.mag_noise ** 2), ekf_p0_q=flit(e.init_quat_std ** 2),
                  ekf_p0_b=flit(e.init_bias_std ** 2),
                  chain_timing=render_lines("bench_chain.c", decimation=D, n_raw=64 * D) if with_chain else [])
