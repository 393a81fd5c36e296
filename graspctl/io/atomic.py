"""Atomic output: a reader never sees a half-written file, and a failed write leaves the old one."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure

from graspctl.errors import InputError, OutputError

# what a full disk, a quota, a size limit or a read-only folder make a write fail with
WRITE_ERRORS = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM}


def output_folder(path: str | Path) -> Path:
    """Make the output folder `path` (and the folders above it), refusing with an `InputError` when a
    file stands where one of them should be."""
    path = Path(path)
    for part in (path, *path.parents):
        if part.exists():
            if not part.is_dir():
                raise InputError(part, "is a file, so it cannot be (or hold) the output folder")
            break
    path.mkdir(parents=True, exist_ok=True)
    return path


@contextlib.contextmanager
def atomic_path(destination: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `destination`; on success it replaces `destination` in one rename.

    Works for files and for directories (ROS 2 bags, capture folders). On error the temporary is removed.
    """
    destination = Path(destination)
    output_folder(destination.parent)
    try:
        tmp_dir = Path(tempfile.mkdtemp(prefix=f".{destination.name}.", dir=destination.parent))
    except OSError as err:
        raise OutputError(destination, f"cannot be written ({err.strerror or err})") from None
    tmp = tmp_dir / destination.name
    try:
        try:
            yield tmp
        except OutputError as err:  # named by where it was going, not by the temporary it was in
            if err.path == tmp or tmp in err.path.parents:
                raise OutputError(destination / err.path.relative_to(tmp), err.problem) from None
            raise
        except OSError as err:
            if err.errno not in WRITE_ERRORS:
                raise
            raise OutputError(destination, f"cannot be written ({err.strerror or err})") from None
        if tmp.is_dir() and destination.exists() and not destination.is_dir():
            raise InputError(destination, "is a file, so a folder cannot be written in its place")
        if destination.is_dir() and not destination.is_symlink():
            old = tmp_dir / (destination.name + ".old")
            destination.rename(old)
            tmp.rename(destination)
        else:
            os.replace(tmp, destination)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)


def write_text_atomic(destination: str | Path, text: str) -> None:
    with atomic_path(destination) as tmp:
        tmp.write_text(text)


def write_bytes_atomic(destination: str | Path, data: bytes) -> None:
    with atomic_path(destination) as tmp:
        tmp.write_bytes(data)


def save_figure_atomic(figure: Figure, destination: str | Path, dpi: int = 90) -> Path:
    """A matplotlib figure written as PNG through a temporary file, then closed."""
    import matplotlib.pyplot as plt

    figure.tight_layout()
    path = Path(destination)
    with atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=dpi, format="png")
    plt.close(figure)
    return path
