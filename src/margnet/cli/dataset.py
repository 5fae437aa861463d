"""``margnet dataset build|info`` and ``margnet channels SPEC``."""

from __future__ import annotations

import click

from margnet.cli.common import OutputFile, json_option, progress
from margnet.core.errors import ConfigError


@click.command("channels")
@click.argument("spec")
def channels(spec: str):
    """Parse a channel SPEC (e.g. AccGyrMagGRDeIMUf, AccGyrMagGRDeIMUf-MX) into columns.

    Prints one column name per line and, last, ``dim N``.
    Tokens: Acc Gyr Mag EKFe EKFq GRDe GRDq EKFa GRDa ANGe ANGq IMUf VQFe VQFq VQFa Baro, and the
    magnetometer-free EKF6e EKF6q EKF6a GRD6e GRD6q GRD6a VQF6e VQF6q VQF6a;
    a ``-COLUMN`` suffix leaves that column out (channel-skip test).
    """
    from margnet.features.channels import columns

    cols = columns(spec)
    for c in cols:
        click.echo(c)
    click.echo(f"dim {len(cols)}")


@click.group("dataset")
def dataset():
    """Build the NN dataset from a database (build) or from real flights with truth (from-logs); info."""


@dataset.command("build")
@click.argument("db", type=click.Path(dir_okay=False))
@click.option("--out", "out", type=OutputFile(), required=True, help="Dataset file to write (HDF5).")
@click.option("--rate", "rate_hz", type=float, default=None,
              help="NN rate in Hz: the raw rate divided by an integer (default 100, or the config's).")
@click.option("--decimation", type=int, default=None, help="Integer decimation factor instead of --rate.")
@click.option("--antialias", type=click.Choice(["block", "butter"]), default=None,
              help="Anti-alias filter: block mean (default) or causal Butterworth.")
