"""margnet: MARG-only pose estimation with shallow cascade-forward neural networks.

Pipeline stages, in the order data flows::

    io -> maneuvers / rough -> sim -> filters -> features / dataset -> nn -> evaluate -> cli

Conventions (one place: :mod:`margnet.core.frames`): world frame ENU (x east, y north,
z up), body frame FLU (x forward, y left, z up), quaternions scalar-first
``[w, x, y, z]`` rotating body vectors into the world frame.
"""

from __future__ import annotations

__version__ = "0.1.0"
