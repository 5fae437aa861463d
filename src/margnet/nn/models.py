"""Shallow networks of the paper (§2.7, Table 2): CFNN1, CFNN2 and FTDNN.

Topology follows MATLAB's ``cascadeforwardnet`` / ``timedelaynet``:

* Layers are numbered ``1 .. L`` (hidden, logistic sigmoid ``logsig``) and ``L + 1``
  (output, linear ``purelin``).
* **Cascade** (CFNN1, CFNN2): every layer ``m`` receives the network input through an
  input weight ``IW{m}`` and the output of *every* previous layer ``l < m`` through a
  layer weight ``LW{m,l}``; each layer has a bias ``b{m}``. CFNN2 with H = 34 on 16
  inputs and 3 outputs has 2567 parameters (the paper's count).
* **Feed-forward** (FTDNN, as ``timedelaynet``): only layer 1 sees the input, layer
  ``m`` sees layer ``m - 1``. The input passes a tapped delay line with taps
  ``(0, 1, 2, 3)`` (the current sample and the paper's delays 1:3), so 16 channels give
  64 network inputs. Delays never cross scenario boundaries: before a scenario's first
  sample that first sample is repeated (paper §2.8).

Weights live in numpy float64 arrays named as in MATLAB, written as C identifiers:
``IW{m}`` -> ``"IW1"`` (S_m x n_in), ``LW{m,l}`` -> ``"LW2_1"`` (S_m x S_l),
``b{m}`` -> ``"b1"`` (S_m,). The network works on *processed* inputs and outputs
(see :mod:`margnet.nn.scaling`); :class:`Network.forward` is ``y = f(u)`` on those.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from margnet.core.errors import ConfigError, DataError

ARCHS = ("cfnn1", "cfnn2", "ftdnn")
#: Tapped-delay-line taps of the FTDNN: the current sample and delays 1:3 (16 -> 64 inputs).
FTDNN_DELAYS = (0, 1, 2, 3)


@dataclass(frozen=True)
class Architecture:
    """Shape of a network independent of its data.

    Attributes
    ----------
    name : one of :data:`ARCHS`
    hidden : neurons per hidden layer, e.g. ``(34, 34)`` for CFNN2H34
    delays : input taps in samples, ``(0,)`` for no delay line
    cascade : True for cascade-forward connections, False for a plain feed-forward chain
    """

    name: str
    hidden: tuple[int, ...]
    delays: tuple[int, ...] = (0,)
    cascade: bool = True

    @property
    def label(self) -> str:
        """The paper's abbreviation, e.g. ``CFNN2H34``."""
        return f"{self.name.upper()}H{self.hidden[0]}"


def architecture(name: str, hidden: int) -> Architecture:
    """The paper's architecture ``name`` (cfnn1 / cfnn2 / ftdnn) with ``hidden`` neurons per layer."""
    key = str(name).lower()
    if isinstance(hidden, bool) or not isinstance(hidden, (int, np.integer)) or hidden < 1:
        raise ConfigError(f"hidden must be a positive integer, got {hidden!r}")
    h = int(hidden)
    if key == "cfnn1":
        return Architecture("cfnn1", (h,), (0,), True)
    if key == "cfnn2":
        return Architecture("cfnn2", (h, h), (0,), True)
    if key == "ftdnn":
        return Architecture("ftdnn", (h,), FTDNN_DELAYS, False)
    raise ConfigError(f"unknown architecture {name!r} (valid: {', '.join(ARCHS)})")


def layer_sources(arch: Architecture, m: int) -> tuple[bool, tuple[int, ...]]:
    """Sources of layer ``m`` (1-based): ``(receives the input, previous layers it receives)``."""
    if arch.cascade:
        return True, tuple(range(1, m))
    return m == 1, ((m - 1,) if m > 1 else ())


