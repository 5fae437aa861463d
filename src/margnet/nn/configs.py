"""Trainer configurations (torch-free, so configs load without importing torch)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from margnet.core.errors import ConfigError


@dataclass
class LMConfig:
    """``trainlm`` parameters (MATLAB defaults) plus chunking and device.

    ``max_time_s`` (s, None = no limit) is MATLAB's ``time``; ``chunk`` is the number of
    samples per Jacobian chunk (0 = 4096 for the factored path, 2048 for the dense one on
    the CPU, 16384 on CUDA); ``device`` is
    ``auto``/``cpu``/``cuda``. On CPU the ``J^T J`` products of large nets run in OpenBLAS
    ``dsyrk`` with its own threads (``OPENBLAS_NUM_THREADS``) while torch is kept to one
    thread: two spinning thread pools on the same cores slow ``dsyrk`` down (docs/nn.md).
    ``subsample = k`` trains on every k-th training sample only (1 = all, as MATLAB): the
    epoch cost is proportional to the samples, and 175 000 samples over-determine 2567
    parameters many times (docs/nn.md has the measured effect on quality).

    ``jtj`` is how ``J^T J`` is accumulated: ``"factored"`` from the Kronecker factors of the
    Jacobian rows (:mod:`margnet.nn.jtj`, numpy on the CPU; about 4.5x fewer multiply-adds for
    CFNN2H34), ``"dense"`` from the full Jacobian (``dsyrk`` / ``torch.addmm``; the reference,
    and the CUDA path), ``"auto"`` = factored on the CPU, dense on CUDA. ``jtj_dtype`` is the
    dtype of the factored chunk products (``"float32"`` runs BLAS at about twice the float64
    rate; chunks are accumulated in float64 either way); the dense path is always float64.
    """

    epochs: int = 1000
    goal: float = 0.0
    max_fail: int = 6
    min_grad: float = 1e-7
    mu: float = 0.001
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    max_time_s: float | None = None
    chunk: int = 0
    device: str = "auto"
    subsample: int = 1
    jtj: Literal["auto", "factored", "dense"] = "auto"
    jtj_dtype: Literal["float64", "float32"] = "float64"

    def __post_init__(self):
        if self.jtj not in ("auto", "factored", "dense"):
            raise ConfigError(f"lm: jtj must be auto, factored or dense, got {self.jtj!r}")
        if self.jtj_dtype not in ("float64", "float32"):
            raise ConfigError(f"lm: jtj_dtype must be float64 or float32, got {self.jtj_dtype!r}")
        if self.epochs < 0 or self.max_fail < 1 or self.chunk < 0 or self.subsample < 1:
            raise ConfigError("lm: epochs >= 0, max_fail >= 1, chunk >= 0 and subsample >= 1 are required")
        if not (0 < self.mu_dec < 1 < self.mu_inc) or self.mu <= 0 or self.mu_max <= 0:
            raise ConfigError("lm: need mu > 0, mu_max > 0, 0 < mu_dec < 1 < mu_inc")
        if self.max_time_s is not None and not (math.isfinite(self.max_time_s) and self.max_time_s > 0):
            raise ConfigError("lm: max_time_s must be a positive, finite number of seconds (or omitted for no "
                              f"limit), got {self.max_time_s!r}")


@dataclass
class FastConfig:
    """Knobs of the fast trainer (times in s, rates per step).

    ``method``: ``"adam"`` (default) is mini-batch Adam (``batch``, ``lr``, cosine to
    ``lr_final``, plateau cuts, ``patience`` default 20); ``"lm"`` is ``trainlm`` (MATLAB
    defaults, :class:`LMConfig`) on every ``subsample``-th training sample, stopping after
    ``patience`` validation failures (default 6, as MATLAB); ``"lbfgs"`` is full-batch
    L-BFGS. ``epochs``, ``max_time_s`` and ``device`` apply to all three; the
    Adam/L-BFGS ones run on ``device`` ("auto" = LM's choice for "lm", CPU otherwise).
    ``threads`` is torch's intra-op thread count while training (restored afterwards);
    1 by default: mini-batch ops are too small to share, and on a busy 2-core machine two
    threads made an epoch slower (docs/nn.md).
    """

    method: Literal["adam", "lm", "lbfgs"] = "adam"
    subsample: int = 8
    epochs: int = 300
    batch: int = 256
    lr: float = 0.01
    lr_final: float = 1e-4
    plateau: int = 8
    plateau_factor: float = 0.3
    patience: int | None = None
    max_time_s: float | None = None
    dtype: Literal["float32", "float64"] = "float32"
    device: str = "auto"
    threads: int | None = 1

    def __post_init__(self):
        if self.epochs < 1 or self.batch < 1 or self.plateau < 1 or self.subsample < 1:
            raise ConfigError("fast: epochs, batch, plateau and subsample must be >= 1")
        if self.patience is not None and self.patience < 1:
            raise ConfigError("fast: patience must be >= 1 (or omitted for the method's default)")
        if not (self.lr > 0 and 0 < self.lr_final <= self.lr and 0 < self.plateau_factor < 1):
            raise ConfigError("fast: need lr > 0, 0 < lr_final <= lr, 0 < plateau_factor < 1")
        if self.max_time_s is not None and not (math.isfinite(self.max_time_s) and self.max_time_s > 0):
            raise ConfigError("fast: max_time_s must be a positive, finite number of seconds (or omitted for no "
                              f"limit), got {self.max_time_s!r}")

    @property
    def patience_or_default(self) -> int:
        """Validation failures before stopping: ``patience``, else 6 for LM and 20 for Adam/L-BFGS."""
        if self.patience is not None:
            return self.patience
        return 6 if self.method == "lm" else 20
