"""Dex-Net (gqcnn) example clutter: `depth_i.npy` (float metres, HxWx1), `color_i.png`, `segmask_i.png`,
with the camera in `<name>.intr` (autolab_core JSON) and its pose in `<name>.tf` (from-frame, to-frame,
translation, three rotation rows)."""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.cuboid import Cuboid
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.core.transforms import is_rigid, make_transform
from graspctl.errors import InputError
from graspctl.io import image_codec
from graspctl.io.source_base import FileFrameSource


def is_dexnet(path: Path) -> bool:
    return path.is_dir() and any(path.glob("*.intr")) and any(path.glob("depth_*.npy"))


def read_intr(path: Path) -> CameraIntrinsics:
    try:
        data = json.loads(path.read_text())
        return CameraIntrinsics.from_focal(
            int(data["_width"]), int(data["_height"]), data["_fx"], data["_fy"], data["_cx"], data["_cy"]
        )
    except (OSError, KeyError, ValueError) as err:
        raise InputError(path, f"not an autolab_core intrinsics file ({err})") from None


def read_rigid_transform(path: Path) -> np.ndarray:
    """autolab_core RigidTransform text: maps from-frame points to to-frame points."""
    try:
        lines = [line.split() for line in path.read_text().splitlines() if line.strip()]
        translation = np.array(lines[2], dtype=float)
        rotation = np.array(lines[3:6], dtype=float)
    except (OSError, IndexError, ValueError) as err:
        raise InputError(path, f"not an autolab_core transform file ({err})") from None
    transform = make_transform(rotation, translation)
    if not is_rigid(transform, tol=1e-3):
        raise InputError(path, "the rotation is not orthonormal")
    return transform


MIN_OBJECT_PIXELS = 50  # smaller foreground specks are mask noise, not objects


def foreground_objects(
    foreground: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics
) -> tuple[np.ndarray, SceneLabels]:
    """Each connected region of a foreground mask (H, W) bool as one labelled object known by its
    measured points (ground truth of kind "points"): the instance ids (H, W) uint8 (0 background, k for
    the k-th region of at least `MIN_OBJECT_PIXELS`) and the labels."""
    count, components = cv2.connectedComponents(foreground.astype(np.uint8), connectivity=8)
    points = intrinsics.backproject(depth)
    instances = np.zeros(foreground.shape, np.uint8)
    objects: list[ObjectLabel] = []
    for component in range(1, count):
        region = (components == component) & np.isfinite(depth)
        if region.sum() < MIN_OBJECT_PIXELS:
            continue
        instance = len(objects) + 1
        instances[components == component] = instance
        surface = points[region].astype(float)
        objects.append(
            ObjectLabel(
                object_id=str(instance),
                class_name="unknown",
                pose=np.eye(4),
                cuboid=Cuboid.from_points(surface),
                instance_id=instance,
                points=surface,
                points_partial=True,
            )
        )
    return instances, SceneLabels(objects)


class DexNetSource(FileFrameSource):
    format = "dexnet"

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        intr = sorted(self.path.glob("*.intr"))[0]
        self.intrinsics = read_intr(intr)
        tf_path = intr.with_suffix(".tf")
        self.T_world_camera = read_rigid_transform(tf_path) if tf_path.exists() else None
        pattern = re.compile(r"depth_(\d+)\.npy$")
        self.indices = sorted(
            int(m.group(1)) for p in self.path.glob("depth_*.npy") if (m := pattern.match(p.name))
        )

    def frames(self) -> list[tuple[str, Callable[[], Capture]]]:
        return [(f"{frame}", partial(self.read, index, frame)) for index, frame in enumerate(self.indices)]

    def read(self, index: int, frame: int) -> Capture:
        depth_path = self.path / f"depth_{frame}.npy"
        depth = read_depth_npy(depth_path)
        color = image_codec.load_image(self.path / f"color_{frame}.png", cv2.IMREAD_COLOR)
        mask_path = self.path / f"segmask_{frame}.png"
        mask = image_codec.load_image(mask_path, cv2.IMREAD_GRAYSCALE) if mask_path.exists() else None
        if color.shape[:2] != depth.shape or (mask is not None and mask.shape != depth.shape):
            raise InputError(depth_path, f"depth is {depth.shape[1]}x{depth.shape[0]}, colour or mask is not")
        instances, labels = None, None
        if mask is not None:
            instances, labels = foreground_objects(mask > 0, depth, self.intrinsics)
        return Capture(
            id=f"{frame}",
            stamp_ns=index,
            color=np.ascontiguousarray(color[:, :, ::-1]),
            depth=depth,
            intrinsics=self.intrinsics,
            T_world_camera=self.T_world_camera,
            instance_mask=instances,
            labels=labels,
            source_path=str(self.path),
            source_index=index,
        )


MAX_DEPTH_M = 20.0  # no RGB-D sensor of a grasping cell measures beyond this: larger values are not metres


def read_depth_npy(path: Path) -> np.ndarray:
    """(H, W) float32 metres from a Dex-Net depth file: float arrays are metres, integer arrays whole
    millimetres (as a 16UC1 or int32 export writes them); anything else is refused."""
    try:
        raw = np.squeeze(np.load(path, allow_pickle=False))
    except (OSError, ValueError, EOFError) as err:
        raise InputError(path, f"not a readable .npy array ({err})") from None
    if raw.ndim != 2:
        raise InputError(path, f"depth must be a 2-D image, got shape {raw.shape}")
    if np.issubdtype(raw.dtype, np.integer):
        depth = image_codec.to_depth_metres(raw, 0.001)
    elif np.issubdtype(raw.dtype, np.floating):
        depth = image_codec.to_depth_metres(raw.astype(np.float32), 1.0)
    else:
        raise InputError(path, f"depth of dtype {raw.dtype} is neither metres nor millimetres")
    if np.isfinite(depth).any() and np.nanmax(depth) > MAX_DEPTH_M:
        raise InputError(
            path, f"depth reaches {np.nanmax(depth):.0f} m: not metres (integer millimetres are read as such)"
        )
    return depth
