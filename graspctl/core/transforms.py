"""Rigid-transform helpers on 4x4 homogeneous matrices."""

from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial.transform import Rotation


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = translation
    return transform


def invert(transform: np.ndarray) -> np.ndarray:
    rotation = transform[:3, :3]
    return make_transform(rotation.T, -rotation.T @ transform[:3, 3])


def is_rotation(matrix: np.ndarray, tol: float = 1e-5) -> bool:
    """Orthonormal with determinant +1 (a right-handed frame)."""
    matrix = np.asarray(matrix, dtype=float)
    if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)):
        return False
    return bool(np.allclose(matrix.T @ matrix, np.eye(3), atol=tol) and abs(np.linalg.det(matrix) - 1) < tol)


def is_rigid(transform: np.ndarray, tol: float = 1e-5) -> bool:
    transform = np.asarray(transform, dtype=float)
    return (
        transform.shape == (4, 4)
        and is_rotation(transform[:3, :3], tol)
        and bool(np.allclose(transform[3], [0, 0, 0, 1], atol=tol))
        and bool(np.all(np.isfinite(transform[:3, 3])))
    )


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ transform[:3, :3].T + transform[:3, 3]


def quat_xyzw_from_matrix(rotation: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(rotation).as_quat()


def matrix_from_quat_xyzw(quat: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(quat).as_matrix()


def transform_from_pose(translation: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    return make_transform(matrix_from_quat_xyzw(quat_xyzw), translation)


def axis_rotations() -> np.ndarray:
    """(24, 3, 3) the rotations that take each coordinate axis onto a coordinate axis, either way round
    (the signed permutation matrices of determinant +1: the turns that map a box onto itself)."""
    rotations = []
    for order in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            matrix = np.diag(signs)[:, list(order)]
            if np.linalg.det(matrix) > 0:
                rotations.append(matrix)
    return np.array(rotations)


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors u, v with (u, v, normal) right-handed: coordinates within a plane."""
    helper = np.array([1.0, 0, 0]) if abs(normal[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def table_frame(plane: np.ndarray, x_towards: np.ndarray | None = None) -> np.ndarray:
    """(4, 4) from a frame where the table plane (a, b, c, d) lies, its normal towards the objects, to
    the table's own frame: z along the normal, the table's top at z = 0, the origin the point of the
    table nearest the first frame's origin; x the direction `x_towards` (3,) laid on the table, or
    `plane_basis`'s first axis without one (or when it stands straight up from the table), y = z x x."""
    normal = np.asarray(plane[:3], dtype=float)
    u, v = plane_basis(normal)
    if x_towards is not None:
        laid = np.asarray(x_towards, dtype=float) - (np.asarray(x_towards, dtype=float) @ normal) * normal
        if np.linalg.norm(laid) > 1e-6:
            u = laid / np.linalg.norm(laid)
            v = np.cross(normal, u)
    frame = np.eye(4)
    frame[:3, :3] = np.vstack([u, v, normal])
    frame[:3, 3] = [0.0, 0.0, float(plane[3])]
    return frame
