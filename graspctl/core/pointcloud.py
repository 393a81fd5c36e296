"""Unorganised point clouds as the readers deliver them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class PointCloud:
    """Points (N, 3) in metres, with optional colours (N, 3 uint8), normals (N, 3) and other per-point fields.

    `fields` keeps what a sensor records beyond geometry (intensity, ring, time...) under its own name.
    """

    points: np.ndarray
    colors: np.ndarray | None = None
    normals: np.ndarray | None = None
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    frame_id: str = ""
    stamp_ns: int = 0
    grid: tuple[int, int] | None = (
        None  # (width, height) of an organised cloud: point k is pixel k, row-major
    )

    def __post_init__(self) -> None:
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ValueError(f"points must be Nx3, got {self.points.shape}")
        n = len(self.points)
        for name, values in (("colors", self.colors), ("normals", self.normals), *self.fields.items()):
            if values is not None and len(values) != n:
                raise ValueError(f"{name} has {len(values)} rows for {n} points")
        if self.grid is not None and self.grid[0] * self.grid[1] != n:
            raise ValueError(
                f"a {self.grid[0]}x{self.grid[1]} grid needs {self.grid[0] * self.grid[1]} points, not {n}"
            )

    def __len__(self) -> int:
        return len(self.points)

    def to_open3d(self) -> Any:
        """An `open3d.geometry.PointCloud` with points, colours and normals (float64 copies)."""
        import open3d as o3d

        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points.astype(np.float64)))
        if self.colors is not None:
            cloud.colors = o3d.utility.Vector3dVector(self.colors.astype(np.float64) / 255.0)
        if self.normals is not None:
            cloud.normals = o3d.utility.Vector3dVector(self.normals.astype(np.float64))
        return cloud


def pack_rgb(colors: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colours to PCL's packed float32 `rgb` field (bits 0x00RRGGBB)."""
    rgb = colors.astype(np.uint32)
    return ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).view(np.float32)


def unpack_rgb(packed: np.ndarray) -> np.ndarray:
    """A packed `rgb`/`rgba` field (float32 or uint32, any byte order) to (N, 3) uint8 colours."""
    value = np.ascontiguousarray(packed).astype(packed.dtype.newbyteorder("=")).view(np.uint32)
    return np.stack([(value >> 16) & 255, (value >> 8) & 255, value & 255], axis=1).astype(np.uint8)
