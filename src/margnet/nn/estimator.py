"""A trained network with its scaling and metadata: ``Estimator.load(path).predict(X, seg)``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from margnet.core.errors import DataError, ModelFileError, check_finite
from margnet.nn.flops import flops_per_sample
from margnet.nn.modelfile import arch_to_meta, model_kind, network_from_file, read_model_file, save_model
from margnet.nn.models import Architecture, Network, delay_embed, layer_sources
from margnet.nn.scaling import MinMax

if TYPE_CHECKING:
    from margnet.nn.hybrid import HybridEstimator


class Estimator:
    """Network + input/output scaling + metadata (channel spec, training record, metrics).

    Parameters
    ----------
    net : trained network on processed, delayed inputs
    in_scale, out_scale : fitted :class:`MinMax` of the raw inputs and targets
    spec : channel spec of the inputs (e.g. ``"AccGyrMagGRDeIMUf"``), None if unknown
    columns : column names of the raw inputs, in order
    meta : extra JSON-ready metadata (``training``, ``dataset``, ``metrics``, ...)
    """

    kind = "network"  # the default estimator's class (margnet.nn.hybrid) says "hybrid"

    def __init__(self, net: Network, in_scale: MinMax, out_scale: MinMax, spec: str | None = None,
                 columns: list[str] | None = None, meta: dict | None = None):
        self.net = net
        self.in_scale = in_scale
        self.out_scale = out_scale
        self.spec = spec
        self.columns = None if columns is None else list(columns)
        self.meta = dict(meta or {})
        self.path: Path | None = None
        self._fused: dict = {}

    # -- description -----------------------------------------------------------------------
    @property
    def arch(self) -> Architecture:
        return self.net.arch

    @property
    def n_in(self) -> int:
        """Raw input channels expected by :meth:`predict`."""
        return self.in_scale.n

    @property
    def n_params(self) -> int:
        return self.net.n_params

    @property
    def flops(self) -> int:
        """FLOPs per sample, paper convention (:mod:`margnet.nn.flops`)."""
        return flops_per_sample(self.arch, self.in_scale.n_kept, self.net.n_out, self.in_scale.enabled)

    def metadata(self) -> dict:
        """The full JSON metadata written to a model file."""
        from margnet.core.provenance import code_version

        meta = {
            "arch": arch_to_meta(self.arch), "n_in": self.n_in, "n_out": self.net.n_out,
            "outputs": ["X", "Y", "Z"][: self.net.n_out], "output_unit": "m/s2, world ENU",
            "spec": self.spec, "columns": self.columns,
            "scaling": {"input": self.in_scale.to_dict(), "output": self.out_scale.to_dict()},
            "parameters": self.n_params, "flops_per_sample": self.flops,
        }
        for k, v in self.meta.items():
            meta.setdefault(k, v)
        if not meta.get("code_version"):  # a loaded model keeps the version that trained it
            meta["code_version"] = code_version()
        return meta

    # -- files -----------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the model file (atomic; same weights + metadata -> same bytes)."""
        return save_model(path, self.net, self.metadata())

    @classmethod
    def load(cls, path: str | Path) -> Estimator | HybridEstimator:
        """Read a model file; raises ModelFileError on any mismatch.

        A network's file (written by :meth:`save`) gives an instance of ``cls``; the default
        estimator's file (``meta["estimator"]["kind"] == "hybrid"``) gives a
        :class:`~margnet.nn.hybrid.HybridEstimator`, so every command that loads models takes both.
        """
        tensors, meta = read_model_file(path)
        kind = model_kind(meta)
        if kind == "hybrid":
            from margnet.nn.hybrid import HybridEstimator  # lazy: the hybrid pulls numba (bias handler, KF)

            return HybridEstimator.from_file(tensors, meta, path)
        if kind != "network":
            raise ModelFileError(f"unknown estimator kind {kind!r} (this margnet reads networks and 'hybrid')", path)
        net, s_in, s_out, meta = network_from_file(tensors, meta, path)
        known = {"arch", "n_in", "n_out", "outputs", "output_unit", "spec", "columns", "scaling", "parameters",
                 "flops_per_sample", "format", "tensors"}
        est = cls(net, s_in, s_out, meta.get("spec"), meta.get("columns"),
                  {k: v for k, v in meta.items() if k not in known})
        est.meta.setdefault("code_version", meta.get("code_version"))
        est.path = Path(path)
        return est

    @property
    def fallback(self) -> bool:
        """Whether the model is a plain filter's output (never, for a network)."""
        return False

    def check_columns(self, columns, source: str | Path | None = None) -> None:
        """Raise ModelFileError when ``columns`` (a dataset's) differ from the model's."""
        if self.columns is not None and list(columns) != self.columns:
            raise ModelFileError(
                f"model was trained on columns {self.columns} ({self.spec}), but the data gives {list(columns)}",
                source)

    # -- inference -------------------------------------------------------------------------
    def fused(self, dtype=np.float64) -> Network:
        """The network with mapminmax folded into the weights: raw kept inputs -> raw outputs.

        ``IW @ (g * (x - xmin) + ymin) = (IW * g) @ x + IW @ (ymin - g * xmin)`` for every
        input weight (per tap for the FTDNN), and the reverse mapping of the outputs is
        folded into the output layer, so inference is the bare network.
        """
        key = np.dtype(dtype).str
        if key in self._fused:
            return self._fused[key]
        net = self.net.copy()
        g_in, off_in = self.in_scale.gain, self.in_scale.ymin - self.in_scale.gain * self.in_scale.xmin
        taps = len(self.arch.delays)
        g_rep, off_rep = np.tile(g_in, taps), np.tile(off_in, taps)
        for m in range(1, net.n_layers + 1):
            if layer_sources(self.arch, m)[0]:
                W = net.params[f"IW{m}"]
                net.params[f"b{m}"] = net.params[f"b{m}"] + W @ off_rep
                net.params[f"IW{m}"] = W * g_rep[None, :]
        L = net.n_layers
        so = self.out_scale
        inv = 1.0 / so.gain
        for k in [k for k in net.params if k.startswith(("IW", "LW")) and int(k[2:].split("_")[0]) == L]:
            net.params[k] = net.params[k] * inv[:, None]
        net.params[f"b{L}"] = (net.params[f"b{L}"] - so.ymin) * inv + so.xmin
        self._fused[key] = net
        return net

    def predict(self, X, seg=None, dtype=np.float64, batch: int = 8192) -> np.ndarray:
        """External acceleration (N, 3), m/s^2 world ENU, for raw inputs ``X`` (N, n_in).

        Parameters
        ----------
        X : raw channels in the model's column order (``self.columns``)
        seg : (N,) scenario ids; delays (FTDNN) never cross a change of ``seg``
        dtype : compute type; float32 is faster (docs/nn.md), ~1e-6 relative error
        batch : samples per batch of the forward pass
        """
        X = np.asarray(X)
        if X.ndim != 2 or X.shape[1] != self.n_in:
            raise DataError(f"model expects (N, {self.n_in}) inputs ({self.spec}), got shape {X.shape}")
        if not np.issubdtype(X.dtype, np.floating):
            X = X.astype(np.float64)
        check_finite("model inputs", X)
        Xk = X[:, self.in_scale.keep] if self.in_scale.n_kept != self.n_in else X
        U = delay_embed(Xk, seg, self.arch.delays)
        return self.fused(dtype).forward(U, dtype=dtype, batch=batch)

    def predict_reference(self, X, seg=None) -> np.ndarray:
        """:meth:`predict` by the explicit route (scale, network, unscale) in float64 (tests)."""
        U = delay_embed(self.in_scale.apply(X), seg, self.arch.delays)
        return self.out_scale.reverse(self.net.forward(U))
