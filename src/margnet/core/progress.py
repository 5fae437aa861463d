"""Human-readable output on stderr: one console and progress bars (stdout stays parseable).

In ``core`` because library stages (sweeps, training) report progress too, not only the CLI.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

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
