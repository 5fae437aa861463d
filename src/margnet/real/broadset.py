"""BROAD trials as NN data: channels and optical truth at the NN rate, and a dataset file of them.

Per trial (:func:`broad_scenario`): the IMU record goes through
:func:`margnet.dataset.record_channels` (polyphase 7/20 from 2000/7 Hz to 100 Hz, then the
filters at the NN rate and IMUf, exactly the database path after its rate change); the
optical position through :func:`margnet.real.optical.optical_truth` with the same resampler ->
``target`` (true acceleration, ENU), ``pos_m``, ``vel_mps``; ``opt_quat`` -> ``quat_wxyz`` /
``ANGq`` / ``ANGe``; ``valid`` marks samples with a trustworthy truth, ``movement`` the
trial's movement phase.

Dataset file (:func:`build_broad_dataset`): the ``margnet-dataset/1`` format, so
``Dataset.open`` / ``margnet train`` read it unchanged. Each trial is cut at its samples with
an invalid truth (position or attitude) into contiguous segments (scenarios ``<trial>#<k>``,
shorter than ``min_segment_s`` dropped), so no masked sample is ever a training target; the
filters and IMUf ran over the whole trial before the cut. Splits are by trial (leave-trials-
out): every segment of a trial is in the same split, given explicitly (``test_trials``,
``validation_trials``) or drawn by :func:`margnet.dataset.assign_splits` over whole trials.
Root attributes as a simulated dataset, with ``decimation = 0`` (the rate change is not an
integer decimation; ``resample`` describes it), ``source_db`` the data folder,
``source_db_sha256`` a hash over the trial files, ``broad_config`` the full config and
``trial_splits`` the trial lists.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from margnet.core.config import to_dict
from margnet.core.errors import ConfigError, DataError
from margnet.core.frames import quat_to_euler
from margnet.core.provenance import code_version
from margnet.dataset import FORMAT, SPLITS, DatasetConfig, assign_splits, file_sha256
from margnet.dataset.splits import write_splits
from margnet.features import channels as ch
from margnet.features.compute import align_heading, record_channels, resampler
from margnet.io.broad import BroadTrial, list_broad_trials, read_broad
from margnet.io.h5 import h5_create, put, put_json_attr
from margnet.real.optical import OpticalConfig, optical_truth

_EXTRA_UNITS = {"t_s": "s", "target": "m/s2", "pos_m": "m", "vel_mps": "m/s", "quat_wxyz": "1", "movement": "1"}


@dataclass
class BroadDatasetConfig:
    """A dataset from BROAD trials: NN-rate channels (``dataset``), truth smoothing (``optical``), splits.

    Trials are named by their file stem or its leading number (``"10"``); empty ``trials`` = all
    files of the folder. Empty ``test_trials`` and ``validation_trials`` = a seeded split of
    whole trials with ``dataset.split``'s fractions.
    """

    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    optical: OpticalConfig = field(default_factory=OpticalConfig)
    trials: list[str] = field(default_factory=list)
    test_trials: list[str] = field(default_factory=list)
    validation_trials: list[str] = field(default_factory=list)
    min_segment_s: float = 2.0

    def __post_init__(self):
        if self.min_segment_s < 0:
            raise ValueError("min_segment_s must be >= 0")
        overlap = set(self.test_trials) & set(self.validation_trials)
        if overlap:
            raise ValueError(f"trial {sorted(overlap)[0]!r} is in both test_trials and validation_trials")


def trial_kind(name: str) -> str:
    """Motion group of a BROAD trial from its name: rotation / translation / combined / disturbed."""
    for k in ("rotation", "translation", "combined"):
        if f"_{k}" in name:
            return k
    return "disturbed" if "disturbed" in name else "other"


def resolve_trials(files: list[Path], wanted: list[str], where: str = "trials") -> list[Path]:
    """Files matching ``wanted`` names (stem or leading number), in folder order; ConfigError on unknown ones."""
    if not wanted:
        return list(files)
    out = []
    for w in wanted:
        hit = [f for f in files if f.stem == w or f.stem.split("_", 1)[0] == w]
        if not hit:
            have = ", ".join(f.stem.split("_", 1)[0] for f in files)
            raise ConfigError(f"{where}: no BROAD trial {w!r} (have {have})")
        out += [f for f in hit if f not in out]
    return [f for f in files if f in out]


def broad_scenario(trial: BroadTrial, cfg: BroadDatasetConfig | None = None, tokens=None) -> dict[str, np.ndarray]:
    """Channels (``tokens``; None = all) and truth of one trial at the NN rate.

    Returns
    -------
    dict
        ``t_s`` (s, from 0), channel tokens, ``target`` / ``pos_m`` / ``vel_mps`` (ENU, from
        ``opt_pos``), ``quat_wxyz`` / ``ANGq`` / ``ANGe`` (``opt_quat``), ``valid`` (bool: the
        position truth is trustworthy, finite optical positions over the filters' support),
        ``quat_valid`` (the same for ``opt_quat``), ``movement`` (bool), and ``meta`` (dict).
    """
    cfg = cfg or BroadDatasetConfig()
    dcfg = cfg.dataset
    path = trial.marg.source or trial.name
    toks = None if tokens is None else [t for t in tokens if not t.startswith("ANG")]
    out = record_channels(trial.marg, dcfg, tokens=toks, path=path, where=f"trial {trial.name!r}")
    rs = resampler(trial.rate_hz, dcfg)
    tr = optical_truth(trial.marg.t_s, trial.opt_pos, rs, cfg.optical, quat_wxyz=trial.opt_quat, path=path)
    if tr["t_s"].shape != out["t_s"].shape:
        raise DataError(f"truth has {tr['t_s'].shape[0]} samples, channels {out['t_s'].shape[0]}", path)
    out["target"] = tr["acc_mps2"]
    out["pos_m"] = tr["pos_m"]
    out["vel_mps"] = tr["vel_mps"]
    out["quat_wxyz"] = tr["quat_wxyz"]
    out["ANGq"] = tr["quat_wxyz"]
    out["ANGe"] = quat_to_euler(tr["quat_wxyz"])
    out["valid"] = tr["valid"]
    out["quat_valid"] = tr["quat_valid"]
    out["movement"] = rs.sample(trial.movement.astype(np.float64)) > 0.5
    ok = tr["valid"] & tr["quat_valid"]
    if ok.any():  # 6-axis channels: the optical heading where the truth is first valid (the initial state)
        k0 = int(np.argmax(ok))
        align_heading(out, float(out["ANGe"][k0, 2]), k0)
    out["meta"] = {**tr["meta"], "resample": rs.describe(), "trial": trial.name, "kind": trial_kind(trial.name)}
    return out


def segments(valid: np.ndarray, min_len: int) -> list[tuple[int, int]]:
    """``[start, stop)`` runs of True in ``valid`` with at least ``min_len`` samples."""
    v = np.concatenate([[False], np.asarray(valid, dtype=bool), [False]])
    d = np.diff(v.astype(np.int8))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True) if b - a >= max(1, min_len)]


def _trial_splits(names: list[str], lengths: list[int], files: list[Path], cfg: BroadDatasetConfig,
                  seed: int) -> dict[str, list[str]]:
    if cfg.test_trials or cfg.validation_trials:
        test = [f.stem for f in resolve_trials(files, cfg.test_trials, "test_trials")] if cfg.test_trials else []
        val = ([f.stem for f in resolve_trials(files, cfg.validation_trials, "validation_trials")]
               if cfg.validation_trials else [])
        bad = [n for n in test + val if n not in names]
        if bad:
            raise ConfigError(f"trial {bad[0]!r} is held out but not among the dataset's trials")
        train = [n for n in names if n not in test and n not in val]
        out = {"train": train, "validation": val, "test": test}
        for s in ("train", "validation", "test"):
            if not out[s]:
                raise ConfigError(f"the {s} split holds no trial (name test_trials and validation_trials, "
                                  f"leaving trials to train on)")
        return out
    return assign_splits(names, lengths, cfg.dataset.split, seed)


def build_broad_dataset(data_dir: str | Path, out_path: str | Path, cfg: BroadDatasetConfig | None = None,
                        seed: int = 0, on_trial: Callable[[int, int, str], None] | None = None) -> dict[str, Any]:
    """Write a ``margnet-dataset/1`` file from the BROAD trials in ``data_dir``; returns a summary.

    Same inputs + seed give the same bytes. Raises DataError / ConfigError (one line, naming
    the file) on unreadable trials, unknown trial names or empty splits.
    """
    cfg = cfg or BroadDatasetConfig()
    t0 = time.perf_counter()
    files = resolve_trials(list_broad_trials(data_dir), cfg.trials)
    if len(files) < 3 and not (cfg.test_trials or cfg.validation_trials):
        raise ConfigError(f"need at least 3 trials for train/validation/test splits, got {len(files)}")
    h = hashlib.sha256()
    seg_names: dict[str, list[str]] = {}
    names, lengths, info = [], [], {}
    rate = raw = desc = None
    # scenarios are written as they come (memory: one trial); splits need every length, so they go last
    with h5_create(out_path) as fh:
        root = fh.create_group("scenarios")
        for i, f in enumerate(files):
            trial = read_broad(f)
            sc = broad_scenario(trial, cfg)
            rate, raw, desc = sc["meta"]["rate_hz"], trial.rate_hz, sc["meta"]["resample"]
            h.update(f.name.encode() + b"\0" + file_sha256(f).encode())
            # a training sample needs every truth channel: position and attitude (ANGq)
            segs = segments(sc["valid"] & sc["quat_valid"], int(np.ceil(cfg.min_segment_s * rate)))
            if not segs:
                raise DataError(f"no valid truth segment of {cfg.min_segment_s:g} s or more", f)
            seg_names[trial.name] = []
            for k, (a, b) in enumerate(segs):
                sname = f"{trial.name}#{k}"
                g = root.create_group(sname)
                g.attrs["kind"] = trial_kind(trial.name)
                g.attrs["trial"] = trial.name
                g.attrs["n"] = int(b - a)
                for key in sorted(sc):
                    if key in ("meta", "valid", "quat_valid"):
                        continue
                    v = sc[key][a:b]
                    put(g, key, v.astype(np.float64) if key == "movement" else v,
                        unit=ch.UNITS.get(key, _EXTRA_UNITS.get(key)))
                seg_names[trial.name].append(sname)
            names.append(trial.name)
            lengths.append(sum(b - a for a, b in segs))
            info[trial.name] = {"segments": len(segs), "samples": lengths[-1],
                                "samples_total": int(sc["t_s"].shape[0]), "kind": sc["meta"]["kind"],
                                "filled_raw_samples": sc["meta"]["filled_raw_samples"]}
            if on_trial is not None:
                on_trial(i + 1, len(files), trial.name)
        tsplits = _trial_splits(names, lengths, files, cfg, seed)
        fh.attrs["format"] = FORMAT
        put_json_attr(fh, "config", to_dict(cfg.dataset))
        put_json_attr(fh, "broad_config", to_dict(cfg))
        fh.attrs["seed"] = int(seed)
        fh.attrs["code_version"] = code_version()
        fh.attrs["source_db"] = str(data_dir)
        fh.attrs["source_db_sha256"] = h.hexdigest()
        fh.attrs["rate_hz"] = float(rate)
        fh.attrs["decimation"] = 0
        fh.attrs["raw_rate_hz"] = float(raw)
        fh.attrs["group_delay_s"] = 0.0
        put_json_attr(fh, "resample", desc)
        put_json_attr(fh, "columns", ch.columns_attr(f + x for f in cfg.dataset.filters for x in "eqa"))
        put_json_attr(fh, "trial_splits", tsplits)
        samples = {s: int(sum(info[t]["samples"] for t in tsplits[s])) for s in SPLITS}
        write_splits(fh, {s: [sn for tn in tsplits[s] for sn in seg_names[tn]] for s in SPLITS}, samples)
    total = sum(samples.values())
    return {"out": str(out_path), "source": str(data_dir), "rate_hz": rate, "resample": desc,
            "trials": {s: tsplits[s] for s in SPLITS}, "samples": samples,
            "fractions": {s: samples[s] / total for s in SPLITS}, "per_trial": info,
            "wall_s": time.perf_counter() - t0}
