"""Progress on a non-terminal stderr: throttled plain lines (issue 16: nothing was printed under nohup/CI)."""

from __future__ import annotations

import io

from margnet.core.progress import LineProgress, progress


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_lines_every_period_and_at_the_end_of_a_long_task():
    clock, out = Clock(), io.StringIO()
    p = LineProgress(every_s=10, stream=out, clock=clock)
    job = p.add_task("table4", total=4, info="")
    for k in range(4):
        clock.t += 4.0  # 4 s per step: lines at >= 10 s since the last one, then the end
        p.update(job, advance=1, info=f"net{k}")
    lines = out.getvalue().splitlines()
    assert lines == ["table4: 3/4 net2 (0m12s)", "table4: 4/4 net3 (0m16s)"]


def test_a_quick_task_prints_nothing():
    clock, out = Clock(), io.StringIO()
    p = LineProgress(every_s=10, stream=out, clock=clock)
    job = p.add_task("dataset", total=None, info="")
    for k in range(5):
        clock.t += 1.0
        p.update(job, completed=k + 1, total=5, info="x")
    p.advance(job, 0)
    assert out.getvalue() == ""


def test_progress_is_lines_without_a_terminal_and_silent_when_disabled(capsys):
    with progress() as p:  # pytest's stderr is not a terminal
        assert isinstance(p, LineProgress)
    with progress(disable=True) as p:
        job = p.add_task("x", total=1, info="")
        p.update(job, advance=1)
    assert capsys.readouterr().err == ""
