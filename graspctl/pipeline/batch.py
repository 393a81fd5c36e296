"""Running one stage over every capture of a source: a capture whose processing fails is reported and
the rest go on."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from graspctl.core.capture import Capture
from graspctl.errors import CaptureFailure, InputError
from graspctl.io.sources import close_source, open_captures


@dataclass
class BatchResult:
    written: list[Path] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)  # (capture id, one-line reason)


def run_per_capture(
    source: str | Path,
    process: Callable[[Capture], Path],
    on_capture: Callable[[str], None] | None = None,
) -> BatchResult:
    """`process` turns a capture into a written output file; unreadable captures, and ValueErrors or
    InputErrors of `process` (a capture's own bad data), are recorded per capture and the batch goes on."""
    result = BatchResult()
    captures = open_captures(source)
    try:
        stream = captures.captures(skip_failures=True) if _can_skip(captures) else captures.captures()
        for capture in stream:
            if isinstance(capture, CaptureFailure):
                result.failed.append((capture.capture_id, str(capture.error)))
                if on_capture:
                    on_capture(capture.capture_id)
                continue
            try:
                result.written.append(process(capture))
            except (ValueError, InputError) as err:
                result.failed.append(
                    (capture.id, str(err).splitlines()[0] if str(err) else type(err).__name__)
                )
            if on_capture:
                on_capture(capture.id)
    finally:
        close_source(captures)
    return result


def _can_skip(source) -> bool:
    import inspect

    return "skip_failures" in inspect.signature(source.captures).parameters


def count_captures(source: str | Path) -> int | None:
    """How many captures a source holds when it knows without reading them (for progress bars)."""
    captures = open_captures(source)
    try:
        return len(captures)  # type: ignore[arg-type]
    except TypeError:
        return None
    finally:
        close_source(captures)
