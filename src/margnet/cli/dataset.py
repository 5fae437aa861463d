"""``margnet dataset build|info`` and ``margnet channels SPEC``."""

from __future__ import annotations

import click


@click.command("channels")
@click.argument("spec")
def channels(spec: str):
    """Parse a channel SPEC (e.g. AccGyrMagGRDeIMUf, AccGyrMagGRDeIMUf-MX) into columns.

    Prints one column name per line and, last, ``dim N``.
    Tokens: Acc Gyr Mag EKFe EKFq GRDe GRDq EKFa GRDa ANGe ANGq IMUf VQFe VQFq VQFa;
    a ``-COLUMN`` suffix leaves that column out (channel-skip test).
    """
    from ..channels import columns

    cols = columns(spec)
    for c in cols:
        click.echo(c)
    click.echo(f"dim {len(cols)}")


@click.group("dataset")
def dataset():
    """Build the NN dataset from a database: downsample, filters, features, splits."""
