"""``margnet dataset build|info`` and ``margnet channels SPEC``."""

from __future__ import annotations

import click

from margnet.cli.common import OutputFile, json_option, progress


@click.command("channels")
@click.argument("spec")
def channels(spec: str):
    """Parse a channel SPEC (e.g. AccGyrMagGRDeIMUf, AccGyrMagGRDeIMUf-MX) into columns.

    Prints one column name per line and, last, ``dim N``.
    Tokens: Acc Gyr Mag EKFe EKFq GRDe GRDq EKFa GRDa ANGe ANGq IMUf VQFe VQFq VQFa;
    a ``-COLUMN`` suffix leaves that column out (channel-skip test).
    """
    from margnet.features.channels import columns

    cols = columns(spec)
    for c in cols:
        click.echo(c)
    click.echo(f"dim {len(cols)}")


@click.group("dataset")
def dataset():
    """Build the NN dataset from a database: downsample, filters, features, splits."""


@dataset.command("build")
@click.argument("db", type=click.Path(dir_okay=False))
@click.option("--out", "out", type=OutputFile(), required=True, help="Dataset file to write (HDF5).")
@click.option("--rate", "rate_hz", type=float, default=None,
              help="NN rate in Hz: the raw rate divided by an integer (default 100, or the config's).")
@click.option("--decimation", type=int, default=None, help="Integer decimation factor instead of --rate.")
@click.option("--antialias", type=click.Choice(["block", "butter"]), default=None,
              help="Anti-alias filter: block mean (default) or causal Butterworth.")
@click.option("--filters", "filters", default=None,
              help="Comma-separated orientation filters to run (default EKF,GRD,VQF; 'none' for none).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="DatasetConfig as TOML/JSON (flags override it).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the scenario order for the splits.")
@json_option
@click.option("--quiet", is_flag=True, help="No progress bar.")
def build(db, out, rate_hz, decimation, antialias, filters, config_path, seed, json_path, quiet):
    """Build the NN dataset from the database DB (1 kHz) into --out."""
    import dataclasses

    from margnet.core.config import load_config
    from margnet.core.errors import ConfigError
    from margnet.core.provenance import write_json_atomic
    from margnet.dataset import DatasetConfig, build_dataset

    cfg = load_config(DatasetConfig, config_path) if config_path else DatasetConfig()
    changes = {}
    if rate_hz is not None and decimation is not None:
        raise ConfigError("give --rate or --decimation, not both")
    if rate_hz is not None:
        changes.update(rate_hz=rate_hz, decimation=None)
    if decimation is not None:
        changes.update(rate_hz=None, decimation=decimation)
    if antialias is not None:
        changes["antialias"] = antialias
    if filters is not None:
        changes["filters"] = [] if filters.strip().lower() == "none" else [s.strip() for s in filters.split(",")]
    try:
        cfg = dataclasses.replace(cfg, **changes)
    except ValueError as e:
        raise ConfigError(str(e)) from None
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
