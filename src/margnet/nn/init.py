"""Weight initialisation: Nguyen-Widrow as MATLAB's ``initnw`` (the default) and Glorot.

``initnw`` treats all sources of a layer (network input and the outputs of the layers
feeding it) as one input vector with known ranges: the processed input range (min/max of
the processed training inputs, [-1, 1] after mapminmax) and the logsig output range
[0, 1]. For a layer with a finite active input range (logsig: [-4, 4]) it applies
``calcnw``:

1. ``w = 0.7 * S^(1/R) * normr(rands(S, R))`` (rows of unit length, uniform directions),
2. ``b = 0.7 * S^(1/R) * linspace(-1, 1, S) * sign(w[:, 0])`` (S > 1; else 0),
3. map net inputs from [-1, 1] to the active range: ``w *= 4``, ``b *= 4``,
4. map source ranges [lo, hi] to [-1, 1]: ``b += w @ (1 - hi * x)``, ``w *= x`` with
   ``x = 2 / (hi - lo)``;

constant sources get zero weights. The linear output layer has an infinite active range,
for which ``initnw`` falls back to ``rands``: weights and biases uniform in [-1, 1].
"""

from __future__ import annotations

import numpy as np

from margnet.core.errors import ConfigError
from margnet.nn.models import Network, layer_sources

INITS = ("nguyen-widrow", "glorot")
#: Active input range of logsig used by MATLAB (``logsig('active')``).
LOGSIG_ACTIVE = (-4.0, 4.0)
#: Output range of logsig (``logsig('output')``).
LOGSIG_OUTPUT = (0.0, 1.0)


def _rands(rng: np.random.Generator, *shape: int) -> np.ndarray:
    """Uniform in [-1, 1] (MATLAB ``rands``)."""
    return rng.uniform(-1.0, 1.0, size=shape)


def calcnw(pr: np.ndarray, s: int, active: tuple[float, float], rng: np.random.Generator):
    """Nguyen-Widrow weights (s, R) and biases (s,) for sources with ranges ``pr`` (R, 2)."""
    pr = np.asarray(pr, dtype=np.float64)
    R = pr.shape[0]
    if R == 0 or s == 0:
        return np.zeros((s, R)), np.zeros(s)
    ind = np.flatnonzero(pr[:, 0] != pr[:, 1])
    r = ind.size
    if r == 0:
        return np.zeros((s, R)), np.zeros(s)
    pr = pr[ind]
    w_mag = 0.7 * s ** (1.0 / r)
    d = _rands(rng, s, r)
    w = w_mag * d / np.linalg.norm(d, axis=1, keepdims=True)
    b = np.zeros(s) if s == 1 else w_mag * np.linspace(-1.0, 1.0, s) * np.sign(w[:, 0])
    x, y = 0.5 * (active[1] - active[0]), 0.5 * (active[1] + active[0])
    w, b = x * w, x * b + y
    x = 2.0 / (pr[:, 1] - pr[:, 0])
    y = 1.0 - pr[:, 1] * x
    b = w @ y + b
    w = w * x[None, :]
    full = np.zeros((s, R))
    full[:, ind] = w
    return full, b


def initialize(net: Network, input_range: np.ndarray, seed: int | np.random.Generator,
               method: str = "nguyen-widrow") -> Network:
    """Initialise ``net`` in place and return it.

    Parameters
    ----------
    net : the network (its shapes are used, its values replaced)
    input_range : (n_in, 2) min/max of the processed (and delayed) training inputs
    seed : integer seed or a numpy Generator; the only source of randomness
    method : ``"nguyen-widrow"`` (MATLAB ``initnw``) or ``"glorot"`` (uniform
        ``+-sqrt(6 / (fan_in + fan_out))`` weights, zero biases)
    """
    if method not in INITS:
        raise ConfigError(f"unknown init {method!r} (valid: {', '.join(INITS)})")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    input_range = np.asarray(input_range, dtype=np.float64)
    if input_range.shape != (net.n_in, 2):
        raise ValueError(f"input_range must be ({net.n_in}, 2), got {input_range.shape}")
    sizes = [*net.arch.hidden, net.n_out]
    for m in range(1, net.n_layers + 1):
        has_in, prev = layer_sources(net.arch, m)
        blocks = ([(f"IW{m}", input_range)] if has_in else []) + [
            (f"LW{m}_{l}", np.tile(LOGSIG_OUTPUT, (sizes[l - 1], 1))) for l in prev]
        ranges = np.concatenate([r for _, r in blocks], axis=0)
        s = sizes[m - 1]
        hidden = m < net.n_layers
        if method == "glorot":
            lim = np.sqrt(6.0 / (ranges.shape[0] + s))
            w, b = rng.uniform(-lim, lim, (s, ranges.shape[0])), np.zeros(s)
        elif hidden:
            w, b = calcnw(ranges, s, LOGSIG_ACTIVE, rng)
        else:
            w, b = _rands(rng, s, ranges.shape[0]), _rands(rng, s)
        c = 0
        for name, r in blocks:
            net.params[name] = w[:, c:c + r.shape[0]].copy()
            c += r.shape[0]
        net.params[f"b{m}"] = b
    return net
