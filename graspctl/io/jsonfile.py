"""Reading JSON inputs with errors that name the file."""

from __future__ import annotations

import json
from pathlib import Path

from graspctl.errors import InputError


def read_json_object(path: str | Path, schema: str | None = None) -> dict:
    """The JSON object in `path`; InputError when the file is missing, unreadable, not an object, or
    (when `schema` is given) of another schema version."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(path, f"not a readable JSON file ({err})") from None
    if not isinstance(data, dict):
        raise InputError(path, "expected a JSON object")
    if schema is not None and data.get("schema") != schema:
        raise InputError(path, f"unknown schema {data.get('schema')!r}; this graspctl reads {schema!r}")
    return data
