"""C99 export of the onboard chain: raw MARG samples in, true acceleration out.

``int margnet_step(margnet_state *s, const float gyr[3], const float acc[3], const float mag[3],
float acc_world_out[3])`` runs at the raw sensor rate (rad/s, m/s^2, uT, body FLU) and does
what the dataset build (:func:`margnet.dataset.process_scenario`) does, one sample at a time:

1. non-finite components held at their last finite value (``MARGNET_HELD`` in the return value);
2. anti-aliased decimation by ``D`` (block mean or causal Butterworth, as the dataset);
3. at the NN rate, GRD and/or EKF as the channels need (float32 transcriptions of
   :mod:`margnet.filters`), Euler / quaternion / external-acceleration channels, the IMUf
   ring buffers, the FTDNN delay line and ``margnet_forward``; returns ``MARGNET_NEW``.

All state is in ``margnet_state`` (``int32_t`` / ``float`` members only: its size is the sum
of its fields on every ABI, :attr:`CChain.state_bytes`); no allocation, no global variable.
Files: ``margnet_filters.h/.c`` (model-independent, ``templates/`` as they are) and
``margnet_chain.h/.c`` (rendered from ``templates/margnet_chain.*`` and the ``chain_*.c``
fragments). :mod:`margnet.export.verify` runs the C chain against Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from margnet.core.config import from_dict, load_config
from margnet.core.errors import ConfigError
from margnet.core.provenance import code_version
from margnet.dataset import Dataset, DatasetConfig
from margnet.export.c_model import CModel
from margnet.export.csource import ExportError, c_array, flit, render, render_lines, template
from margnet.features import channels as ch
from margnet.features.imuf import antialias_sos
from margnet.nn.estimator import Estimator

FILTERS_H = "margnet_filters.h"
FILTERS_C = "margnet_filters.c"
CHAIN_H = "margnet_chain.h"
CHAIN_C = "margnet_chain.c"

#: Channel tokens the onboard chain computes. VQF is a C++ library (not ported); ANG is
#: ground truth, which no onboard chain has.
SUPPORTED = ("Acc", "Gyr", "Mag", "GRDe", "GRDq", "GRDa", "EKFe", "EKFq", "EKFa", "IMUf")
#: Relative tolerance of the whole chain (max |c - py| / max |py|), float32 vs float64.
CHAIN_RTOL = 1e-4


def filters_files() -> dict[str, str]:
    """``margnet_filters.h`` / ``.c`` (GRD, EKF, quaternion helpers): the same for every model."""
    return {FILTERS_H: template(FILTERS_H), FILTERS_C: template(FILTERS_C)}


# --- settings --------------------------------------------------------------------------------


@dataclass
class ChainSettings:
    """What the chain needs to know about how the model's dataset was built.

    ``dataset`` is the :class:`margnet.dataset.DatasetConfig` (decimation, anti-alias filter,
    IMUf window, filter settings); ``raw_rate_hz`` the sensor rate; ``source`` says where
    they came from (a dataset file, a config file, or the defaults).
    """

    dataset: object
    raw_rate_hz: float
    source: str

    @property
    def factor(self) -> int:
        return int(self.dataset.factor(self.raw_rate_hz))

    @property
    def rate_hz(self) -> float:
        return self.raw_rate_hz / self.factor


def settings_for(est: Estimator, dataset: str | Path | None = None, config: str | Path | None = None,
                 raw_rate_hz: float | None = None) -> ChainSettings:
    """Chain settings for ``est``: from ``config`` (a DatasetConfig TOML/JSON), else the dataset file
    ``dataset``, else the dataset recorded in the model file (when it is readable), else the defaults.
    """
    if config is not None:
        cfg = load_config(DatasetConfig, config)
        return ChainSettings(cfg, float(raw_rate_hz or 1000.0), f"config {config}")
    path = dataset
    if path is None:
        rec = est.meta.get("dataset") or {}
        cand = rec.get("path") if isinstance(rec, dict) else None
        if cand and Path(cand).is_file():
            path = cand
    if path is not None:
        ds = Dataset.open(path)
        try:
            cfg = from_dict(DatasetConfig, ds.config, "dataset config")
        except ConfigError as e:
            raise ConfigError(f"dataset config does not load: {e}", path) from None
        raw = float(raw_rate_hz or ds.attrs.get("raw_rate_hz", ds.rate_hz * ds.decimation))
        return ChainSettings(cfg, raw, f"dataset {path}")
    return ChainSettings(DatasetConfig(), float(raw_rate_hz or 1000.0), "defaults (no dataset or config given)")


def needs(spec: str) -> dict[str, bool]:
    """Which parts of the chain a channel spec needs (``grd``, ``ekf``, ``imuf``).

    Raises
    ------
    ExportError
        For tokens the onboard chain cannot compute (VQF*, ANG*).
    """
    tokens = ch.parse(spec)
    bad = [t for t in tokens if t not in SUPPORTED]
    if bad:
        why = "is ground truth, not available onboard" if bad[0].startswith("ANG") else \
            "has no C implementation (VQF is a C++ library)"
        raise ExportError(f"channel {bad[0]} of spec {spec!r} {why}; the onboard chain supports "
                          f"{' '.join(SUPPORTED)} (export with --no-chain for the network alone)")
    return {"grd": any(t.startswith("GRD") for t in tokens), "ekf": any(t.startswith("EKF") for t in tokens),
            "imuf": "IMUf" in tokens}


# --- generated chain -------------------------------------------------------------------------


@dataclass
class CChain:
    """Generated chain sources and figures (``files``: name -> text)."""

    files: dict[str, str]
    state_fields: list[tuple[str, str, int]]  # (type, name, number of 4-byte words)
    settings: ChainSettings
    uses: dict[str, bool]

    @property
    def state_bytes(self) -> int:
        """``sizeof(margnet_state)``: every member is 4 bytes wide, so no padding exists."""
        return 4 * sum(n for _, _, n in self.state_fields)


def _gather(spec: str) -> list[str]:
    """C statements filling ``x[]`` (the model's raw channels at the NN rate) in column order."""
    src = {"Acc": "acc_d", "Gyr": "gyr_d", "Mag": "mag_d", "GRDe": "e_grd", "GRDq": "q_grd", "GRDa": "a_grd",
           "EKFe": "e_ekf", "EKFq": "q_ekf", "EKFa": "a_ekf", "IMUf": "imuf"}
    out, col = [], 0
    for tok, keep in ch.selection(spec):
        for k in keep:
            out.append(f"    x[{col}] = {src[tok]}[{k}];  /* {ch.TOKENS[tok][k]} */")
            col += 1
    return out


#: the names the shared decimation templates (templates/decimate_*.c) take in the paper chain
DECIMATE_NAMES = {"n_raw": "9", "decimation": "MARGNET_DECIMATION"}


def filter_constants(fc, rate: float, filters) -> list[list[str]]:
    """The GRD / EKF settings structs of a generated chain, one block of C lines per filter in ``filters``.

    ``fc`` is a :class:`~margnet.filters.FilterConfig`, ``rate`` the rate the filters run at (Hz).
    """
    blocks: list[list[str]] = []
    if "grd" in filters:
        g = fc.grd
        blocks.append(["/* GRD settings (filter_config.grd) */",
                       f"static const margnet_grd_cfg grd_cfg = {{{flit(g.beta)}, {flit(g.field_k)}, "
                       f"{flit(1.0 / rate)}}};"])
    if "ekf" in filters:
        e = fc.ekf
        if e.mag_ref is not None:
            mr = np.asarray(e.mag_ref, dtype=float)
            mr = mr / np.linalg.norm(mr)
            ref = f"1, {{{', '.join(flit(v) for v in mr)}}}"
        else:
            ref = "0, {0.0f, 0.0f, 0.0f}"
        blocks.append(["/* EKF settings (filter_config.ekf): dt, sigma_g^2, sigma_b^2, sigma_a^2, sigma_m^2, P0 */",
                       "static const margnet_ekf_cfg ekf_cfg = {"
                       f"{flit(1.0 / rate)}, {flit(e.gyro_noise ** 2)}, {flit(e.bias_noise ** 2)}, "
                       f"{flit(e.acc_noise ** 2)}, {flit(e.mag_noise ** 2)}, {flit(e.init_quat_std ** 2)}, "
                       f"{flit(e.init_bias_std ** 2)}, {ref}}};"])
    return blocks


def chain_code(est: Estimator, model: CModel, settings: ChainSettings) -> CChain:
    """Generate ``margnet_filters.[ch]`` and ``margnet_chain.[ch]`` for ``est`` (see the module docstring)."""
    if not est.spec:
        raise ExportError("model file has no channel spec: the chain cannot know its inputs (use --no-chain)")
    spec = est.spec
    if est.columns is not None and list(est.columns) != ch.columns(spec):
        raise ExportError(f"model columns {est.columns} do not match its spec {spec!r}")
    use = needs(spec)
    cfg = settings.dataset
    D = settings.factor
    rate = settings.rate_hz
    method = "none" if D == 1 else cfg.antialias  # decimate() copies the signal for D = 1
    W = int(cfg.imuf_window)
    fc = cfg.filter_config
    delays = tuple(int(d) for d in est.arch.delays)
    n_hist = max(delays) + 1
    n_ch = model.n_ch

    fields: list[tuple[str, str, int]] = [("int32_t", "count", 1), ("float", "hold[9]", 9)]
    if method == "block":
        fields.append(("float", "sum[9]", 9))
    elif method == "butter":
        sos = antialias_sos(D, cfg.butter_order, cfg.butter_cutoff)
        ns = sos.shape[0]
        fields += [("int32_t", "started", 1), ("float", "x0[9]", 9), ("float", f"z[9][{ns}][2]", 9 * ns * 2)]
    if use["grd"]:
        fields.append(("margnet_grd", "grd", 5))
    if use["ekf"]:
        fields.append(("margnet_ekf", "ekf", 2 + 7 + 49 + 3))
    if use["imuf"]:
        fields += [("int32_t", "imuf_started", 1), ("int32_t", "imuf_k", 1), ("float", f"imuf_s[{W}]", W),
                   ("float", f"imuf_d[{W}]", W), ("float", "imuf_prev[3]", 3)]
    if n_hist > 1:
        fields += [("int32_t", "hist_n", 1), ("float", f"hist[{n_hist}][MARGNET_N_CH]", n_hist * n_ch)]
    fields.append(("float", "in[MARGNET_N_IN]", model.n_in))

    ver = code_version()
    h = render(CHAIN_H, version=ver, spec=spec, source=settings.source, raw_rate=f"{settings.raw_rate_hz:g}",
               method=method, decimation=D, nn_rate=f"{rate:g}",
               filters=", ".join(k.upper() for k in ("grd", "ekf") if use[k]) or "none",
               imuf_note=f" IMUf window {W}." if use["imuf"] else "",
               raw_rate_literal=flit(settings.raw_rate_hz), nn_rate_literal=flit(rate),
               fields=[f"    {t} {n};" for t, n, _ in fields])

    # constants of margnet_chain.c, each block followed by an empty line
    consts: list[str] = []
    for block in filter_constants(fc, rate, [k for k in ("grd", "ekf") if use[k]]):
        consts += [*block, ""]
    if method == "butter":
        consts += [f"/* anti-alias Butterworth (order {cfg.butter_order}, -3 dB at {cfg.butter_cutoff:g} of the "
                   "output Nyquist): second-order sections [b0 b1 b2 a0 a1 a2], scipy.signal */",
                   c_array("aa_sos", sos).rstrip("\n"), ""]
    if n_hist > 1:
        consts += [c_array("tap_delay", np.asarray(delays), "int").rstrip("\n"), ""]

    init = ["    s->started = 0;"] if method == "butter" else []
    if use["grd"]:
        init.append("    margnet_grd_reset(&s->grd);")
    if use["ekf"]:
        init.append("    margnet_ekf_reset(&s->ekf, &ekf_cfg);")
    if use["imuf"]:
        init += ["    s->imuf_started = 0;", "    s->imuf_k = 0;"]
    if n_hist > 1:
        init.append("    s->hist_n = 0;")

    local_vars, filters = [], []
    for f in ("grd", "ekf"):
        if use[f]:
            local_vars.append(f"    float q_{f}[4], e_{f}[3], a_{f}[3];")
            update = f"margnet_{f}_update(&s->{f}, &{f}_cfg, gyr_d, acc_d, mag_d, q_{f});"
            filters += [f"    {update}", f"    margnet_quat_to_euler(q_{f}, e_{f});",
                        f"    margnet_external_acc(q_{f}, acc_d, a_{f});"]
    if use["imuf"]:
        local_vars.append("    float imuf[4];")
        filters.append("    imuf_update(s, acc_d, gyr_d, imuf);")
    if method == "block":
        decimation = render_lines("decimate_block.c", **DECIMATE_NAMES)
    elif method == "butter":
        decimation = render_lines("decimate_butter.c", sections=ns, **DECIMATE_NAMES)
    else:
        decimation = render_lines("decimate_none.c", n_raw=DECIMATE_NAMES["n_raw"])
    if n_hist > 1:
        network_input = render_lines("chain_delay_line.c", last_tap=n_hist - 1)
    else:
        network_input = ["    for (int k = 0; k < MARGNET_N_CH; ++k) {", "        s->in[k] = x[k];", "    }"]
    c = render(CHAIN_C, version=ver, settings=consts,
               init_per_axis=["        s->sum[k] = 0.0f;"] if method == "block" else [], init=init,
               imuf=render_lines("chain_imuf.c", window=W) + [""] if use["imuf"] else [],
               locals=local_vars, decimation=decimation, filters=filters, gather=_gather(spec),
               network_input=network_input)
    files = {**filters_files(), CHAIN_H: h, CHAIN_C: c}
    return CChain(files=files, state_fields=fields, settings=settings, uses=use)
