"""Comparing cuboids: exact 3-D IoU of oriented boxes and the corner error up to the box's symmetries."""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from graspctl.core.cuboid import CORNER_SIGNS, Cuboid
from graspctl.core.transforms import axis_rotations

EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]]
)


def _proper_symmetries() -> np.ndarray:
    """The 24 corner relabellings that rotate a box onto itself (`axis_rotations`)."""
    orders = []
    for matrix in axis_rotations():
        moved = CORNER_SIGNS @ matrix.T
        orders.append([int(np.flatnonzero((m == CORNER_SIGNS).all(axis=1))[0]) for m in moved])
    return np.array(orders)


SYMMETRIES = _proper_symmetries()


def corner_error(estimate: Cuboid, truth: Cuboid) -> float:
    """Mean corner distance in metres, minimised over the 24 ways of labelling the same box."""
    distances = np.linalg.norm(estimate.corners[SYMMETRIES] - truth.corners[None], axis=2).mean(axis=1)
    return float(distances.min())


def _planes(box: Cuboid) -> tuple[np.ndarray, np.ndarray]:
    """Outward normals (6, 3) and offsets (6,) with n . x <= d inside."""
    axes = box.axes
    half = box.extents / 2
    normals = np.concatenate([axes.T, -axes.T])
    offsets = normals @ box.centroid + np.concatenate([half, half])
    return normals, offsets


def _inside(points: np.ndarray, box: Cuboid, tol: float = 1e-9) -> np.ndarray:
    normals, offsets = _planes(box)
    return np.all(points @ normals.T <= offsets + tol, axis=1)


def _edge_crossings(a: Cuboid, b: Cuboid) -> np.ndarray:
    """Points where the edges of `a` cross the face planes of `b`, kept when inside `b`."""
    start, end = a.corners[EDGES[:, 0]], a.corners[EDGES[:, 1]]
    normals, offsets = _planes(b)
    along = (end - start) @ normals.T  # (12, 6)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (offsets - start @ normals.T) / along
    valid = np.isfinite(t) & (t >= 0) & (t <= 1)
    t = np.where(valid, t, 0.0)
    points = start[:, None, :] + t[..., None] * (end - start)[:, None, :]
    points = points[valid]
    return points[_inside(points, b, 1e-7)]


def intersection_volume(a: Cuboid, b: Cuboid) -> float:
    """Exact volume of the intersection of two oriented boxes (a convex polyhedron)."""
    points = np.concatenate(
        [
            a.corners[_inside(a.corners, b)],
            b.corners[_inside(b.corners, a)],
            _edge_crossings(a, b),
            _edge_crossings(b, a),
        ]
    )
    if len(points) < 4:
        return 0.0
    try:
        return float(ConvexHull(points).volume)
    except QhullError:  # flat or degenerate: touching boxes
        return 0.0


def iou_3d(a: Cuboid, b: Cuboid) -> float:
    inter = intersection_volume(a, b)
    union = a.volume + b.volume - inter
    return inter / union if union > 0 else 0.0
