"""``margnet experiment NAME`` and ``margnet reproduce``: the paper's experiments on Dask."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from margnet.cli.common import OutputDir
from margnet.core.errors import ConfigError


def sweep_options(f):
    """Options shared by every sweep: cluster, workers, retries, cache."""
    opts = [
        click.option("--scheduler", default=None, metavar="ADDRESS",
                     help="Use an existing Dask scheduler (tcp://host:8786) instead of a local cluster."),
        click.option("--workers", type=click.IntRange(1), default=None,
                     help="Local cluster worker processes (default: the machine's cores)."),
        click.option("--no-dask", is_flag=True, help="Run the tasks in this process, one after another."),
        click.option("--retries", type=click.IntRange(0), default=2, show_default=True,
                     help="Re-runs of a task that raised or whose worker died."),
        click.option("--fresh", is_flag=True, help="Ignore cached task results (recompute everything)."),
        click.option("--dashboard", default=":8787", show_default=True,
                     help="Local cluster dashboard address (':0' random port, '' none)."),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def _sweep(scheduler, workers, no_dask, retries, fresh, dashboard):
    from margnet.paper.sweep import SweepOptions

    return SweepOptions(scheduler=scheduler, n_workers=workers, no_dask=no_dask, retries=retries, fresh=fresh,
                        dashboard_address=dashboard)


def _say(msg: str) -> None:
    from margnet.cli.common import console

    console.print(msg, highlight=False, soft_wrap=True)


def _experiment_config(cfg_path, repeats, seed, trainer, trainer_config, fine):
    """The ExperimentConfig of the flags and ``--config``, every key checked (before any task is dispatched).

    ``--trainer-config`` errors name the flag; the others name the config file when there is one.
    """
    from margnet.core.config import from_dict, read_config_file, to_dict
    from margnet.paper.experiments import ExperimentConfig, trainer_settings

    data = to_dict(ExperimentConfig())
    if cfg_path:
        over = read_config_file(cfg_path)
        data.update(over.get("experiment", over))
    if repeats is not None:
        data["repeats"] = repeats
    if seed is not None:
        data["seed"] = seed
    if trainer is not None:
        data["trainer"] = trainer
    if trainer_config is not None:
        try:
            data["trainer_config"] = json.loads(trainer_config)
        except ValueError as e:
            raise ConfigError(f"--trainer-config: not valid JSON ({e})") from None
        if not isinstance(data["trainer_config"], dict):
            raise ConfigError("--trainer-config: expected a JSON object of trainer keys, e.g. '{\"epochs\": 50}'")
        trainer_settings(data.get("trainer", "fast"), data["trainer_config"], "--trainer-config")
    if fine:
        data["hidden_step"] = 1
    try:
        return from_dict(ExperimentConfig, data, "experiment")
    except ConfigError as e:
        if cfg_path and e.path is None:
            raise ConfigError(str(e), cfg_path) from None
        raise


@click.command("experiment")
@click.argument("name", type=click.Choice(["baselines", "table4", "table6", "neurons", "position", "rate",
                                           "channels", "default"]))
@click.argument("dataset", type=click.Path(dir_okay=False))
@click.option("--out", "out", type=OutputDir(), required=True, help="Output folder.")
@click.option("--database", type=click.Path(dir_okay=False), default=None,
              help="Database the dataset was built from (needed by 'rate').")
@click.option("--repeats", type=click.IntRange(1), default=None, help="Seeds per configuration (default 1).")
@click.option("--seed", type=click.IntRange(0), default=None, help="First seed (default 0).")
@click.option("--trainer", type=click.Choice(["fast", "lm"]), default=None, help="Trainer (default fast).")
@click.option("--trainer-config", default=None, metavar="JSON", help='Trainer keys, e.g. \'{"epochs": 50}\'.')
@click.option("--fine", is_flag=True, help="neurons: every H from 10 to 50 (default every 5).")
@click.option("--config", "cfg_path", type=click.Path(dir_okay=False), default=None,
              help="TOML/JSON with ExperimentConfig keys (or an [experiment] table).")
@sweep_options
def experiment(name, dataset, out, database, repeats, seed, trainer, trainer_config, fine, cfg_path, **sw):
    """Run one experiment of the paper on DATASET; writes OUT/report.md, figures and results.json."""
    from margnet.core.config import to_dict
    from margnet.paper import report
    from margnet.paper.experiments import budget_text, training_budget
    from margnet.paper.reproduce import build_report, run_experiment, write_figures, write_results

    t0 = time.perf_counter()
    ecfg = _experiment_config(cfg_path, repeats, seed, trainer, trainer_config, fine)
    outp = Path(out)
    paper = report.load_paper_results()
    results = report.Results(config={"experiment": name, **to_dict(ecfg)}, seed=ecfg.seed)
    results.extra["training_budget"] = training_budget(ecfg)
    run_experiment(name, dataset, ecfg, outp / "cache", _sweep(**sw), results, paper, database)
    wall = time.perf_counter() - t0
    figs = write_figures(results, outp)
    header = f"Experiment `{name}` on `{dataset}`, {wall:.0f} s. {budget_text(ecfg)}"
    report.write_markdown(outp / "report.md", build_report(results, paper, figs, header))
    write_results(results, outp, wall)
    click.echo(f"{outp / 'report.md'}")


@click.command("reproduce")
@click.option("--scale", type=click.Choice(["quick", "paper"]), default="quick", show_default=True)
@click.option("--out", "out", type=OutputDir(), required=True, help="Output folder (resumable).")
@click.option("--repeats", type=click.IntRange(1), default=None, help="Seeds per configuration (preset's default).")
@click.option("--seed", type=click.IntRange(0), default=None, help="Master seed (default 0).")
@click.option("--database", type=click.Path(dir_okay=False), default=None, help="Use this database (skip simulation).")
@click.option("--dataset", type=click.Path(dir_okay=False), default=None,
              help="Use this dataset (skip simulation and dataset building; 'rate' then needs --database).")
@click.option("--experiments", default=None, metavar="LIST", help="Comma-separated subset (default all).")
@click.option("--config", "cfg_path", type=click.Path(dir_okay=False), default=None,
              help="TOML/JSON overriding the preset (tables: sim, dataset, experiment).")
@sweep_options
def reproduce(scale, out, repeats, seed, database, dataset, experiments, cfg_path, **sw):
    """Database -> dataset -> all experiments -> OUT/report.md, PNG figures and OUT/results.json."""
    from margnet.core.config import read_config_file
    from margnet.paper import report
    from margnet.paper.experiments import EXPERIMENT_NAMES
    from margnet.paper.reproduce import headline_markdown, make_config
    from margnet.paper.reproduce import reproduce as run

    over = read_config_file(cfg_path) if cfg_path else {}
    if repeats is not None:
        over.setdefault("experiment", {})["repeats"] = repeats
    if seed is not None:
        over["seed"] = seed
        over.setdefault("experiment", {})["seed"] = seed
    if experiments:
        over["experiments"] = [e.strip() for e in experiments.split(",") if e.strip()]
        bad = [e for e in over["experiments"] if e not in EXPERIMENT_NAMES]
        if bad:
            raise ConfigError(f"--experiments: unknown experiment {bad[0]!r} (valid: {', '.join(EXPERIMENT_NAMES)})")
    cfg = make_config(scale, over, source=cfg_path)  # every key checked, before any stage runs
    doc = run(cfg, out, _sweep(**sw), database=database, dataset=dataset, say=_say)
    res = report.Results(doc["config"], doc["seed"])
    res.tables, res.table7 = doc["tables"], doc["table7"]
    click.echo(headline_markdown(res, report.load_paper_results()))
    click.echo(f"wall {doc['timings']['wall_s']:.1f} s; report: {Path(out) / 'report.md'}")
