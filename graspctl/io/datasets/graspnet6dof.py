"""6-DoF GraspNet demo scenes: a .npy holding a Python 2 pickled dict with `depth` (metres, NaN missing),
`image` (RGB), `intrinsics_matrix` and `smoothed_object_pc` (the object's points, camera frame)."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.pointcloud import PointCloud
from graspctl.errors import InputError
from graspctl.io import image_codec


@dataclass
class GraspNetScene:
    capture: Capture
    object_cloud: PointCloud


def load_scene(path: Path, index: int = 0) -> GraspNetScene:
    path = Path(path)
    try:
        with warnings.catch_warnings():  # the Python 2 pickle names numpy.core, which numpy 2 renamed
            warnings.simplefilter("ignore", DeprecationWarning)
            data = np.load(path, allow_pickle=True, encoding="latin1").item()
        depth = np.asarray(data["depth"], dtype=np.float32)
        image = np.asarray(data["image"], dtype=np.uint8)
        K = np.asarray(data["intrinsics_matrix"], dtype=float)
        object_points = np.asarray(data["smoothed_object_pc"], dtype=np.float32)
    except (OSError, ValueError, KeyError, AttributeError, TypeError) as err:
        raise InputError(path, f"not a 6-DoF GraspNet scene ({err})") from None
    height, width = depth.shape
    capture = Capture(
        id=path.stem,
        stamp_ns=index,
        color=image,
        depth=image_codec.to_depth_metres(depth, 1.0),
        intrinsics=CameraIntrinsics(width, height, K),
        source_path=str(path),
        source_index=index,
    )
    return GraspNetScene(capture, PointCloud(object_points, frame_id="camera"))


def is_graspnet_file(path: Path) -> bool:
    if path.suffix != ".npy" or not path.is_file():
        return False
    with path.open("rb") as stream:
        head = stream.read(128)
    return b"'descr': '|O'" in head


class GraspNetSource:
    """One scene file, or every scene file of a folder."""

    format = "6dof-graspnet"

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.files = (
            [self.path]
            if self.path.is_file()
            else sorted(p for p in self.path.glob("*.npy") if is_graspnet_file(p))
        )

    def __len__(self) -> int:
        return len(self.files)

    def scenes(self) -> Iterator[GraspNetScene]:
        for index, path in enumerate(self.files):
            yield load_scene(path, index)

    def captures(self) -> Iterator[Capture]:
        for scene in self.scenes():
            yield scene.capture
