"""The interface every capture source has, and the base of the sources that read a capture per file.

A source is opened by `sources.open_captures`, iterated with `captures(skip_failures=...)` and released
with `close()` or a `with` block. With `skip_failures` a capture that cannot be read comes out as a
`CaptureFailure` naming it, in its place, and iteration goes on; without it the first bad capture
raises its `InputError`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Protocol, Self

import cv2

from graspctl.core.capture import Capture
from graspctl.errors import CaptureFailure, InputError


class CaptureSource(Protocol):
    path: Path
    format: str

    def captures(self, skip_failures: bool = False) -> Iterator[Capture | CaptureFailure]: ...

    def close(self) -> None: ...

    def __enter__(self) -> Self: ...

    def __exit__(self, *exc: object) -> None: ...


def every_capture(source: CaptureSource) -> Iterator[Capture]:
    """A source's captures, the first one that cannot be read raising its `InputError` (for callers
    that need them all, such as training and evaluation)."""
    for capture in source.captures():
        if isinstance(capture, CaptureFailure):  # captures() without skip_failures raises instead
            raise capture.error
        yield capture


class FileFrameSource:
    """A source whose captures are read one by one from their own files (dataset layouts).

    Subclasses give `frames()`: (capture id, reader) in order, where the reader raises `InputError` for
    a file it cannot use. A reader that fails in a way its format code did not foresee (a decoder's
    error, an inconsistent size) is reported the same way, naming the source.
    """

    path: Path
    format: str

    def frames(self) -> list[tuple[str, Callable[[], Capture]]]:
        raise NotImplementedError

    def captures(self, skip_failures: bool = False) -> Iterator[Capture | CaptureFailure]:
        for capture_id, read in self.frames():
            try:
                try:
                    capture = read()
                except (ValueError, IndexError, KeyError, OSError, cv2.error) as err:
                    raise InputError(self.path, f"capture {capture_id}: {err}") from None
            except InputError as err:
                if not skip_failures:
                    raise
                yield CaptureFailure(capture_id, err)
                continue
            yield capture

    def __len__(self) -> int:
        return len(self.frames())

    def close(self) -> None:
        """Nothing stays open between frames."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
