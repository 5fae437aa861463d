"""The ``margnet`` command line: one sub-command per pipeline stage.

Sub-commands live in their own modules (``margnet.cli.<module>``) and are imported
only when used, so ``margnet --help`` stays fast (no torch / numba import).
User errors (:class:`~margnet.core.errors.MargnetError`, and click's usage errors: a bad flag
value, a missing option) print one ``error:`` line and exit 2.
SIGTERM (and SIGHUP) end a command as Ctrl-C does: context managers run, so temporary files
are removed and worker pools / Dask clusters shut down, then ``aborted (SIGTERM)``, exit 143.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import signal
import sys
import threading

import click

from margnet import __version__
from margnet.core.errors import MargnetError
from margnet.core.provenance import Terminated, note_termination, raise_if_terminated  # noqa: F401 (margnet.cli.Terminated)

# name -> (module, attribute, one-line help shown by `margnet --help`)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "demo": ("margnet.cli.demo", "demo", "The main job on built-in data: simulate, train, compare with the filters."),
    "simulate": ("margnet.cli.simulate", "simulate", "Maneuvers -> 6-DOF test bench -> MARG database (HDF5)."),
    "database": ("margnet.cli.simulate", "database", "Inspect a database: statistics, tracking, figures."),
    "filters": ("margnet.cli.filters", "filters", "Orientation filters (EKF, GRD, VQF): run, tune, BROAD table."),
    "dataset": ("margnet.cli.dataset", "dataset", "Build the NN dataset: downsample, filters, features, splits."),
    "channels": ("margnet.cli.dataset", "channels", "Parse a channel spec (AccGyrMagGRDeIMUf) into columns."),
    "train": ("margnet.cli.train", "train", "Train a CFNN1 / CFNN2 / FTDNN network (LM or fast trainer)."),
    "predict": ("margnet.cli.train", "predict", "Run a trained model on a dataset and report r."),
    "info": ("margnet.cli.train", "info", "Describe a model file."),
    "evaluate": ("margnet.cli.evaluate", "evaluate", "A model and the filters side by side: r and position error."),
    "experiment": ("margnet.cli.experiment", "experiment", "Run one of the paper's experiments (tables, figures)."),
    "reproduce": ("margnet.cli.experiment", "reproduce", "Database -> dataset -> all experiments -> report."),
    "rough": ("margnet.cli.real", "rough", "Rough pose estimation of a real log (paper 2.2)."),
    "validate": ("margnet.cli.real", "validate", "Validate models on real recordings with ground truth."),
    "estimate": ("margnet.cli.real", "estimate", "Estimate acceleration / velocity / position on a log."),
    "export": ("margnet.cli.export", "export", "Export a model (and the onboard chain) to C99 / ONNX."),
}


class LazyGroup(click.Group):
    """A click group whose sub-commands are imported on first use."""

    def _available(self) -> list[str]:
        names = []
        for name, (mod, _attr, _help) in COMMANDS.items():
            try:
                if importlib.util.find_spec(mod) is not None:
                    names.append(name)
            except ModuleNotFoundError:
                pass
        return names

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(self._available()))

    def get_command(self, ctx, cmd_name):
        cmd = super().get_command(ctx, cmd_name)
        if cmd is not None or cmd_name not in COMMANDS:
            return cmd
        mod, attr, _help = COMMANDS[cmd_name]
        if cmd_name not in self._available():
            return None
        # a module may exist before all of its commands do: no attribute -> no command
        return getattr(importlib.import_module(mod), attr, None)

    def format_commands(self, ctx, formatter):
        rows = []
        for name in self.list_commands(ctx):
            if name in COMMANDS:
                rows.append((name, COMMANDS[name][2]))
            else:
                cmd = super().get_command(ctx, name)
                rows.append((name, cmd.get_short_help_str(80) if cmd else ""))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="margnet")
def cli():
    """margnet: MARG-only pose estimation with shallow cascade-forward networks.

    Pipeline: simulate -> dataset -> train -> experiment / reproduce; real logs:
    rough, validate, estimate; onboard: export. Every command has --help.
    """


@cli.command("version")
def version_cmd():
    """Print the code version recorded in outputs."""
    from margnet.core.provenance import code_version

    click.echo(code_version())


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM and SIGHUP raise :class:`Terminated` (once; later ones wait for the cleanup to end).

    Signals the parent ignores (``nohup``) stay ignored; the handlers are restored on exit, so
    :func:`main` can run many times in one process (the tests do).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired = []
    note_termination(None)

    def handler(signum, frame):
        if fired:
            return  # the first one's cleanup is running; SIGKILL still ends it
        fired.append(signum)
        note_termination(signum)
        raise Terminated(signum)

    def unraisable(u):
        # the signal landed in a GC / weakref callback, whose exception Python cannot raise: it is
        # recorded (note_termination) and re-raised below, so do not print it as a traceback
        if not isinstance(u.exc_value, Terminated):
            prev_hook(u)

    old = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            old[sig] = signal.signal(sig, handler)
    prev_hook, sys.unraisablehook = sys.unraisablehook, unraisable
    try:
        yield
        raise_if_terminated()  # the signal's exception was swallowed (a GC callback): still abort
    finally:
        note_termination(None)
        sys.unraisablehook = prev_hook
        for sig, h in old.items():
            signal.signal(sig, h)


def _interrupted(e: BaseException) -> int:
    """Message and exit status of Ctrl-C (130) or a terminating signal (128 + signal number)."""
    cause = e if isinstance(e, Terminated) else e.__cause__ or e.__context__
    if isinstance(cause, Terminated):
        click.echo(f"aborted ({signal.Signals(cause.signum).name})", err=True)
        return 128 + cause.signum
    click.echo("aborted" if isinstance(e, click.exceptions.Abort) else "interrupted", err=True)
    return 130


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI, turning user errors into one-line messages."""
    from margnet.core.provenance import release_outputs

    try:
        with _terminate_as_interrupt():
            try:
                return _run(argv)
            finally:
                release_outputs()
    except KeyboardInterrupt as e:  # a signal between the handlers and _run's own except clauses
        return _interrupted(e)


def _run(argv: list[str] | None) -> int:
    try:
        cli.main(args=argv, prog_name="margnet", standalone_mode=False)
    except MargnetError as e:
        click.echo(f"error: {e}", err=True)
        return 2
    except click.exceptions.Abort as e:
        return _interrupted(e)
    except click.UsageError as e:  # a bad flag or argument: one line as every user error, exit 2
        hint = f" (see '{e.ctx.command_path} --help')" if e.ctx is not None else ""
        click.echo(f"error: {' '.join(e.format_message().split())}{hint}", err=True)
        return e.exit_code
    except click.ClickException as e:
        e.show()
        return e.exit_code
    except click.exceptions.Exit as e:
        return e.exit_code
    except KeyboardInterrupt as e:
        return _interrupted(e)
    except BrokenPipeError:
        return 0
    except OSError as e:  # an environment problem no stage turned into a MargnetError: still one line
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        click.echo(f"error: {where}{' '.join(str(e.strerror or e).split())}", err=True)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
