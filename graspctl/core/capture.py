"""One RGB-D frame with everything a stage needs to interpret it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.labels import SceneLabels


@dataclass
class Capture:
    """A registered colour + depth pair.

    `depth` is float32 metres with NaN where the sensor gave no reading; readers convert every source
    encoding to this so that no later stage deals with depth scales. `T_world_camera` maps camera-frame
    points into a world frame whose z axis is up, when the source knows one. `workspace_mask` (H, W)
    bool is the region where objects may be, when the recording declares one (GraspNet-1Billion's
    `workspace_mask.png`): an input, not ground truth, so every stage keeps to it.
    """

    id: str
    stamp_ns: int
    color: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    T_world_camera: np.ndarray | None = None
    metallic_mask: np.ndarray | None = None
    instance_mask: np.ndarray | None = None
    labels: SceneLabels | None = None
    source_path: str | None = None
    source_index: int = 0
    workspace_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.color.ndim != 3 or self.color.shape[2] != 3 or self.color.dtype != np.uint8:
            raise ValueError(f"colour must be HxWx3 uint8, got {self.color.shape} {self.color.dtype}")
        if self.depth.ndim != 2 or self.depth.dtype != np.float32:
            raise ValueError(f"depth must be HxW float32 metres, got {self.depth.shape} {self.depth.dtype}")
        size = (self.intrinsics.height, self.intrinsics.width)
        if self.color.shape[:2] != self.depth.shape:
            raise ValueError(f"colour is {_size(self.color.shape)} but depth is {_size(self.depth.shape)}")
        if self.depth.shape != size:
            raise ValueError(f"images are {_size(self.depth.shape)} but the intrinsics say {_size(size)}")
        for name in ("metallic_mask", "instance_mask", "workspace_mask"):
            mask = getattr(self, name)
            if mask is not None and mask.shape != self.depth.shape:
                raise ValueError(f"{name} is {_size(mask.shape)} but the images are {_size(size)}")
        if self.T_world_camera is not None:
            self.T_world_camera = np.asarray(self.T_world_camera, dtype=float).reshape(4, 4)

    @property
    def valid_depth(self) -> np.ndarray:
        return np.isfinite(self.depth)

    def depth_range(self) -> tuple[float, float] | None:
        """(min, max) of the valid depth in metres, or None when no pixel is valid."""
        valid = self.depth[self.valid_depth]
        if valid.size == 0:
            return None
        return float(valid.min()), float(valid.max())


def _size(shape: tuple[int, ...]) -> str:
    return f"{shape[1]}x{shape[0]}"
