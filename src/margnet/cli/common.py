"""Shared CLI pieces: progress bars, JSON output, output paths checked when the command line is parsed."""

from __future__ import annotations

import os

import click

from margnet.core.progress import console, progress
from margnet.core.provenance import claim_output

__all__ = ["OutputDir", "OutputFile", "console", "json_option", "progress"]


class OutputFile(click.ParamType):
    """An output file, checked and claimed when the command line is parsed, before any work.

    Not a directory or a special file, in a place that takes new files (probed: ``os.access``
    says yes to root on read-only mounts), not being written by another margnet process (its
    writer lock is held until the command ends). Problems are one ``error: PATH: problem`` line.
    ``keep``: an output that must not be lost (a trained model); if it cannot be put in place
    after all, it is kept in the current directory and the error says where.
    """

    name = "file"  # the metavar, FILE, as click.Path(dir_okay=False) shows it
    kind = "file"

    def __init__(self, keep: bool = False):
        self.keep = keep

    def convert(self, value, param, ctx):
        if value is None:
            return None
        claim_output(value, self.kind, keep=self.keep)
        return os.fspath(value)


class OutputDir(OutputFile):
    """An output folder: not a file, and it (or the nearest existing folder above it) takes new files."""

    name = "directory"
    kind = "dir"

    def __init__(self):
        super().__init__(keep=False)


def json_option(f):
    """``--json PATH``: also write a machine-readable summary."""
    return click.option(
        "--json", "json_path", type=OutputFile(), default=None,
        help="Also write a machine-readable JSON summary to PATH.",
    )(f)
