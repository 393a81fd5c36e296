"""Scene labels on disk (`graspctl.labels/1`)."""

from __future__ import annotations

import json
from pathlib import Path

from graspctl.core.labels import SceneLabels
from graspctl.errors import InputError
from graspctl.io.atomic import write_text_atomic

SCHEMA = "graspctl.labels/1"


def write_labels(path: str | Path, labels: SceneLabels) -> None:
    write_text_atomic(path, json.dumps({"schema": SCHEMA} | labels.to_dict(), indent=1) + "\n")


def read_labels(path: str | Path) -> SceneLabels:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(path, f"not a readable labels file ({err})") from None
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise InputError(
            path, f"unknown labels schema {data.get('schema') if isinstance(data, dict) else None!r}"
        )
    try:
        return SceneLabels.from_dict(data)
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(path, f"bad labels ({err})") from None
