"""The folder where computed models are kept between runs (hand models, convex decompositions, pose
models), and the reading and writing of its entries: arrays in an `.npz` file, written atomically and
read with pickles off. An entry that is missing or damaged reads as None, and the caller computes it
again; one that cannot be written (a read-only cache folder) only costs that computation next time."""

from __future__ import annotations

import os
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from graspctl.errors import InputError


def cache_folder() -> Path:
    """`$GRASPCTL_CACHE`, else ~/.cache/graspctl."""
    return Path(os.environ.get("GRASPCTL_CACHE") or Path.home() / ".cache" / "graspctl")


def read_entry(path: Path, names: Iterable[str]) -> dict[str, np.ndarray] | None:
    """The named arrays of the cache entry at `path`, or None when it is missing, damaged or lacks one."""
    if not path.is_file():
        return None
    try:
        with np.load(path) as data:
            return {name: np.asarray(data[name]) for name in names}
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
        return None


def write_entry(path: Path, arrays: Mapping[str, Any]) -> None:
    """Keep `arrays` as the cache entry at `path` (atomically); best effort."""
    from graspctl.io.atomic import atomic_path

    try:
        with atomic_path(path) as temporary, open(temporary, "wb") as handle:
            np.savez(handle, **arrays)
    except (OSError, InputError):  # InputError: a file where a folder should be, or unwritable
        pass
