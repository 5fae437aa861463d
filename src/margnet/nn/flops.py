"""Floating-point operations per input sample, counted from layer shapes and activations.

Two conventions (both count additions, multiplications, divisions and exponentials as
one FLOP each, as the paper does):

``"paper"`` — reproduces the paper's 5449 FLOPs for CFNN2H34 on 16 inputs (§4):

* 2 per weight (one multiply, one add) and 1 per bias (add);
* 4 per logsig neuron: ``1 / (1 + exp(-n))`` = negate, exp, add, divide;
* 6 per mapminmax'd input channel and 6 per output (reverse mapminmax), i.e. the
  formula ``(ymax - ymin) * (x - xmin) / (xmax - xmin) + ymin`` evaluated as written:
  three subtractions, a multiplication, a division and an addition.

  CFNN2H34: 2 x 2496 + 71 + 4 x 68 + 6 x 16 + 6 x 3 = 4992 + 71 + 272 + 96 + 18 = 5449.
  The paper does not state its convention; this one is the natural reading that gives
  exactly 5449 (a brute-force search over small per-item costs found it and no other
  with 2 FLOPs per weight, 1 per bias and 4 per logsig).

``"lean"`` — what an embedded implementation actually needs: accumulators start at the
bias (2 per weight, 0 per bias), logsig with the negation folded into the weights
(exp, add, divide: 3), mapminmax with precomputed gains (subtract, multiply: 2 each way).

The FTDNN's delay line costs nothing (delayed samples are stored already scaled), so
its mapminmax count is per channel, not per tap.
"""

from __future__ import annotations

from margnet.core.errors import ConfigError
from margnet.nn.models import Architecture, count_parameters

CONVENTIONS = {
    # per weight, per bias, per logsig neuron, per scaled input channel, per scaled output
    "paper": (2, 1, 4, 6, 6),
    "lean": (2, 0, 3, 2, 2),
}


def flops_per_sample(arch: Architecture, n_channels: int, n_out: int = 3, scaling: bool = True,
                     convention: str = "paper") -> int:
    """FLOPs of one forward pass (one sample) of ``arch`` on ``n_channels`` (kept) channels.

    Parameters
    ----------
    arch : the network's architecture (its delays multiply the inputs of ``IW``)
    n_channels : input channels before the delay line (after constant-row removal)
    n_out : outputs
    scaling : whether mapminmax / its reverse run on inputs and outputs
    convention : ``"paper"`` or ``"lean"`` (see the module docstring)
    """
    if convention not in CONVENTIONS:
        raise ConfigError(f"unknown FLOP convention {convention!r} (valid: {', '.join(CONVENTIONS)})")
    c_w, c_b, c_act, c_in, c_out = CONVENTIONS[convention]
    n_in = n_channels * len(arch.delays)
    n_bias = sum(arch.hidden) + n_out
    n_weights = count_parameters(arch, n_in, n_out) - n_bias
    total = c_w * n_weights + c_b * n_bias + c_act * sum(arch.hidden)
    if scaling:
        total += c_in * n_channels + c_out * n_out
    return int(total)
