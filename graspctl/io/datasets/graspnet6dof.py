"""6-DoF GraspNet demo scenes: a .npy holding a Python 2 pickled dict with `depth` (metres, NaN missing),
`image` (RGB), `intrinsics_matrix` and `smoothed_object_pc` (the object's points, camera frame)."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.cuboid import Cuboid
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.core.pointcloud import PointCloud
from graspctl.errors import InputError
from graspctl.io import image_codec
from graspctl.io.names import check_name
from graspctl.io.safe_pickle import load_object_npy
from graspctl.io.source_base import FileFrameSource


@dataclass
class GraspNetScene:
    capture: Capture
    object_cloud: PointCloud


def load_scene(path: Path, index: int = 0) -> GraspNetScene:
    path = Path(path)
    with warnings.catch_warnings():  # the Python 2 pickle names numpy.core, which numpy 2 renamed
        warnings.simplefilter("ignore", DeprecationWarning)
        data = load_object_npy(path)
    if not isinstance(data, dict):
        raise InputError(path, "not a 6-DoF GraspNet scene (the pickle holds no dict)")
    try:
        depth = np.asarray(data["depth"], dtype=np.float32)
        image = np.asarray(data["image"], dtype=np.uint8)
        K = np.asarray(data["intrinsics_matrix"], dtype=float)
        object_points = np.asarray(data["smoothed_object_pc"], dtype=np.float32)
    except (OSError, ValueError, KeyError, AttributeError, TypeError) as err:
        raise InputError(path, f"not a 6-DoF GraspNet scene ({err})") from None
    if depth.ndim != 2 or min(depth.shape) < 1:
        raise InputError(path, f"depth must be an (H, W) image, found shape {depth.shape}")
    height, width = depth.shape
    intrinsics = CameraIntrinsics(width, height, K)
    if image.shape != (height, width, 3):
        raise InputError(path, f"image of shape {image.shape} does not match the depth's {(height, width)}")
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(path, "intrinsics_matrix must be a finite 3x3 matrix with positive focal lengths")
    if object_points.ndim != 2 or object_points.shape[1] != 3:
        raise InputError(path, f"smoothed_object_pc must be (n, 3), found shape {object_points.shape}")
    object_points = object_points[np.isfinite(object_points).all(axis=1)]
    if len(object_points) < 4:
        raise InputError(path, "smoothed_object_pc holds fewer than 4 finite points")
    mask = object_mask(object_points, intrinsics)
    label = ObjectLabel(
        object_id=f"0:{path.stem}",
        class_name=path.stem,
        pose=np.eye(4),
        cuboid=Cuboid.from_points(object_points),
        instance_id=1,
        points=object_points.astype(float),
        points_partial=True,
    )
    capture = Capture(
        id=check_name(path.stem, path),
        stamp_ns=index,
        color=image,
        depth=image_codec.to_depth_metres(depth, 1.0),
        intrinsics=intrinsics,
        instance_mask=mask.astype(np.uint8),
        labels=SceneLabels([label]),
        source_path=str(path),
        source_index=index,
    )
    return GraspNetScene(capture, PointCloud(object_points, frame_id="camera"))


def object_mask(points: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """The pixels (H, W) bool the object's camera-frame points (n, 3) project to, closed over the
    one-pixel gaps between them."""
    with np.errstate(invalid="ignore", divide="ignore"):
        pixels = np.rint(intrinsics.project(points)).astype(int)
    inside = intrinsics.in_image(pixels)
    mask = np.zeros((intrinsics.height, intrinsics.width), np.uint8)
    mask[pixels[inside, 1], pixels[inside, 0]] = 1
    return cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)


def is_graspnet_file(path: Path) -> bool:
    if path.suffix != ".npy" or not path.is_file():
        return False
    with path.open("rb") as stream:
        head = stream.read(128)
    return b"'descr': '|O'" in head


class GraspNetSource(FileFrameSource):
    """One scene file, or every scene file of a folder."""

    format = "6dof-graspnet"

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.files = (
            [self.path]
            if self.path.is_file()
            else sorted(p for p in self.path.glob("*.npy") if is_graspnet_file(p))
        )

    def frames(self) -> list[tuple[str, Callable[[], Capture]]]:
        return [(path.stem, partial(_scene_capture, path, index)) for index, path in enumerate(self.files)]

    def scenes(self) -> Iterator[GraspNetScene]:
        for index, path in enumerate(self.files):
            yield load_scene(path, index)


def _scene_capture(path: Path, index: int) -> Capture:
    return load_scene(path, index).capture
