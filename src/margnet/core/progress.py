"""Human-readable output on stderr: one console and progress bars (stdout stays parseable).

In ``core`` because library stages (sweeps, training) report progress too, not only the CLI.
"""

from __future__ import annotations

import contextlib
import sys
import time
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


class LineProgress:
    """Progress as plain lines on stderr, for logs (nohup, CI) where a bar cannot redraw.

    The same calls as the rich bar (``add_task``, ``update``, ``advance``). A task prints
    ``description: done/total info (elapsed)`` at most every ``every_s`` seconds and once when it
    ends -- the end line only if the task ran that long, so quick commands stay silent.
    """

    def __init__(self, every_s: float = 10.0, stream=None, clock=time.monotonic):
        self.every_s = float(every_s)
        self.stream = stream
        self.clock = clock
        self.tasks: dict[int, dict] = {}

    def add_task(self, description: str, total=None, completed: int = 0, **fields) -> int:
        now = self.clock()
        tid = len(self.tasks)
        self.tasks[tid] = {"description": description, "total": total, "completed": completed,
                           "info": fields.get("info", ""), "start": now, "last": now, "ended": False}
        return tid

    def update(self, task_id: int, advance: float = 0, completed=None, total=None, **fields) -> None:
        t = self.tasks[task_id]
        if total is not None:
            t["total"] = total
        t["completed"] = (completed if completed is not None else t["completed"]) + advance
        if "info" in fields:
            t["info"] = fields["info"]
        now = self.clock()
        done = t["total"] is not None and t["completed"] >= t["total"]
        if now - t["last"] >= self.every_s or (done and now - t["start"] >= self.every_s and not t["ended"]):
            self._line(t, now)
            t["ended"] = done

    def advance(self, task_id: int, advance: float = 1) -> None:
        self.update(task_id, advance=advance)

    def _line(self, t: dict, now: float) -> None:
        total = "?" if t["total"] is None else f"{t['total']:g}"
        el = int(now - t["start"])
        info = f" {t['info']}" if t["info"] else ""
        print(f"{t['description']}: {t['completed']:g}/{total}{info} ({el // 60}m{el % 60:02d}s)",
              file=self.stream or sys.stderr, flush=True)
        t["last"] = now


@contextlib.contextmanager
def progress(disable: bool = False) -> Iterator[Progress | LineProgress]:
    """A rich progress bar on stderr; plain throttled lines (:class:`LineProgress`) when stderr
    is not a terminal; nothing with ``disable``."""
    if not disable and not sys.stderr.isatty():
        yield LineProgress()
        return
    p = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=disable,
        transient=False,
    )
    with p:
        yield p
