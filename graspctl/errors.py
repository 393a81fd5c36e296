"""The one error type that the CLI turns into a one-line message and exit code 2."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """Bad input: a file that is missing, malformed, unsupported or inconsistent.

    Carries the offending path so that every message names the file a user has to look at.
    """

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self) -> tuple:  # crosses process boundaries (worker pools) with both parts
        return (type(self), (self.path, self.problem))


class OutputError(InputError):
    """An output that cannot be written (a full disk, a read-only folder): not one capture's fault, so
    a batch stops at it instead of failing every capture after it."""


class CaptureFailure:
    """Stands in for a capture that could not be read, so that a batch can report it and go on."""

    def __init__(self, capture_id: str, error: InputError) -> None:
        self.capture_id = capture_id
        self.error = error

    def __repr__(self) -> str:
        return f"CaptureFailure({self.capture_id!r}, {self.error})"
