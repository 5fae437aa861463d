"""``margnet demo``: simulate, train the default estimator, score it against the filters, write a report."""

from __future__ import annotations

import click

from margnet.cli.common import OutputDir, console


@click.command("demo")
@click.option("--out", "out", type=OutputDir(), default="reports/demo", show_default=True,
              help="Output folder (report.md, results.json, model, figures).")
@click.option("--seed", type=int, default=0, show_default=True, help="Database, split and training seed.")
@click.option("--duration", "duration_s", type=float, default=900.0, show_default=True,
              help="Simulated maneuvers in all (s).")
@click.option("--seeds", type=click.IntRange(1), default=3, show_default=True, help="Training seeds.")
@click.option("--epochs", type=click.IntRange(1), default=40, show_default=True, help="Training epochs per seed.")
@click.option("--workers", type=click.IntRange(1), default=None, help="Simulation processes (default: by size).")
def demo(out, seed, duration_s, seeds, epochs, workers):
    """The main job on built-in data: a simulated database, the default estimator trained on it, and its
    rows next to the EKF / GRD / VQF filters on test flights it has never seen.

    Example: ``margnet demo --out reports/demo`` (about a minute on 2 cores); prints where the report is.
    """
    from margnet.paper.demo import DemoConfig, run_demo

    doc = run_demo(out, DemoConfig(duration_s=duration_s, seed=seed, seeds=seeds, epochs=epochs), workers=workers,
                   log=lambda m: console.print(m, highlight=False, soft_wrap=True))
    r = doc["ratio_to_best_filter"]
    click.echo("ratio_to_best_filter " + "  ".join(f"{h}s {'/'.join(f'{v:.2f}' for v in r[h])}" for h in r))
    click.echo(f"report {out}/report.md")
