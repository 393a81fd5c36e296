"""Capture ids, set names and class names turned into file names: the one place where a name that came
from input becomes part of a path, so that no input can make graspctl read or write outside a folder."""

from __future__ import annotations

from pathlib import Path

from graspctl.errors import InputError

MAX_NAME_CHARS = 200  # file systems allow 255 bytes; the suffixes graspctl appends need the rest


def unsafe_reason(name: str) -> str | None:
    """Why `name` cannot be a file name inside a folder, or None when it can.

    Refused: the empty name, `.` and `..`, path separators (`/`, `\\`), control characters (including
    NUL and newlines) and names longer than `MAX_NAME_CHARS`.
    """
    if not isinstance(name, str):
        return f"is a {type(name).__name__}, not a string"
    if not name.strip():
        return "is empty"
    if name in (".", ".."):
        return "names a folder"
    if "/" in name or "\\" in name:
        return "holds a path separator"
    if any(ord(char) < 32 or ord(char) == 127 for char in name):
        return "holds a control character"
    if len(name) > MAX_NAME_CHARS:
        return f"is longer than {MAX_NAME_CHARS} characters"
    return None


def check_name(name: str, source: str | Path, what: str = "capture id") -> str:
    """`name` itself when it is a safe file name; else an `InputError` naming `source` (the file the name
    came from) and the reason."""
    reason = unsafe_reason(name)
    if reason is not None:
        raise InputError(source, f"{what} {name!r} {reason}; it cannot name a file")
    return name


def named_file(folder: str | Path, name: str, suffix: str, what: str = "capture id") -> Path:
    """`folder / (name + suffix)`, refusing a `name` that would leave `folder` (see `unsafe_reason`)."""
    folder = Path(folder)
    check_name(name, folder, what)
    return folder / f"{name}{suffix}"
