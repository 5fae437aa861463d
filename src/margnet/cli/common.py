"""Shared CLI pieces: progress bars, JSON output, common options."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

import click
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

#: Console for human-readable output on stderr (stdout stays parseable).
console = Console(stderr=True)


@contextlib.contextmanager
def progress(disable: bool = False) -> Iterator[Progress]:
    """A rich progress bar on stderr; hidden when stderr is not a terminal or ``disable``."""
    p = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=disable or not sys.stderr.isatty(),
        transient=False,
    )
    with p:
        yield p


def json_option(f):
    """``--json PATH``: also write a machine-readable summary."""
    return click.option(
        "--json", "json_path", type=click.Path(dir_okay=False), default=None,
        help="Also write a machine-readable JSON summary to PATH.",
    )(f)
