"""``margnet reproduce``: database -> dataset -> every experiment -> report.md, figures, results.json.

Stages write into one output folder and are resumable: the database and the dataset
are rebuilt only when their config hash changed or their bytes no longer match the
SHA-256 recorded in ``stages.json`` (a damaged file is rebuilt, never read), and the
experiments' tasks are cached under ``cache/`` by content (the dataset's SHA-256, not
its path: a copied or moved folder keeps its cache). An interrupted run started again
with the same arguments continues where it stopped and ends with the same
``results.json`` as a clean run, apart from its ``timings``.

The whole config (sim, dataset, experiment, trainer keys, window horizons against the
dataset rate) is checked when it is made (:func:`make_config`), before any work.

Scales (``PRESETS``; a TOML/JSON ``--config`` file overrides any key):

* ``quick`` -- a 900-s database (the sim's quick preset stretched to 30 scenarios of
  20-40 s: 300 s is too little for a network to generalise), one seed, the fast trainer
  with a budget of 60 epochs / patience 10 (epochs, not seconds: the tables do not
  depend on the machine's load), H in {10, 30, 50} for Fig. 9, divisors {50, 25, 10, 4}
  for Fig. A1, Appendix B for CFNN2H15 only.
* ``paper`` -- the 2500-s database of the paper, 3 seeds, the fast trainer's
  defaults (300 epochs, patience 20), H = 10, 15, ..., 50, all eleven divisors.
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from margnet.core.config import from_dict, to_dict
from margnet.core.errors import ConfigError, DataError
from margnet.core.provenance import atomic_path, config_hash, write_json_atomic
from margnet.dataset import Dataset, DatasetConfig, build_dataset
from margnet.metrics.integration import WindowConfig
from margnet.paper import estimator_rows, figures, report
from margnet.paper import experiments as ex
from margnet.paper.sweep import SweepOptions, content_sha256, session
from margnet.sim.simulate import SimConfig, run_simulation

PRESETS: dict[str, dict[str, Any]] = {
    "quick": {
        # 900 s of maneuvers (30 scenarios of 20-40 s), not the sim's 300-s quick database:
        # with 300 s (15 scenarios, 2 in the test split) a network sees too few headings and
        # flights to generalise (docs/evaluate.md), so the demo would only show split luck.
        "sim": {"total_duration_s": 900.0, "min_scenarios": 30, "duration_range_s": [20.0, 40.0]},
        # a budget of epochs, never seconds: a wall-clock cap made the tables depend on the machine's load
        # (issue 15); 60 epochs / patience 10 keeps the quick run about as long as the old 15-s cap did
        "experiment": {"repeats": 1, "hidden_step": 20, "rate_divisors": [50, 25, 10, 4],
                       "channel_hidden": [15],
                       "trainer_config": {"epochs": 60, "patience": 10}},
    },
    "paper": {
        "experiment": {"repeats": 3, "hidden_step": 5},
    },
}


@dataclass
class ReproduceConfig:
    """A whole reproduction: which database, dataset and experiments.

    Attributes
    ----------
    scale : {"quick", "paper"}
        Preset (sets the sim's scale too).
    seed : int
        Master seed of the database, the dataset split and the first network.
    experiments : list of str
        Subset of ``baselines table4 table6 neurons position rate channels`` (run in that order;
        ``baselines`` is Table 4's filter rows alone, no training).
    sim : dict
        :class:`margnet.sim.simulate.SimConfig` keys (``scale`` is set from ``scale``).
    dataset : dict
        :class:`margnet.dataset.DatasetConfig` keys.
    experiment : ExperimentConfig
        Seeds, trainer and sweep sizes.
    """

    scale: Literal["quick", "paper"] = "quick"
    seed: int = 0
    experiments: list[str] = field(default_factory=lambda: list(ex.EXPERIMENT_NAMES))
    sim: dict[str, Any] = field(default_factory=dict)
    dataset: dict[str, Any] = field(default_factory=dict)
    experiment: ex.ExperimentConfig = field(default_factory=ex.ExperimentConfig)

    def __post_init__(self):
        bad = [e for e in self.experiments if e not in ex.EXPERIMENT_NAMES]
        if bad:
            raise ValueError(f"unknown experiment {bad[0]!r} (valid: {', '.join(ex.EXPERIMENT_NAMES)})")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        # the sim and dataset tables are plain dicts here: check them now, not when the stage runs
        simcfg = self.sim_config()
        try:
            simcfg = simcfg.resolved()  # the scenario plan of the final scale
        except ConfigError as e:
            raise ConfigError(f"sim: {e}") from None
        dcfg = self.dataset_config()
        try:
            rate = simcfg.rate_hz / dcfg.factor(simcfg.rate_hz)
        except ConfigError as e:
            raise ConfigError(f"dataset: {e}") from None
        if "position" in self.experiments:
            check_windows(self.experiment.windows, rate, "experiment.windows", "the dataset's")

    def sim_config(self) -> SimConfig:
        return from_dict(SimConfig, {**self.sim, "scale": self.scale}, "sim")

    def dataset_config(self) -> DatasetConfig:
        return from_dict(DatasetConfig, dict(self.dataset), "dataset")


def check_windows(w: WindowConfig, rate_hz: float, where: str = "windows", what: str = "the") -> None:
    """ConfigError unless every horizon and the curve step of ``w`` are whole numbers of samples at ``rate_hz``."""
    for key, values in (("horizons_s", w.horizons_s), ("curve_step_s", (w.curve_step_s,))):
        for v in values:
            n = v * rate_hz
            if round(n) < 1 or abs(round(n) - n) > 1e-6 * max(1.0, n):
                raise ConfigError(f"{where}.{key}: {v:g} s is not a whole number of samples at {what} rate "
                                  f"{rate_hz:.6g} Hz")


def _merge(base: dict, over: Mapping) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


def make_config(scale: str, overrides: Mapping | None = None, source: str | Path | None = None) -> ReproduceConfig:
    """The preset of ``scale`` with ``overrides`` (a nested dict, e.g. from a TOML file) on top.

    Every key is checked here (ConfigError naming the key, and the file ``source`` the
    overrides came from), so a bad value stops the run before any stage starts.
    """
    if scale not in PRESETS:
        raise ConfigError(f"unknown scale {scale!r} (valid: {', '.join(PRESETS)})")
    data = _merge({"scale": scale, **PRESETS[scale]}, overrides or {})
    try:
        if data.get("scale") != scale:
            raise ConfigError(f"config file sets scale {data.get('scale')!r} but --scale is {scale!r}")
        return from_dict(ReproduceConfig, data, "reproduce")
    except ConfigError as e:
        if source is None or e.path is not None:
            raise
        raise ConfigError(str(e), source) from None


# --- one experiment ------------------------------------------------------------------------


def run_experiment(name: str, dataset: str | Path, ecfg: ex.ExperimentConfig, cache_dir: str | Path,
                   opts: SweepOptions, results: report.Results, paper: Mapping, database: str | Path | None = None):
    """Run one named experiment into ``results`` (``rate`` needs the ``database`` it rebuilds from)."""
    dataset = str(dataset)
    if name == "baselines":
        ex.run_baselines(dataset, paper, results)
    elif name in ("table4", "table6"):
        ex.run_table(name, dataset, paper, ecfg, cache_dir, opts, results)
    elif name == "neurons":
        ex.run_neurons(dataset, ecfg, cache_dir, opts, results)
    elif name == "position":
        ex.run_position(dataset, paper, ecfg, cache_dir, opts, results)
    elif name == "rate":
        if database is None:
            raise ConfigError("experiment 'rate' rebuilds the dataset at each rate: give --database")
        ex.run_rate(str(database), dataset, ecfg, cache_dir, opts, results)
    elif name == "channels":
        ex.run_channels(dataset, ecfg, cache_dir, opts, results)
    elif name == estimator_rows.NAME:
        estimator_rows.run_default(dataset, ecfg.seeds, results)
    else:
        raise ConfigError(f"unknown experiment {name!r} (valid: {', '.join(ex.EXPERIMENT_NAMES)})")


# --- figures and report ------------------------------------------------------------------


def write_figures(results: report.Results, out: str | Path) -> dict[str, str]:
    """PNG figures of whatever ``results.extra`` holds; returns figure name -> file name."""
    out = Path(out)
    made = {}
    x = results.extra
    if "neurons" in x:
        made["fig9"] = figures.fig_neurons({a.upper(): c for a, c in x["neurons"].items()}, out / "fig9_neurons.png",
                                           "Fig. 9: r(A) vs hidden neurons (AccGyrMagGRDeIMUf)").name
    if "position" in x:
        p = x["position"]
        made["fig10"] = figures.fig_error_growth(p["growth"], out / "fig10_error_growth.png",
                                                 "Fig. 10: median position error (validation windows)").name
        for k, tr in enumerate(p["traces"]):
            made[f"fig{11 + k}"] = figures.fig_trajectory(
                tr["t_s"], tr["truth"], tr["estimates"], out / f"fig{11 + k}_trajectory.png",
                f"Fig. {11 + k}: {tr['scenario']} from {tr['start_s']:.1f} s").name
    if "rate" in x:
        made["figA1"] = figures.fig_rate(x["rate"]["rates_hz"], x["rate"]["r"], out / "figA1_rate.png",
                                         "Fig. A1: r vs sampling rate").name
    if "channels" in x:
        made["figA2"] = figures.fig_channel_skip(x["channels"]["channels"], x["channels"]["nets"],
                                                 out / "figA2_channels.png", "Fig. A2: channel skip test").name
    return made


def _ordering_text(results: report.Results, table: str, paper: Mapping) -> str:
    ours = {r["spec"]: r["mean"]["A"] for r in results.tables.get(table, {}).values() if r["group"] == "applicable"}
    pap = {r["spec"]: r["r"]["A"] for r in report.paper_rows(paper, table) if r["group"] == "applicable"}
    try:
        o = report.ordering_agreement(ours, pap)
    except DataError:
        return ""
    return (f"Row ordering of the applicable networks by r(A) vs the paper's: Spearman {o['spearman']:.2f}, "
            f"Kendall {o['kendall']:.2f} over {o['n']} rows; best row ours **{o['best_ours']}**, "
            f"paper **{o['best_paper']}**.\n")


def headline_rows(results: report.Results) -> list[dict]:
    """Best applicable network (the position experiment's) vs EKFa, GRDa and raw Acc (test r)."""
    rows = []
    sel = results.tables.get("selected", {})
    rows += list(sel.values())
    for b in ("EKFa", "GRDa", "VQFa", "Acc"):
        r = results.tables.get("table4", {}).get(f"baseline:{b}")
        if r is not None:
            rows.append(r)
    return rows


def headline_markdown(results: report.Results, paper: Mapping) -> str:
    """The ``make demo`` table: r next to the paper, then the 5-s / 10-s position errors."""
    parts = [report.r_table_markdown(headline_rows(results))]
    t7 = {m: {h: v for h, v in per.items() if h in ("5s", "10s")} for m, per in results.table7.items()}
    t7 = {m: v for m, v in t7.items() if v}
    if t7:
        sel = next(iter(results.tables.get("selected", {}).values()), None)
        names = {sel["model"]: "CFNN2H34"} if sel else {}
        parts.append(report.table7_markdown(t7, paper["table7_position_error_m"], names))
    return "\n".join(parts)


def build_report(results: report.Results, paper: Mapping, figs: Mapping[str, str], header: str) -> str:
    """report.md: every table side by side with the paper, and the figures."""
    secs = []
    t = results.tables

    def img(key: str, alt: str) -> str:
        return f"![{alt}]({figs[key]})\n" if key in figs else ""

    if "selected" in t or "table4" in t:
        secs.append(("Headline", headline_markdown(results, paper)))
    if "table4" in t:
        secs.append(("Table 4: CFNN1H18 on each input combination (test r)",
                     report.r_table_markdown(results.rows_for_markdown("table4")) + "\n"
                     + _ordering_text(results, "table4", paper)))
    if "table6" in t:
        secs.append(("Table 6: CFNN2H15 with IMUf (test r)",
                     report.r_table_markdown(results.rows_for_markdown("table6")) + "\n"
                     + _ordering_text(results, "table6", paper)))
    if "neurons" in t:
        body = report.r_table_markdown(results.rows_for_markdown("neurons"))
        gaps = [(r["label"], r["train_minus_test_A"]) for r in t["neurons"].values() if r["label"].endswith("H50")]
        if gaps:
            body += "\nTrain − test r(A) at H = 50 (paper: ≈ 0.005): " + ", ".join(
                f"{lab} {g:+.4f}" for lab, g in gaps) + ".\n"
        secs.append(("Fig. 9: hidden neurons (test r; train/validation in the figure)", body + "\n"
                     + img("fig9", "Fig. 9")))
    if results.table7:
        sel = next(iter(t.get("selected", {}).values()), None)
        names = {sel["model"]: "CFNN2H34"} if sel else {}
        body = ("Median over validation windows of |position error| after double integration from the true "
                "initial state (m). `truth` integrates the true acceleration: the floor of the integration "
                "scheme and of the dataset's decimation.\n\n"
                + report.table7_markdown(results.table7, paper["table7_position_error_m"], names) + "\n")
        if "selected" in t:
            body += report.r_table_markdown(list(t["selected"].values())) + "\n"
        te = results.extra.get("position", {}).get("trajectory_errors")
        if te:
            body += ("evo-style errors over the same windows (median over windows; APE without alignment, the "
                     "windows start from the true state):\n\n| method | ATE RMSE [m] | RTE mean [m] | RTE Δ [s] |\n"
                     "|---|---:|---:|---:|\n" + "".join(
                         f"| {m} | {v['ate_m']:.2f} | {v['rte_m']:.3f} | {v['rte_delta_s']:g} |\n"
                         for m, v in te.items()) + "\n")
        body += img("fig10", "Fig. 10") + "".join(img(f"fig{k}", f"Fig. {k}") for k in (11, 12, 13))
        secs.append(("Table 7, Figs. 10–13: position by double integration", body))
    if "rate" in t:
        secs.append(("Appendix A: sampling rate", report.r_table_markdown(results.rows_for_markdown("rate"))
                     + "\n" + img("figA1", "Fig. A1")))
    chan = [k for k in t if k.startswith("channels_")]
    if chan:
        body = "".join(f"**{k[len('channels_'):]}**\n\n" + report.r_table_markdown(results.rows_for_markdown(k))
                       + "\n" for k in chan)
        secs.append(("Appendix B: channel skip test", body + img("figA2", "Fig. A2")))
    if estimator_rows.NAME in results.extra:
        secs.append(("The default estimator vs the filters (margnet evaluate rows)",
                     estimator_rows.markdown(results.extra[estimator_rows.NAME])))
    return report.markdown_document("margnet reproduction of Odry et al. (2025)", secs, header)


# --- the whole pipeline --------------------------------------------------------------------


def _read_stamps(path: Path) -> dict:
    try:
        stamps = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except (OSError, ValueError):
        return {}  # damaged: every stage is checked again (and rebuilt)
    return stamps if isinstance(stamps, dict) else {}


def _stage(out: Path, name: str, cfg: dict, target: Path, build: Callable[[], Any], say) -> tuple[Path, float]:
    """Run ``build`` unless ``target`` exists, ``stages.json`` records the same config hash and its SHA-256 matches.

    The stamp is ``{"config": hash, "sha256": of the target's bytes}``: a target that was
    truncated or changed since it was built is rebuilt; the folder can be copied or moved.
    """
    stamp_path = out / "stages.json"
    stamps = _read_stamps(stamp_path)
    h = config_hash(cfg)
    st = stamps.get(name)
    if target.exists() and isinstance(st, dict) and st.get("config") == h:
        if st.get("sha256") == content_sha256(target):
            say(f"{name}: {target} is up to date (config {h})")
            return target, 0.0
        say(f"{name}: {target} does not match its recorded SHA-256 (damaged): rebuilding")
    t0 = time.perf_counter()
    build()
    dt = time.perf_counter() - t0
    stamps = _read_stamps(stamp_path)
    stamps[name] = {"config": h, "sha256": content_sha256(target)}
    write_json_atomic(stamp_path, stamps)
    say(f"{name}: built {target} in {dt:.1f} s")
    return target, dt


def _recorded_path(p: str | Path | None, out: Path) -> str | None:
    """A path as results.json records it: relative to ``out`` when inside it (the folder can move)."""
    if p is None:
        return None
    try:
        return Path(p).resolve().relative_to(out.resolve()).as_posix()
    except ValueError:
        return str(p)


def reproduce(cfg: ReproduceConfig, out: str | Path, opts: SweepOptions | None = None, *,
              database: str | Path | None = None, dataset: str | Path | None = None,
              paper_path: str | Path | None = None, say: Callable[[str], None] = print) -> dict:
    """Run the reproduction into ``out``; returns the results document (also ``out/results.json``)."""
    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    opts = opts or SweepOptions()
    paper = report.load_paper_results(paper_path)
    timings: dict[str, float] = {}
    if dataset is None:
        if database is None:
            simcfg = cfg.sim_config()
            database, timings["database_s"] = _stage(
                out, "database", {"sim": to_dict(simcfg), "seed": cfg.seed}, out / "database.h5",
                lambda: run_simulation(simcfg, cfg.seed, out / "database.h5", workers=opts.n_workers), say)
        dcfg = cfg.dataset_config()
        db = Path(database)
        if not db.exists():
            raise DataError("database not found", db)
        dataset, timings["dataset_s"] = _stage(
            out, "dataset", {"dataset": to_dict(dcfg), "seed": cfg.seed, "db": content_sha256(db)},
            out / "dataset.h5", lambda: build_dataset(db, out / "dataset.h5", dcfg, seed=cfg.seed), say)
    if "position" in cfg.experiments:  # a given dataset may have another rate than the config's
        try:
            check_windows(cfg.experiment.windows, Dataset.open(dataset).rate_hz, "experiment.windows", "the dataset's")
        except ConfigError as e:
            raise ConfigError(str(e), dataset) from None
    results = report.Results(config=to_dict(cfg), seed=cfg.seed)
    results.extra["inputs"] = {"database": _recorded_path(database, out), "dataset": _recorded_path(dataset, out)}
    results.extra["training_budget"] = ex.training_budget(cfg.experiment)
    results.timings["stages_s"] = timings
    cache = out / "cache"
    with session(opts, say):  # one cluster for all experiments
        for name in [e for e in ex.EXPERIMENT_NAMES if e in cfg.experiments]:
            t0 = time.perf_counter()
            run_experiment(name, dataset, cfg.experiment, cache, opts, results, paper, database)
            timings[f"{name}_s"] = round(time.perf_counter() - t0, 3)
            # partial outputs after every experiment: an interrupted run still leaves a report
            _finish(results, paper, out, cfg, time.perf_counter() - t_start)
    return _finish(results, paper, out, cfg, time.perf_counter() - t_start)


def _finish(results: report.Results, paper: Mapping, out: Path, cfg: ReproduceConfig, wall: float) -> dict:
    figs = write_figures(results, out)
    t = results.timings.get("stages_s", {})
    header = (f"Scale **{cfg.scale}**, seeds {cfg.experiment.seeds}, trainer `{cfg.experiment.trainer}` "
              f"{json.dumps(cfg.experiment.trainer_config)}. {ex.budget_text(cfg.experiment)} "
              f"Wall time {wall:.0f} s ({', '.join(f'{k[:-2]} {v:.0f} s' for k, v in t.items())}; in "
              f"`results.json` under `timings`, the only machine-dependent part). Our values are mean ± sd over "
              f"seeds (sd omitted with one seed), next to the paper's and the difference (ours − paper). "
              f"Numbers in `results.json`.")
    report.write_markdown(out / "report.md", build_report(results, paper, figs, header))
    return write_results(results, out, wall)


def _rounded(obj, digits: int = 5):
    if isinstance(obj, float):
        return round(obj, digits)
    if isinstance(obj, list):
        return [_rounded(v, digits) for v in obj]
    if isinstance(obj, dict):
        return {k: _rounded(v, digits) for k, v in obj.items()}
    return obj


def write_results(results: report.Results, out: str | Path, wall: float) -> dict:
    """``out/results.json`` (every table) and ``out/traces.json`` (the Figs. 11-13 time series).

    The traces are plot data (tens of thousands of samples): they go to their own compact
    file, rounded to 1e-5 (m, m/s, m/s^2), so that results.json stays small and readable.
    """
    out = Path(out)
    doc = results.to_dict(wall)
    pos = doc["extra"].get("position")
    if pos and "traces" in pos:
        pos = dict(pos)
        traces = pos.pop("traces")
        doc["extra"] = {**doc["extra"], "position": {**pos, "traces_file": "traces.json"}}
        with atomic_path(out / "traces.json") as tmp:
            tmp.write_text(json.dumps(_rounded(traces), separators=(",", ":")) + "\n")
    report.validate_results(doc)
    write_json_atomic(out / "results.json", doc)
    return doc
