"""Size limits that keep memory bounded, checked before anything is decoded or allocated."""

from __future__ import annotations

import os
from pathlib import Path

from graspctl.errors import InputError

MAX_PIXELS_VARIABLE = "GRASPCTL_MAX_PIXELS"
DEFAULT_MAX_PIXELS = 2048 * 1536  # 3.1 MP: every sensor graspctl reads today is 1280x720 or smaller


def max_pixels() -> int:
    """The largest image (width x height) graspctl takes: `GRASPCTL_MAX_PIXELS`, else 2048 x 1536. The
    stages' memory grows with the pixel count (about 1 GB at 640x480 for segment), so a larger image
    is refused before any work rather than taking the machine's memory."""
    text = os.environ.get(MAX_PIXELS_VARIABLE)
    if text is None:
        return DEFAULT_MAX_PIXELS
    try:
        value = int(text)
    except ValueError:
        raise InputError(
            Path(MAX_PIXELS_VARIABLE), f"must be a whole number of pixels, not {text!r}"
        ) from None
    if value < 1:
        raise InputError(Path(MAX_PIXELS_VARIABLE), f"must be positive, not {value}")
    return value


def over_limit(width: int, height: int) -> str | None:
    """Why an image of this size is refused, or None when it is within the limit."""
    limit = max_pixels()
    if width * height > limit:
        return f"is {width}x{height}, over the {limit}-pixel limit (set {MAX_PIXELS_VARIABLE} to raise it)"
    return None
