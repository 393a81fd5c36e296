"""Scene labels on disk (`graspctl.labels/1`)."""

from __future__ import annotations

import json
from pathlib import Path

from graspctl.core.labels import SceneLabels
from graspctl.errors import InputError
from graspctl.io.atomic import write_text_atomic
from graspctl.io.jsonfile import read_json_object

SCHEMA = "graspctl.labels/1"


def write_labels(path: str | Path, labels: SceneLabels) -> None:
    write_text_atomic(path, json.dumps({"schema": SCHEMA} | labels.to_dict(), indent=1) + "\n")


def read_labels(path: str | Path) -> SceneLabels:
    path = Path(path)
    data = read_json_object(path, SCHEMA)
    try:
        return SceneLabels.from_dict(data)
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(path, f"bad labels ({err})") from None
