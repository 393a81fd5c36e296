"""The folder where computed models are kept between runs (hand models, convex decompositions)."""

from __future__ import annotations

import os
from pathlib import Path


def cache_folder() -> Path:
    """`$GRASPCTL_CACHE`, else ~/.cache/graspctl."""
    return Path(os.environ.get("GRASPCTL_CACHE") or Path.home() / ".cache" / "graspctl")
