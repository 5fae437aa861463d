"""Shared CLI pieces: progress bars, JSON output, common options."""

from __future__ import annotations

import click

from margnet.core.progress import console, progress

__all__ = ["console", "json_option", "progress"]


def json_option(f):
    """``--json PATH``: also write a machine-readable summary."""
    return click.option(
        "--json", "json_path", type=click.Path(dir_okay=False), default=None,
        help="Also write a machine-readable JSON summary to PATH.",
    )(f)
