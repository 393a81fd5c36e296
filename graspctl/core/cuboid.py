"""Oriented cuboids: the object model the multimodal planner reasons on.

Corner order (fixed, every producer and consumer relies on it). With the cuboid's own axes
(columns of `rotation`) and half extents h = extents / 2, corner i sits at
`centroid + rotation @ (s * h)` where the signs s are

    0 (-,-,-)  1 (+,-,-)  2 (+,+,-)  3 (-,+,-)
    4 (-,-,+)  5 (+,-,+)  6 (+,+,+)  7 (-,+,+)

so corners 0-3 are the face at -z (counter-clockwise about +z) and 4-7 the face at +z, with
corner i + 4 above corner i. The centroid is the centre of the box.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CORNER_SIGNS = np.array(
    [
        [-1, -1, -1],
        [1, -1, -1],
        [1, 1, -1],
        [-1, 1, -1],
        [-1, -1, 1],
        [1, -1, 1],
        [1, 1, 1],
        [-1, 1, 1],
    ],
    dtype=float,
)


@dataclass(frozen=True)
class Cuboid:
    """Eight corners (8, 3) and the centroid (3,), in the frame the caller works in (usually camera)."""

    corners: np.ndarray
    centroid: np.ndarray

    def __post_init__(self) -> None:
        corners = np.asarray(self.corners, dtype=float)
        centroid = np.asarray(self.centroid, dtype=float)
        if corners.shape != (8, 3) or centroid.shape != (3,):
            raise ValueError(f"a cuboid needs 8x3 corners and a 3-vector centroid, got {corners.shape}")
        object.__setattr__(self, "corners", corners)
        object.__setattr__(self, "centroid", centroid)

    @classmethod
    def from_pose_extents(cls, rotation: np.ndarray, center: np.ndarray, extents: np.ndarray) -> Cuboid:
        rotation = np.asarray(rotation, dtype=float)
        center = np.asarray(center, dtype=float)
        half = np.asarray(extents, dtype=float) / 2
        corners = center + (CORNER_SIGNS * half) @ rotation.T
        return cls(corners, center)

    @classmethod
    def from_points(cls, points: np.ndarray) -> Cuboid:
        """Minimal-volume oriented bounding box of a point set (Open3D's O'Rourke-style search)."""
        import open3d as o3d

        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4:
            raise ValueError("an oriented bounding box needs at least 4 points")
        box = o3d.geometry.OrientedBoundingBox.create_from_points_minimal(o3d.utility.Vector3dVector(points))
        rotation = np.asarray(box.R, dtype=float).copy()
        if np.linalg.det(rotation) < 0:
            rotation[:, 2] *= -1
        return cls.from_pose_extents(rotation, np.asarray(box.center), np.asarray(box.extent))

    @classmethod
    def from_model_points(cls, pose: np.ndarray, model_points: np.ndarray) -> Cuboid:
        """Axis-aligned box of object-frame model points, carried into the frame of `pose` (4x4)."""
        low, high = model_points.min(axis=0), model_points.max(axis=0)
        center = pose[:3, :3] @ ((low + high) / 2) + pose[:3, 3]
        return cls.from_pose_extents(pose[:3, :3], center, high - low)

    @property
    def axes(self) -> np.ndarray:
        """Unit axes as columns (3, 3), right-handed, recovered from the corner order."""
        x = self.corners[1] - self.corners[0]
        y = self.corners[3] - self.corners[0]
        z = self.corners[4] - self.corners[0]
        return np.stack([v / np.linalg.norm(v) for v in (x, y, z)], axis=1)

    @property
    def extents(self) -> np.ndarray:
        c = self.corners
        return np.array(
            [np.linalg.norm(c[1] - c[0]), np.linalg.norm(c[3] - c[0]), np.linalg.norm(c[4] - c[0])]
        )

    @property
    def volume(self) -> float:
        return float(np.prod(self.extents))

    def contains(self, points: np.ndarray, tol: float | np.ndarray = 1e-9) -> np.ndarray:
        """Which points (n, 3) lie inside the cuboid grown by `tol` (a float, or (n, 1) per point)."""
        local = (np.asarray(points, dtype=float) - self.centroid) @ self.axes
        return np.all(np.abs(local) <= self.extents / 2 + tol, axis=1)

    def to_dict(self) -> dict:
        return {"corners": self.corners.tolist(), "centroid": self.centroid.tolist()}

    @classmethod
    def from_dict(cls, data: dict) -> Cuboid:
        return cls(np.asarray(data["corners"]), np.asarray(data["centroid"]))
