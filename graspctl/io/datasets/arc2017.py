"""The ARC 2017 calibrated bin views: `input-i.color.png`, `input-i.depth.png` (depth / 10000 m),
`camera-i.intrinsics.txt` (3x3 K) and `camera-i.pose.txt` (4x4 camera-to-world), plus the empty-bin
`background-i.*` images, which `background(i)` returns as a capture of its own."""

from __future__ import annotations

import re
from collections.abc import Callable
from functools import partial
from pathlib import Path

import cv2
import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.transforms import is_rigid
from graspctl.errors import InputError
from graspctl.io import image_codec
from graspctl.io.source_base import FileFrameSource

DEPTH_METRES_PER_UNIT = 1e-4


def is_arc_bin(path: Path) -> bool:
    return path.is_dir() and (path / "camera-0.intrinsics.txt").exists()


class ArcBinSource(FileFrameSource):
    format = "arc2017-bin"

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        pattern = re.compile(r"camera-(\d+)\.intrinsics\.txt$")
        self.cameras = sorted(int(m.group(1)) for p in self.path.iterdir() if (m := pattern.match(p.name)))
        bin_file = self.path / "bin-position.txt"
        self.bin_position = np.loadtxt(bin_file) if bin_file.exists() else None

    def frames(self) -> list[tuple[str, Callable[[], Capture]]]:
        return [
            (f"input-{camera}", partial(self._read, "input", camera, index))
            for index, camera in enumerate(self.cameras)
        ]

    def background(self, camera: int) -> Capture:
        return self._read("background", camera, camera)

    def _read(self, kind: str, camera: int, index: int) -> Capture:
        K = _matrix(self.path / f"camera-{camera}.intrinsics.txt", (3, 3))
        pose = _matrix(self.path / f"camera-{camera}.pose.txt", (4, 4))
        if not is_rigid(pose, tol=1e-3):
            raise InputError(self.path / f"camera-{camera}.pose.txt", "not a rigid transform")
        color = image_codec.load_image(
            self.path / f"{kind}-{camera}.color.png", cv2.IMREAD_COLOR, "view image"
        )
        depth = image_codec.load_image(
            self.path / f"{kind}-{camera}.depth.png", cv2.IMREAD_UNCHANGED, "view image"
        )
        if depth.ndim != 2:
            raise InputError(self.path / f"{kind}-{camera}.depth.png", "depth must be a single-channel image")
        height, width = depth.shape
        return Capture(
            id=f"{kind}-{camera}",
            stamp_ns=index,
            color=np.ascontiguousarray(color[:, :, ::-1]),
            depth=image_codec.to_depth_metres(depth, DEPTH_METRES_PER_UNIT),
            intrinsics=CameraIntrinsics(width, height, K),
            T_world_camera=pose,
            source_path=str(self.path),
            source_index=index,
        )


def _matrix(path: Path, shape: tuple[int, int]) -> np.ndarray:
    try:
        values = np.loadtxt(path, dtype=float, ndmin=2)
    except (OSError, ValueError) as err:
        raise InputError(path, f"not a matrix file ({err})") from None
    if values.shape != shape:
        raise InputError(
            path, f"expected a {shape[0]}x{shape[1]} matrix, got {values.shape[0]}x{values.shape[1]}"
        )
    return values
