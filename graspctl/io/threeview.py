"""Three-view object sets: `NAME_0.pcd`, `NAME_1.pcd`, `NAME_2.pcd` and `NAME_tf.txt`.

The tf file holds three stacked 4x4 matrices; matrix i maps view i into a common reference frame
(`p_ref = T_i p_i`), which is the optical frame of the view whose matrix is the identity.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspctl.core.pointcloud import PointCloud
from graspctl.core.transforms import is_rigid
from graspctl.errors import InputError
from graspctl.io.pointcloud_files import read_pcd, read_pcd_header

_TF_SUFFIX = "_tf.txt"


@dataclass
class ThreeViewSet:
    name: str
    views: list[PointCloud]
    T_ref_view: np.ndarray  # (n_views, 4, 4)

    @property
    def reference_view(self) -> int:
        """The view whose transform is closest to the identity (the frame the others are mapped into)."""
        return int(np.argmin([np.linalg.norm(t - np.eye(4)) for t in self.T_ref_view]))


def find_sets(folder: Path) -> list[str]:
    """Names of the complete sets in a folder."""
    names = []
    for tf_file in sorted(folder.glob(f"*{_TF_SUFFIX}")):
        name = tf_file.name[: -len(_TF_SUFFIX)]
        if view_paths(folder, name):
            names.append(name)
    return names


def sets_without_tf(folder: Path) -> list[str]:
    """Names of sets whose views (`NAME_0.pcd`, ...) are in the folder but whose `NAME_tf.txt` is not."""
    pattern = re.compile(r"^(.+)_(\d+)\.pcd$")
    names = {m.group(1) for p in folder.glob("*_*.pcd") if (m := pattern.match(p.name))}
    return sorted(n for n in names if not (folder / f"{n}{_TF_SUFFIX}").exists())


def view_paths(folder: Path, name: str) -> list[Path]:
    pattern = re.compile(rf"{re.escape(name)}_(\d+)\.pcd$")
    found = sorted(
        ((int(m.group(1)), p) for p in folder.glob(f"{name}_*.pcd") if (m := pattern.match(p.name))),
    )
    return [p for _, p in found]


def read_tf_file(path: Path, views: int) -> np.ndarray:
    try:
        values = np.loadtxt(path, dtype=float, ndmin=2)
    except (OSError, ValueError) as err:
        raise InputError(path, f"not a matrix file ({err})") from None
    if values.shape != (4 * views, 4):
        raise InputError(
            path,
            f"expected {views} stacked 4x4 matrices ({4 * views}x4), got {values.shape[0]}x{values.shape[1]}",
        )
    transforms = values.reshape(views, 4, 4)
    for i, transform in enumerate(transforms):
        if not is_rigid(transform, tol=1e-3):
            raise InputError(path, f"matrix {i} is not a rigid transform")
    return transforms


def read_three_view(folder: str | Path, name: str, headers_only: bool = False) -> ThreeViewSet:
    folder = Path(folder)
    paths = view_paths(folder, name)
    if not paths:
        raise InputError(folder / f"{name}_0.pcd", "no views of this set")
    transforms = read_tf_file(folder / f"{name}{_TF_SUFFIX}", len(paths))
    if headers_only:
        views = [PointCloud(np.zeros((read_pcd_header(p).points, 3), np.float32)) for p in paths]
    else:
        views = [read_pcd(p) for p in paths]
    return ThreeViewSet(name, views, transforms)
