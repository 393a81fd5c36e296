"""What produced an output file: the request recorded in it, so that `--resume` keeps only outputs that
the same request would write again.

A request record is a JSON object of the parts that decide an output (stage, planner, gripper, options,
inputs, graspctl's version) plus `key`, a digest of them all; two records match when their keys do.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from graspctl import __version__

KEY = "key"


def _plain(value: Any) -> Any:
    """`value` as JSON types (paths, numpy values and other objects by their text)."""
    return json.loads(json.dumps(value, sort_keys=True, default=str))


def request_record(**parts: Any) -> dict[str, Any]:
    """The record of a request made of `parts` (each JSON-able, or turned into text), with its key."""
    record = _plain(parts) | {"graspctl": __version__}
    record[KEY] = hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()[:16]
    return record


def same_request(recorded: dict[str, Any] | None, expected: dict[str, Any]) -> bool:
    """Whether an output's recorded request (None for files written before requests were recorded) is
    the expected one."""
    return isinstance(recorded, dict) and recorded.get(KEY) == expected[KEY]
