"""Model files: one ``.safetensors`` file, float64 tensors plus a ``"margnet"`` JSON entry.

Tensors (float64, row-major, names as MATLAB's with C-identifier spelling):

==============  ===========  ======================================================
name            shape        meaning
==============  ===========  ======================================================
``IW{m}``       (S_m, n)     input weight of layer m (cascade: every layer; FTDNN: 1)
``LW{m}_{l}``   (S_m, S_l)   weight from layer l's output to layer m
``b{m}``        (S_m,)       bias of layer m
==============  ===========  ======================================================

Layers ``1..L`` are logsig (``1 / (1 + exp(-z))``), layer ``L + 1`` is linear and gives
the three outputs. ``n = len(keep) * len(delays)``: the kept (non-constant) input
channels, times the taps of the delay line in delay-major order
(``[u(t), u(t-1), ...]`` each with all kept channels). With the scaling entries
``s = metadata["scaling"]``, a sample ``x`` (raw channels, ``metadata["columns"]``)
is evaluated as::

    u   = (s.input.ymax - s.input.ymin) * (x[keep] - s.input.xmin) / (s.input.xmax - s.input.xmin) + s.input.ymin
    a1  = logsig(IW1 @ u + b1)
    a2  = logsig(IW2 @ u + LW2_1 @ a1 + b2)                       # CFNN2 only
    y   = IW3 @ u + LW3_1 @ a1 + LW3_2 @ a2 + b3                  # CFNN2 output layer
    out = (y - s.output.ymin) * (s.output.xmax - s.output.xmin) / (s.output.ymax - s.output.ymin) + s.output.xmin

``out`` is the external acceleration (m/s^2, world ENU X, Y, Z). The metadata also holds
``arch`` (name, hidden sizes, delays, cascade), ``n_in`` (raw channels), ``spec``,
``columns``, ``tensors`` (name -> shape), ``parameters``, ``flops_per_sample``,
``training`` (trainer, config, seed, epochs, stop reason), ``dataset`` (path, sha256),
``metrics`` (r per split) and ``code_version``. There is no pickle anywhere; loading
checks the metadata against the tensors and rejects any mismatch with one line.

The default estimator (:mod:`margnet.nn.hybrid`) writes the same container (same ``format``)
with its own tensors and an ``estimator`` entry (``kind = "hybrid"``) in the metadata;
:func:`read_model_file` reads either kind, :func:`model_kind` tells them apart.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from margnet.core.errors import ConfigError, ModelFileError
from margnet.core.provenance import atomic_path
from margnet.nn.models import Architecture, Network, architecture, tensor_shapes
from margnet.nn.scaling import MinMax

FORMAT = "margnet-model/1"
META_KEY = "margnet"


def write_model_file(path: str | Path, tensors: dict[str, np.ndarray], meta: dict) -> Path:
    """Write float64 ``tensors`` and ``meta`` (JSON-ready; ``format`` and ``tensors`` shapes are added) atomically.

    The same tensors and metadata give the same bytes (sorted JSON, no timestamps).
    """
    from safetensors.numpy import save_file

    meta = dict(meta)
    meta["format"] = FORMAT
    meta["tensors"] = {k: list(np.shape(v)) for k, v in tensors.items()}
    arrays = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in tensors.items()}
    text = json.dumps(meta, sort_keys=True, separators=(",", ":"), allow_nan=False)
    with atomic_path(path) as tmp:
        save_file(arrays, str(tmp), metadata={META_KEY: text})
    return Path(path)


def save_model(path: str | Path, net: Network, meta: dict) -> Path:
    """Write ``net`` and ``meta`` (JSON-ready, ``format`` is added) to ``path`` atomically.

    The same weights and metadata give the same bytes (sorted JSON, no timestamps).
    """
    return write_model_file(path, net.params, meta)


def read_model_file(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """Tensors and ``"margnet"`` metadata of a model file, format checked (any kind of model).

    Raises
    ------
    ModelFileError
        Missing file, not safetensors, missing / invalid metadata or format.
    """
    from safetensors import safe_open

    p = Path(path)
    if not p.is_file():
        raise ModelFileError("model file not found", p)
    try:
        with safe_open(str(p), framework="numpy") as f:
            header = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - safe_open has no __iter__
    except Exception as e:  # safetensors raises its own error types (and OSError / ValueError)
        raise ModelFileError(f"not a readable safetensors model file ({str(e).splitlines()[0][:120]})", p) from None
    if META_KEY not in header:
        raise ModelFileError(f"no {META_KEY!r} metadata entry (not written by margnet?)", p)
    try:
        meta = json.loads(header[META_KEY])
    except json.JSONDecodeError as e:
        raise ModelFileError(f"{META_KEY!r} metadata is not valid JSON ({e.msg})", p) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise ModelFileError(f"unsupported model format {got!r} (expected {FORMAT!r})", p)
    return tensors, meta


def model_kind(meta: dict) -> str:
    """``"hybrid"`` for the default estimator's files, ``"network"`` for the paper's networks."""
    e = meta.get("estimator")
    return str(e.get("kind")) if isinstance(e, dict) else "network"


def load_model(path: str | Path) -> tuple[Network, MinMax, MinMax, dict]:
    """Read and validate a network's model file; returns ``(net, input scaling, output scaling, meta)``.

    Raises
    ------
    ModelFileError
        Missing file, not safetensors, missing / invalid metadata, or tensors whose names,
        shapes, dtypes or values disagree with the metadata.
    """
    tensors, meta = read_model_file(path)
    return network_from_file(tensors, meta, path)


def network_from_file(tensors: dict[str, np.ndarray], meta: dict, path=None) -> tuple[Network, MinMax, MinMax, dict]:
    """:func:`load_model` on tensors and metadata already read by :func:`read_model_file`."""
    p = None if path is None else Path(path)
    try:
        arch = _arch_from_meta(meta["arch"])
        n_in, n_out = int(meta["n_in"]), int(meta["n_out"])
        s_in = MinMax.from_dict(meta["scaling"]["input"], "scaling.input")
        s_out = MinMax.from_dict(meta["scaling"]["output"], "scaling.output")
    except ModelFileError as e:
        raise ModelFileError(str(e), p) from None
    except (KeyError, TypeError, ValueError, ConfigError) as e:
        raise ModelFileError(f"metadata lacks or garbles an entry ({type(e).__name__}: {e})", p) from None
    if s_in.n != n_in:
        raise ModelFileError(f"input scaling covers {s_in.n} channels but n_in is {n_in}", p)
    if s_out.n != n_out or s_out.n_kept != n_out:
        raise ModelFileError(f"output scaling must cover all {n_out} outputs", p)
    cols = meta.get("columns")
    if cols is not None and len(cols) != n_in:
        raise ModelFileError(f"metadata lists {len(cols)} columns but n_in is {n_in}", p)
    expected = tensor_shapes(arch, s_in.n_kept * len(arch.delays), n_out)
    if set(tensors) != set(expected):
        extra = sorted(set(tensors) - set(expected))
        missing = sorted(set(expected) - set(tensors))
        raise ModelFileError(f"tensors do not match the architecture (missing {missing}, unexpected {extra})", p)
    declared = {k: tuple(v) for k, v in meta.get("tensors", {}).items()}
    for k, shape in expected.items():
        t = tensors[k]
        if tuple(t.shape) != shape or declared.get(k) != shape:
            raise ModelFileError(f"tensor {k} has shape {tuple(t.shape)} (metadata {declared.get(k)}), "
                                 f"the architecture needs {shape}", p)
        if t.dtype != np.float64:
            raise ModelFileError(f"tensor {k} is {t.dtype}, expected float64", p)
        if not np.all(np.isfinite(t)):
            raise ModelFileError(f"tensor {k} holds non-finite values", p)
    net = Network(arch, s_in.n_kept * len(arch.delays), n_out, {k: tensors[k] for k in expected})
    if "parameters" in meta and int(meta["parameters"]) != net.n_params:
        raise ModelFileError(f"metadata says {meta['parameters']} parameters, tensors hold {net.n_params}", p)
    return net, s_in, s_out, meta


def _arch_from_meta(d: dict) -> Architecture:
    """Rebuild the architecture and check the stored details against the named one."""
    hidden = [int(h) for h in d["hidden"]]
    arch = architecture(d["name"], hidden[0])
    stored = Architecture(str(d["name"]), tuple(hidden), tuple(int(x) for x in d["delays"]), bool(d["cascade"]))
    if stored != arch:
        raise ModelFileError(f"architecture entry {d} is not a valid {d['name']}")
    return arch


def arch_to_meta(arch: Architecture) -> dict:
    """JSON-ready description of an architecture (inverse of the loader's check)."""
    return {"name": arch.name, "hidden": list(arch.hidden), "delays": list(arch.delays), "cascade": arch.cascade,
            "hidden_activation": "logsig", "output_activation": "purelin"}
