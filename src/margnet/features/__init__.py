"""Features stage: network input channels at the NN rate (paper section 2.8, Tables 3-5).

Modules
-------
:mod:`margnet.features.imuf`
    IMUf signal features (Table 5) and anti-aliased integer decimation, batch and
    streaming (:func:`imuf`, :class:`ImufStream`, :func:`decimate`, :class:`Decimator`).
:mod:`margnet.features.channels`
    Channel grammar: specs such as ``AccGyrMagGRDeIMUf-MX`` -> tokens and columns.
:mod:`margnet.features.compute`
    The channels of a record at the NN rate (rate change, filters, IMUf, truth):
    :func:`record_channels`, :func:`process_scenario`, :class:`Resampler`, :class:`ChannelConfig`.

The names of the three modules are re-exported below, except the IMUf function itself,
:func:`margnet.features.imuf.imuf`: binding it here would hide the submodule of that name.
The dataset stage (:mod:`margnet.dataset`) stores these channels in a file; real logs and
the exported chain compute them directly.
"""

from __future__ import annotations

from margnet.features import channels, compute, imuf
from margnet.features.channels import ChannelError
from margnet.features.compute import (
    ChannelConfig,
    Resampler,
    needed_filters,
    process_scenario,
    record_channels,
    resampler,
)
from margnet.features.imuf import (
    IMUF_COLUMNS,
    IMUF_WINDOW,
    METHODS,
    Decimator,
    ImufStream,
    antialias_sos,
    block_end_indices,
    decimate,
    decimation_factor,
    group_delay_s,
)

__all__ = [
    "IMUF_COLUMNS", "IMUF_WINDOW", "METHODS", "ChannelConfig", "ChannelError", "Decimator", "ImufStream",
    "Resampler", "antialias_sos", "block_end_indices", "channels", "compute", "decimate", "decimation_factor",
    "group_delay_s", "imuf", "needed_filters", "process_scenario", "record_channels", "resampler",
]