@click.option("--filters", "filters", default=None,
              help="Comma-separated orientation filters to run (default EKF,GRD,VQF; 'none' for none); "
                   "add EKF6,GRD6,VQF6 for the magnetometer-free channels (EKF6e/q/a, ...).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="DatasetConfig as TOML/JSON (flags override it).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the scenario order for the splits.")
@json_option
@click.option("--quiet", is_flag=True, help="No progress bar.")
def build(db, out, rate_hz, decimation, antialias, filters, config_path, seed, json_path, quiet):
    """Build the NN dataset from the database DB (1 kHz) into --out."""
    from margnet.core.config import load_config
    from margnet.core.provenance import write_json_atomic
    from margnet.dataset import DatasetConfig, build_dataset

    cfg = load_config(DatasetConfig, config_path) if config_path else DatasetConfig()
    if rate_hz is not None and decimation is not None:
        raise ConfigError("give --rate or --decimation, not both")
    flags = []  # the flags that set what is checked below, so an error names them
    for flag, key, value, extra in (("--rate", "rate_hz", rate_hz, {"decimation": None}),
                                    ("--decimation", "decimation", decimation, {"rate_hz": None}),
                                    ("--antialias", "antialias", antialias, {})):
        if value is not None:
            cfg = _replace(cfg, flag, **{key: value}, **extra)
            flags.append(flag)
    if filters is not None:
        names = [] if filters.strip().lower() == "none" else [s.strip() for s in filters.split(",")]
        cfg = _replace(cfg, "--filters", filters=names)
    # the rate meets the database's raw rate here, before any work, so the error names its source
    from margnet.io.database import open_database

    with open_database(db) as d:
        raw = float(d.attrs["rate_hz"])
    try:
        cfg.factor(raw)
    except ConfigError as e:
        where = " / ".join(f for f in flags if f in ("--rate", "--decimation"))
        if where:
            raise ConfigError(f"{where}: {e}") from None
        raise ConfigError(str(e), config_path) from None
    with progress(disable=quiet) as bar:
        task = bar.add_task("dataset", total=None, info="")

        def step(i, n, name):
            bar.update(task, completed=i, total=n, info=name)

        summary = build_dataset(db, out, cfg, seed=seed, on_scenario=step)
    s, fr = summary["samples"], summary["fractions"]
    click.echo(f"wrote {out}: {summary['rate_hz']:g} Hz (decimation {summary['decimation']}), "
               + ", ".join(f"{k} {summary['scenarios'][k]} scenarios / {s[k]} samples ({100 * fr[k]:.1f} %)"
                           for k in s)
               + f", {summary['wall_s']:.1f} s")
    if json_path:
        write_json_atomic(json_path, summary)


def _replace(cfg, flag: str, **changes):
    """``cfg`` with ``changes`` from ``flag``; a rejected value is one error naming the flag."""
    import dataclasses

    try:
        return dataclasses.replace(cfg, **changes)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{flag}: {e}") from None


@dataset.command("from-logs")
@click.argument("sources", metavar="SOURCE...", nargs=-1, required=True, type=click.Path(exists=False))
@click.option("--out", "out", type=OutputFile(), required=True, help="Dataset file to write (HDF5).")
@click.option("--mapping", type=click.Path(dir_okay=False), default=None,
              help="Mapping file (TOML/JSON) of the logs' columns and units, with a [truth] table for their truth "
                   "(not needed for the quadrotor layout or HDF5 logs with gt_p/gt_q).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="FlightsetConfig (TOML/JSON, top level or a [flights] table: flights, test_flights, "
                   "validation_flights, min_segment_s, [dataset], [gnss], [optical]).")
@click.option("--rate", "rate_hz", type=float, default=None, help="NN rate in Hz (default 100, or the config's).")
@click.option("--filters", "filters", default=None,
              help="Comma-separated orientation filters (default all six, EKF,GRD,VQF,EKF6,GRD6,VQF6; the 9-axis "
                   "ones run only where a flight has a magnetometer).")
@click.option("--test", "test_flights", default=None, help="Comma-separated held-out test flights (names or numbers).")
@click.option("--validation", "val_flights", default=None, help="Comma-separated validation flights.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the flight split (when not named).")
@json_option
@click.option("--quiet", is_flag=True, help="No progress bar.")
def from_logs(sources, out, mapping, config_path, rate_hz, filters, test_flights, val_flights, seed, json_path,
              quiet):
    """A dataset (margnet-dataset/1, for `margnet train`) from real recordings with ground truth.

    A SOURCE is a folder of flights in the layout of ../shared/data/quadrotor/horizontal
    (path_*/IMU_1.csv + GT.csv) or one such flight, a log with truth (HDF5 ts/acc/gyr[/mag] plus
    gt_p, gt_q [, gt_v, gt_acc, gt_ts]; other layouts via --mapping) or a folder of such logs, or a
    BROAD folder (alone). Channels as `dataset build` makes them, target = truth acceleration,
    samples outside the truth's valid span dropped, whole flights per split (seeded, recorded),
    clock offsets, repairs and smoothing in the file.
    """
    import dataclasses

    from margnet.core.config import load_config
    from margnet.core.provenance import write_json_atomic
    from margnet.real.flightset import FlightsetConfig, build_flight_dataset

    cfg = load_config(FlightsetConfig, config_path, section="flights") if config_path else FlightsetConfig()
    dchanges = {}
    if rate_hz is not None:
        dchanges.update(rate_hz=rate_hz, decimation=None)
    if filters is not None:
        dchanges["filters"] = [] if filters.strip().lower() == "none" else [s.strip() for s in filters.split(",")]
    changes = {}
    if test_flights is not None:
        changes["test_flights"] = _names(test_flights)
    if val_flights is not None:
        changes["validation_flights"] = _names(val_flights)
    try:
        if dchanges:
            changes["dataset"] = dataclasses.replace(cfg.dataset, **dchanges)
        cfg = dataclasses.replace(cfg, **changes)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    with progress(disable=quiet) as bar:
        task = bar.add_task("flights", total=None, info="")
        s = build_flight_dataset(list(sources), out, cfg, seed, mapping,
                                 on_flight=lambda i, n, name: bar.update(task, completed=i, total=n, info=name))
    for sp in ("train", "validation", "test"):
        click.echo(f"{sp}: {len(s['flights'][sp])} flights, {s['samples'][sp]} samples "
                   f"({100 * s['fractions'][sp]:.1f} %): {', '.join(s['flights'][sp])}")
    click.echo(f"wrote {out}: {s['rate_hz']:g} Hz, {s['wall_s']:.1f} s")
    if json_path:
        write_json_atomic(json_path, s)


def _names(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


@dataset.command("info")
@click.argument("path", type=click.Path(dir_okay=False))
@json_option
def info(path, json_path):
    """Describe a dataset file: rate, source, channels, splits."""
    from margnet.core.provenance import write_json_atomic
    from margnet.dataset import Dataset, describe

    d = describe(Dataset.open(path))
    delay = d["group_delay_s"]
    delay = f"{1e3 * delay:.2f} ms" if isinstance(delay, (int, float)) else "unknown"
    sha = d["source_db_sha256"]
    sha = f"{sha[:16]}..." if isinstance(sha, str) and sha else "unknown"
    click.echo(f"{d['path']}: {d['rate_hz']:g} Hz (decimation {_known(d['decimation'])}, anti-alias delay {delay})")
    click.echo(f"source {_known(d['source_db'])} sha256 {sha}, seed {_known(d['seed'])}, "
               f"code {_known(d['code_version'])}")
    click.echo("channels " + " ".join(d["channels"]))
    for k in ("train", "validation", "test"):
        click.echo(f"{k:<10} {d['scenarios'][k]:>4} scenarios {d['samples'][k]:>9} samples "
                   f"{100 * d['fractions'][k]:5.1f} %")
    if json_path:
        write_json_atomic(json_path, d)


def _known(v) -> str:
    """A provenance value for display; ``unknown`` where the file does not record it."""
    return "unknown" if v is None or v == "" else str(v)
