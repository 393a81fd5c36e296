"""GraspNet-1Billion frames, in the dataset's own tree or as one flattened frame.

The tree: `scenes/scene_NNNN/<camera>/{rgb,depth,label,meta}/NNNN.{png,png,png,mat}` (any folder of
it: the root, `scenes/`, a scene or one camera). The flattened frame (the baseline's example data):
`color.png`, `depth.png`, `meta.mat` and optionally `workspace_mask.png` in one folder.

`meta.mat` holds `intrinsic_matrix` (3x3), `factor_depth` (depth = value / factor metres), and the
labelled objects' `poses` (3, 4, N) object to camera with their `cls_indexes` (GraspNet's object
numbers). The object models are not part of the frames, so the labels carry poses only; where the tree
has `label/NNNN.png` (each pixel the object number, 0 none), each object is also known by its measured
points (ground truth of kind "points", seen from the camera only). `workspace_mask.png` becomes the
capture's workspace: every stage keeps to it.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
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

FLAT_FILES = ("color.png", "depth.png", "meta.mat")
WORKSPACE_FILE = "workspace_mask.png"
MIN_OBJECT_PIXELS = 50  # fewer labelled pixels than this give no object points
_FRAME = re.compile(r"^(\d{4})\.png$")


@dataclass(frozen=True)
class FrameFiles:
    """Where one frame's files are; `label` and `workspace` may be absent."""

    id: str
    color: Path
    depth: Path
    meta: Path
    label: Path | None
    workspace: Path | None


def is_graspnet1b(path: Path) -> bool:
    return path.is_dir() and (all((path / f).is_file() for f in FLAT_FILES) or bool(_tree_cameras(path)))


def _tree_cameras(path: Path) -> list[Path]:
    """Camera folders (holding rgb/, depth/ and meta/) at or below `path` in the dataset's tree."""

    def is_camera(folder: Path) -> bool:
        return all((folder / sub).is_dir() for sub in ("rgb", "depth", "meta"))

    if is_camera(path):
        return [path]
    found = [p for p in sorted(path.iterdir()) if p.is_dir() and is_camera(p)]  # a scene folder
    if not found:
        scenes = path / "scenes" if (path / "scenes").is_dir() else path
        found = [
            c
            for s in sorted(scenes.glob("scene_*"))
            if s.is_dir()
            for c in sorted(s.iterdir())
            if is_camera(c)
        ]
    return found


def _frames(path: Path) -> list[FrameFiles]:
    if all((path / f).is_file() for f in FLAT_FILES):
        workspace = path / WORKSPACE_FILE
        return [
            FrameFiles(
                path.name,
                path / "color.png",
                path / "depth.png",
                path / "meta.mat",
                None,
                workspace if workspace.is_file() else None,
            )
        ]
    frames = []
    for camera in _tree_cameras(path):
        scene = camera.parent.name
        for color in sorted(camera.glob("rgb/*.png")):
            match = _FRAME.match(color.name)
            if not match:
                continue
            number = match.group(1)
            label = camera / "label" / color.name
            frames.append(
                FrameFiles(
                    f"{scene}-{camera.name}-{number}",
                    color,
                    camera / "depth" / color.name,
                    camera / "meta" / f"{number}.mat",
                    label if label.is_file() else None,
                    None,
                )
            )
    return frames


