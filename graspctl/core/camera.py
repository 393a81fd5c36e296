"""Pinhole camera intrinsics and the projections every stage shares."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole model of the colour camera; depth is registered to it.

    `K` is the 3x3 matrix (ROS `CameraInfo.k` reshaped row-major); `distortion` may be all zeros.
    """

    width: int
    height: int
    K: np.ndarray
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float).reshape(3, 3)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "distortion", np.asarray(self.distortion, dtype=float).ravel())
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.isfinite(K).all():
            raise ValueError("focal lengths in K must be positive and finite")

    @classmethod
    def from_focal(
        cls, width: int, height: int, fx: float, fy: float, cx: float, cy: float
    ) -> CameraIntrinsics:
        return cls(width, height, np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=float))

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    def project(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) to pixel coordinates (N, 2), column first; undistorted model."""
        points = np.asarray(points, dtype=float)
        z = points[:, 2]
        return np.stack([self.fx * points[:, 0] / z + self.cx, self.fy * points[:, 1] / z + self.cy], axis=1)

    def in_image(self, pixels: np.ndarray) -> np.ndarray:
        """Which integer pixels (n, 2) as (column, row) lie inside the image: (n,) bool."""
        cols, rows = pixels[:, 0], pixels[:, 1]
        return (cols >= 0) & (cols < self.width) & (rows >= 0) & (rows < self.height)

    def backproject(self, depth: np.ndarray) -> np.ndarray:
        """Depth image (H, W) in metres to camera-frame points (H, W, 3); NaN depth gives NaN points."""
        rows, cols = np.indices(depth.shape, dtype=np.float32)
        x = (cols - self.cx) / self.fx * depth
        y = (rows - self.cy) / self.fy * depth
        return np.stack([x, y, depth], axis=-1)

    def same_as(self, other: CameraIntrinsics, tol: float = 1e-9) -> bool:
        return (
            self.width == other.width
            and self.height == other.height
            and np.allclose(self.K, other.K, atol=tol)
            and np.allclose(_padded(self.distortion), _padded(other.distortion), atol=tol)
        )

    def to_dict(self) -> dict:
        return {
            "width": self.width,
            "height": self.height,
            "K": self.K.tolist(),
            "distortion": self.distortion.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> CameraIntrinsics:
        return cls(
            int(data["width"]),
            int(data["height"]),
            np.asarray(data["K"], dtype=float),
            np.asarray(data.get("distortion", np.zeros(5)), dtype=float),
        )


def _padded(values: np.ndarray, size: int = 8) -> np.ndarray:
    out = np.zeros(max(size, values.size))
    out[: values.size] = values
    return out


def facing_normals(
    along_cols: np.ndarray, along_rows: np.ndarray, points: np.ndarray, eps: float = 0.0
) -> np.ndarray:
    """Unit surface normals (h, w, 3) of an image's point grid, turned to face the camera at the
    origin: the cross product of the surface's tangents along the image's columns and rows
    `along_cols`, `along_rows` (h, w, 3), normalised (the length plus `eps`), flipped where it points
    away from the camera as seen from `points` (h, w, 3). NaN where a tangent is unknown, and where a
    zero-length normal meets `eps` = 0."""
    (ux, uy, uz), (vx, vy, vz) = np.moveaxis(along_cols, -1, 0), np.moveaxis(along_rows, -1, 0)
    normals = np.stack([uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx], axis=-1)
    nx, ny, nz = np.moveaxis(normals, -1, 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        normals /= (np.sqrt(nx * nx + ny * ny + nz * nz) + eps)[..., None]
        away = np.einsum("hwk,hwk->hw", normals, points) > 0
    np.negative(normals, out=normals, where=away[..., None])
    return normals
