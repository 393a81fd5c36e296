"""`failures.json`: the captures or view sets a batch could not process, beside its outputs."""

from __future__ import annotations

import json
from pathlib import Path

from graspctl.errors import InputError
from graspctl.io.atomic import write_text_atomic
from graspctl.io.jsonfile import read_json_object

FAILURES_FILE = "failures.json"
FAILURES_SCHEMA = "graspctl.failures/1"


def write_failures(folder: str | Path, failed: list[tuple[str, str]]) -> Path | None:
    """`failures.json` in `folder` naming each (capture id, reason) that failed (removed when none
    did), so that evaluation counts them instead of silently scoring the rest."""
    path = Path(folder) / FAILURES_FILE
    if not failed:
        path.unlink(missing_ok=True)
        return None
    data = {"schema": FAILURES_SCHEMA, "failures": [{"capture": c, "reason": r} for c, r in failed]}
    write_text_atomic(path, json.dumps(data, indent=1) + "\n")
    return path


def read_failures(folder: str | Path) -> dict[str, str]:
    """Capture id -> reason from a folder's `failures.json` (empty when there is none)."""
    path = Path(folder) / FAILURES_FILE
    if not path.exists():
        return {}
    data = read_json_object(path, FAILURES_SCHEMA)
    try:
        return {str(f["capture"]): str(f["reason"]) for f in data["failures"]}
    except (KeyError, TypeError):
        raise InputError(path, "failures must be a list of {capture, reason}") from None