def _read_meta(path: Path) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """(K (3, 3), factor_depth, poses (N, 4, 4), class numbers (N,)) from a frame's meta.mat."""
    from scipy.io import loadmat

    try:
        meta = loadmat(str(path))
        K = np.asarray(meta["intrinsic_matrix"], dtype=float)
        factor = float(np.asarray(meta["factor_depth"]).ravel()[0])
        classes = np.asarray(meta.get("cls_indexes", np.zeros((1, 0))), dtype=int).ravel()
        raw = np.asarray(meta.get("poses", np.zeros((3, 4, 0))), dtype=float)
    except (OSError, KeyError, ValueError, TypeError, IndexError, NotImplementedError) as err:
        raise InputError(path, f"not a GraspNet meta file ({type(err).__name__}: {err})") from None
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(path, "intrinsic_matrix must be a finite 3x3 matrix with positive focal lengths")
    if not (np.isfinite(factor) and factor > 0):
        raise InputError(path, f"factor_depth must be positive, not {factor}")
    if raw.ndim == 2:
        raw = raw[:, :, None]
    if raw.shape[:2] != (3, 4) or raw.shape[2] != len(classes):
        raise InputError(path, f"poses of shape {raw.shape} do not match {len(classes)} cls_indexes")
    poses = (
        np.stack([make_transform(raw[:, :3, i], raw[:, 3, i]) for i in range(raw.shape[2])])
        if len(classes)
        else np.zeros((0, 4, 4))
    )
    if not all(is_rigid(p, tol=1e-3) for p in poses):
        raise InputError(path, "a pose's rotation is not orthonormal")
    return K, factor, poses, classes


def read_frame(frame: FrameFiles, index: int) -> Capture:
    K, factor, poses, classes = _read_meta(frame.meta)
    color = image_codec.load_image(frame.color, cv2.IMREAD_COLOR, "colour image")
    raw = image_codec.load_image(frame.depth, cv2.IMREAD_UNCHANGED, "depth image")
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise InputError(frame.depth, f"depth must be single-channel 16-bit, got {raw.dtype} {raw.shape}")
    if color.shape[:2] != raw.shape:
        raise InputError(frame.depth, f"depth {raw.shape[1]}x{raw.shape[0]} does not match the colour image")
    height, width = raw.shape
    intrinsics = CameraIntrinsics(width, height, K)
    depth = image_codec.to_depth_metres(raw, 1.0 / factor)
    workspace = None
    if frame.workspace is not None:
        workspace = image_codec.load_image(frame.workspace, cv2.IMREAD_GRAYSCALE, "workspace mask") > 0
        if workspace.shape != raw.shape:
            raise InputError(frame.workspace, "workspace mask does not match the images' size")
    label = None
    if frame.label is not None:
        label = image_codec.load_image(frame.label, cv2.IMREAD_UNCHANGED, "label image")
        if label.shape != raw.shape:
            raise InputError(frame.label, "label image does not match the images' size")
    points = intrinsics.backproject(depth) if label is not None else None
    objects = []
    for i, (number, pose) in enumerate(zip(classes, poses, strict=True)):
        surface = None
        if label is not None and points is not None:
            pixels = (label == number) & np.isfinite(depth)
            surface = points[pixels].astype(float) if pixels.sum() >= MIN_OBJECT_PIXELS else None
        objects.append(
            ObjectLabel(
                object_id=f"{i}:graspnet_{number:03d}",
                class_name=f"graspnet_{number:03d}",
                pose=pose,
                cuboid=None if surface is None else Cuboid.from_points(surface),
                instance_id=int(number),
                # the measured points are camera-frame: as object-frame points they take the pose's inverse
                points=None if surface is None else (surface - pose[:3, 3]) @ pose[:3, :3],
                points_partial=surface is not None,
            )
        )
    return Capture(
        id=frame.id,
        stamp_ns=index,
        color=np.ascontiguousarray(color[:, :, ::-1]),
        depth=depth,
        intrinsics=intrinsics,
        instance_mask=label,
        labels=SceneLabels(objects, extras={"factor_depth": factor}),
        source_path=str(frame.color.parent),
        source_index=index,
        workspace_mask=workspace,
    )


class GraspNet1BillionSource(FileFrameSource):
    """Every frame of a GraspNet-1Billion tree (or the one flattened frame) in scene, camera, frame order."""

    format = "graspnet-1billion"

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.frame_files = _frames(self.path)

    def frames(self) -> list[tuple[str, Callable[[], Capture]]]:
        return [(frame.id, partial(read_frame, frame, index)) for index, frame in enumerate(self.frame_files)]