def tensor_shapes(arch: Architecture, n_in: int, n_out: int) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every weight and bias, in the flat parameter order.

    ``n_in`` is the number of network inputs after the delay line (channels x taps).
    The flat order is, layer by layer: ``IW{m}``, ``LW{m,l}`` (l ascending), ``b{m}``,
    each row-major; the Jacobian and the LM step use it.
    """
    sizes = [*arch.hidden, n_out]
    shapes: dict[str, tuple[int, ...]] = {}
    for m in range(1, len(sizes) + 1):
        has_in, prev = layer_sources(arch, m)
        if has_in:
            shapes[f"IW{m}"] = (sizes[m - 1], n_in)
        for l in prev:
            shapes[f"LW{m}_{l}"] = (sizes[m - 1], sizes[l - 1])
        shapes[f"b{m}"] = (sizes[m - 1],)
    return shapes


def count_parameters(arch: Architecture, n_in: int, n_out: int = 3) -> int:
    """Number of weights and biases (e.g. 2567 for CFNN2H34 with 16 inputs, 3 outputs)."""
    return int(sum(int(np.prod(s)) for s in tensor_shapes(arch, n_in, n_out).values()))


class Network:
    """Weights of one network plus its forward pass (numpy, any float dtype).

    Parameters
    ----------
    arch : Architecture
    n_in : network inputs after the delay line (kept channels x taps)
    n_out : outputs (3: X, Y, Z)
    params : name -> array, shapes as :func:`tensor_shapes`; zeros when omitted
    """

    def __init__(self, arch: Architecture, n_in: int, n_out: int = 3, params: dict[str, np.ndarray] | None = None):
        self.arch = arch
        self.n_in = int(n_in)
        self.n_out = int(n_out)
        self.shapes = tensor_shapes(arch, self.n_in, self.n_out)
        if params is None:
            params = {k: np.zeros(s) for k, s in self.shapes.items()}
        if set(params) != set(self.shapes):
            raise ValueError(f"parameter names {sorted(params)} do not match {sorted(self.shapes)}")
        self.params = {k: np.asarray(params[k], dtype=np.float64).reshape(self.shapes[k]) for k in self.shapes}

    @property
    def n_layers(self) -> int:
        """Number of layers including the output layer."""
        return len(self.arch.hidden) + 1

    @property
    def n_params(self) -> int:
        return int(sum(v.size for v in self.params.values()))

    def get_flat(self) -> np.ndarray:
        """All parameters as one float64 vector in :func:`tensor_shapes` order."""
        return np.concatenate([self.params[k].ravel() for k in self.shapes])

    def set_flat(self, flat: np.ndarray) -> None:
        """Set all parameters from a vector in :func:`tensor_shapes` order."""
        flat = np.asarray(flat, dtype=np.float64)
        if flat.shape != (self.n_params,):
            raise ValueError(f"expected {self.n_params} parameters, got shape {flat.shape}")
        i = 0
        for k, s in self.shapes.items():
            n = int(np.prod(s))
            self.params[k] = flat[i:i + n].reshape(s).copy()
            i += n

    def copy(self) -> Network:
        return Network(self.arch, self.n_in, self.n_out, {k: v.copy() for k, v in self.params.items()})

    def forward(self, U: np.ndarray, dtype=np.float64, batch: int = 8192) -> np.ndarray:
        """Processed outputs ``y`` (N, n_out) for processed inputs ``U`` (N, n_in).

        Computed in ``dtype`` (float32 for fast inference) in batches of ``batch`` samples
        so that the activations stay in cache.
        """
        U = np.asarray(U)
        if U.ndim != 2 or U.shape[1] != self.n_in:
            raise DataError(f"network expects (N, {self.n_in}) inputs, got shape {U.shape}")
        dtype = np.dtype(dtype)
        N = U.shape[0]
        out = np.empty((N, self.n_out), dtype=dtype)
        # All sources live side by side in one buffer S = [u | t1 | t2 | ...]: a cascade
        # layer's sources are then a prefix of S and each layer is one GEMM against its
        # stacked weights [IW_m, LW_m,1, ...]^T (faster than a GEMM per weight; docs/nn.md).
        # Hidden layers store t = tanh(z / 2), since logsig(z) = (1 + t) / 2: the halvings and
        # the affine map are folded into the weights (W_l -> W_l / 2 on t-sources plus a bias
        # term, everything / 2 for hidden targets), so a layer costs a GEMM, a bias add and a
        # tanh -- numpy's tanh is SIMD-vectorised, faster than scipy's expit (docs/nn.md).
        sizes = [*self.arch.hidden, self.n_out]
        offs = np.cumsum([self.n_in, *sizes])
        layers = []
        for m in range(1, self.n_layers + 1):
            has_in, prev = layer_sources(self.arch, m)
            blocks = ([(0, self.n_in, self.params[f"IW{m}"])] if has_in else []) + [
                (int(offs[l - 1]), int(offs[l]), 0.5 * self.params[f"LW{m}_{l}"]) for l in prev]
            lo, hi = blocks[0][0], blocks[-1][1]
            if hi - lo != sum(b - a for a, b, _ in blocks):  # not contiguous: cannot happen for our archs
                raise ValueError("layer sources are not contiguous in the activation buffer")
            W = np.concatenate([w for _, _, w in blocks], axis=1)
            b = self.params[f"b{m}"] + sum(self.params[f"LW{m}_{l}"].sum(axis=1) for l in prev) * 0.5
            if m < self.n_layers:
                W, b = 0.5 * W, 0.5 * b
            layers.append((slice(lo, hi), W.T.astype(dtype), np.asarray(b).astype(dtype),
                           slice(int(offs[m - 1]), int(offs[m]))))
        S = np.empty((min(batch, N), int(offs[-2])), dtype=dtype)
        for s in range(0, N, batch):
            nb = min(batch, N - s)
            buf = S[:nb]
            buf[:, : self.n_in] = U[s:s + nb]
            for m, (src, W, b, dst) in enumerate(layers, start=1):
                z = buf[:, src] @ W
                z += b
                if m < self.n_layers:
                    np.tanh(z, out=buf[:, dst])
                else:
                    out[s:s + nb] = z
        return out


def delay_embed(U: np.ndarray, seg: np.ndarray | None, delays: tuple[int, ...]) -> np.ndarray:
    """Tapped delay line: ``[u(t - d0), u(t - d1), ...]`` per sample, delay-major columns.

    Samples before the start of a scenario (a run of equal ``seg`` values) repeat that
    scenario's first sample, so no delay crosses a boundary. ``seg=None`` is one scenario.

    Returns
    -------
    ndarray (N, n_channels * len(delays)): columns ``[tap0: ch0..chC-1, tap1: ...]``.
    """
    U = np.asarray(U)
    if tuple(delays) == (0,):
        return U
    N = U.shape[0]
    idx = np.arange(N)
    if seg is None:
        start = np.zeros(N, dtype=np.int64)
    else:
        seg = np.asarray(seg)
        if seg.shape != (N,):
            raise DataError(f"seg must have shape ({N},), got {seg.shape}")
        new = np.ones(N, dtype=bool)
        new[1:] = seg[1:] != seg[:-1]
        start = np.maximum.accumulate(np.where(new, idx, 0))
    return np.concatenate([U[np.maximum(idx - d, start)] for d in delays], axis=1)
