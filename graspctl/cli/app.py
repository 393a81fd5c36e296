"""The `graspctl` command: registers the subcommands and turns bad input into exit code 2."""

from __future__ import annotations

import os
import sys
import warnings
from typing import Annotated

import typer

from graspctl import __version__
from graspctl.cli import demo as demo_command
from graspctl.cli import evaluate as evaluate_command
from graspctl.cli import gripper as gripper_command
from graspctl.cli import inspect as inspect_command
from graspctl.cli import plan as plan_command
from graspctl.cli import poses as poses_command
from graspctl.cli import register as register_command
from graspctl.cli import segment as segment_command
from graspctl.cli import synth as synth_command
from graspctl.cli import train as train_command
from graspctl.errors import InputError
from graspctl.io.limits import MAX_PIXELS_VARIABLE

app = typer.Typer(
    name="graspctl",
    help="Plan robot grasps over recorded RGB-D data and report how good and how fast the plans are.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("inspect")(inspect_command.inspect)
app.command("synth")(synth_command.synth)
app.command("segment")(segment_command.segment_command)
app.command("estimate-poses")(poses_command.estimate_poses_command)
app.command("register-views")(register_command.register_views)
app.command("plan")(plan_command.plan_command)
app.command("evaluate")(evaluate_command.evaluate_command)
app.command("train")(train_command.train_command)
app.command("demo")(demo_command.demo_command)
app.add_typer(gripper_command.app, name="gripper")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"graspctl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
    verbose: Annotated[
        bool,
        typer.Option(
            "--verbose",
            help="Also show what native libraries (OpenCV, libpng, libjpeg, urdfdom) and Python warnings "
            f"print; also set by {VERBOSE_ENV}=1.",
        ),
    ] = False,
) -> None:
    """graspctl: grasp planning over recorded RGB-D data."""


VERBOSE_ENV = "GRASPCTL_VERBOSE"


def quiet_native_stderr() -> None:
    """Send what native libraries write to file descriptor 2 (libpng and libjpeg warnings, urdfdom's
    parser notes) to /dev/null, and Python warnings with it, so that graspctl's own
    one-line messages stand alone. Python's `sys.stderr` moves to a copy of the original descriptor, so
    messages, progress bars and tracebacks still show; worker processes inherit the same routing."""
    sys.stderr.flush()
    kept = os.dup(2)
    sink = os.open(os.devnull, os.O_WRONLY)
    os.dup2(sink, 2)
    os.close(sink)
    sys.stderr = os.fdopen(kept, "w", buffering=1, encoding=sys.stderr.encoding, errors="backslashreplace")
    warnings.simplefilter("ignore")


def main() -> None:
    if "--verbose" not in sys.argv[1:] and os.environ.get(VERBOSE_ENV, "") in ("", "0"):
        quiet_native_stderr()
    try:
        code = app(standalone_mode=False)  # a command's typer.Exit(n) comes back as n here
    except InputError as err:
        typer.echo(f"graspctl: error: {err}", err=True)
        sys.exit(2)
    except typer.Exit as done:
        sys.exit(done.exit_code)
    except (typer.Abort, KeyboardInterrupt):
        typer.echo("graspctl: aborted", err=True)
        sys.exit(130)
    except OSError as err:  # the system refused: -o is a file, a full disk, no permission
        where = err.filename if err.filename is not None else "graspctl"
        typer.echo(f"graspctl: error: {where}: {err.strerror or err}", err=True)
        sys.exit(2)
    except MemoryError:
        typer.echo(
            f"graspctl: error: out of memory (see the size limits under {MAX_PIXELS_VARIABLE})", err=True
        )
        sys.exit(2)
    except typer.TyperException as err:  # usage errors: unknown command, missing or bad option
        message = err.format_message() if hasattr(err, "format_message") else str(err)
        if message:  # empty when the bare command printed its help
            typer.echo(f"graspctl: error: {message}", err=True)
        sys.exit(2)
    sys.exit(code if isinstance(code, int) else 0)
