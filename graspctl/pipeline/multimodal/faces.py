"""The faces of an object cuboid, and which of them face up (section III of the multimodal paper)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspctl.core.cuboid import Cuboid

# Each face as a cycle of corner indices (see the corner order in core/cuboid.py), before orientation.
_FACE_CYCLES = ((0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (3, 2, 6, 7), (0, 3, 7, 4), (1, 2, 6, 5))


@dataclass(frozen=True)
class Face:
    """One face: corners p1..p4 in order, centre, outward unit normal n = v1 x v2 / |v1 x v2|.

    v1 = p4 - p1 and v2 = p2 - p1 are the two edges at p1, so the face is dim1 = |v1| by dim2 = |v2|;
    `depth` is the cuboid's extent along the normal (the height of the perpendicular faces).
    """

    index: int
    corners: np.ndarray
    center: np.ndarray
    normal: np.ndarray
    v1: np.ndarray
    v2: np.ndarray
    depth: float

    @property
    def dims(self) -> tuple[float, float]:
        return float(np.linalg.norm(self.v1)), float(np.linalg.norm(self.v2))

    @property
    def units(self) -> tuple[np.ndarray, np.ndarray]:
        return self.v1 / np.linalg.norm(self.v1), self.v2 / np.linalg.norm(self.v2)

    @property
    def major_axis(self) -> np.ndarray:
        """Unit direction of the face's longer side."""
        d1, d2 = self.dims
        u1, u2 = self.units
        return u1 if d1 >= d2 else u2


def cuboid_faces(cuboid: Cuboid) -> list[Face]:
    """All six faces, each ordered so that its normal points out of the box."""
    faces = []
    for index, cycle in enumerate(_FACE_CYCLES):
        points = cuboid.corners[list(cycle)]
        center = points.mean(axis=0)
        if np.cross(points[3] - points[0], points[1] - points[0]) @ (center - cuboid.centroid) < 0:
            points = points[[0, 3, 2, 1]]
        v1, v2 = points[3] - points[0], points[1] - points[0]
        normal = np.cross(v1, v2)
        normal /= np.linalg.norm(normal)
        depth = float(2 * abs((center - cuboid.centroid) @ normal))
        faces.append(Face(index, points, center, normal, v1, v2, depth))
    return faces


def upward_faces(cuboid: Cuboid, up: np.ndarray, max_angle_rad: float) -> list[Face]:
    """Faces whose normal is within `max_angle_rad` (eta) of `up`, most upright first."""
    up = np.asarray(up, dtype=float) / np.linalg.norm(up)
    faces = [f for f in cuboid_faces(cuboid) if np.arccos(np.clip(f.normal @ up, -1, 1)) < max_angle_rad]
    return sorted(faces, key=lambda f: -(f.normal @ up))


def side_faces(cuboid: Cuboid, up: np.ndarray, max_tilt_rad: float) -> list[Face]:
    """Faces whose normal is within `max_tilt_rad` of horizontal and that face the camera (the origin):
    where a suction tool can come in sideways. Those facing the camera most squarely first."""
    up = np.asarray(up, dtype=float) / np.linalg.norm(up)
    every = cuboid_faces(cuboid)
    facing = {f.index: float(f.normal @ -f.center) / np.linalg.norm(f.center) for f in every}
    faces = [f for f in every if abs(f.normal @ up) < np.sin(max_tilt_rad) and facing[f.index] > 0]
    return sorted(faces, key=lambda f: -facing[f.index])


def camera_up(T_world_camera: np.ndarray | None) -> np.ndarray:
    """World +z in the camera frame when the extrinsics are known, else the camera's -z (towards it)."""
    if T_world_camera is None:
        return np.array([0.0, 0.0, -1.0])
    return np.asarray(T_world_camera, dtype=float)[:3, :3].T @ np.array([0.0, 0.0, 1.0])


def gravity_aligned(cuboid: Cuboid, up: np.ndarray, points: np.ndarray | None = None) -> Cuboid:
    """The detection re-boxed with one face looking straight up (the pose adjustment of Fig. 2).

    A can lying on its side with its cuboid rolled by 40 degrees has no face within eta of up; boxing
    it again about its most horizontal axis gives the top face a robot can use. `points` (the model's
    vertices in the camera frame) give a tight box; without them the cuboid's corners are boxed.
    """
    up = np.asarray(up, dtype=float) / np.linalg.norm(up)
    axes = cuboid.axes
    level = axes[:, np.argmin(np.abs(axes.T @ up))]
    level = level - (level @ up) * up
    level /= np.linalg.norm(level)
    frame = np.column_stack([level, np.cross(up, level), up])
    inside = cuboid.corners if points is None else np.asarray(points, dtype=float)
    local = inside @ frame
    low, high = local.min(axis=0), local.max(axis=0)
    return Cuboid.from_pose_extents(frame, frame @ ((low + high) / 2), high - low)
