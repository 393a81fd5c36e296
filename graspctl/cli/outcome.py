"""How a batch command ends: exit 0 when every input was processed, 1 when the run finished but lost
some input (each loss named on stderr and in failures.json), 2 when nothing could be processed at all
(one line naming the source)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import typer

from graspctl.errors import InputError

ALLOW_FAILURES_HELP = "Exit 0 even when some captures or view sets failed (they are still named)."


def finish_batch(source: Path, done: int, failed: int, allow_failures: bool, what: str = "captures") -> None:
    """Raise the exit the batch has earned: `done` inputs processed (or kept), `failed` lost."""
    if done == 0:
        detail = f"all {failed} {what} failed" if failed else f"no {what} to process"
        raise InputError(source, f"nothing was processed: {detail}")
    if failed and not allow_failures:
        typer.echo(
            f"graspctl: {failed} of {done + failed} {what} failed (--allow-failures exits 0)", err=True
        )
        raise typer.Exit(1)


@contextlib.contextmanager
def options_named(command: str) -> Iterator[None]:
    """Turn an options dataclass's `ValueError` (a value out of range) into the one-line exit 2."""
    try:
        yield
    except ValueError as err:
        raise InputError(Path(f"{command} options"), str(err)) from None
