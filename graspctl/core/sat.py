"""Separating-axis test for oriented boxes: the multimodal planner counts collisions between cuboids."""

from __future__ import annotations

import numpy as np

from graspctl.core.cuboid import Cuboid


def cuboids_intersect(a: Cuboid, b: Cuboid, tolerance: float = 0.0) -> bool:
    """True when the boxes overlap or lie within `tolerance` of each other (touching counts).

    Two convex boxes are disjoint exactly when their projections on one of 15 axes are disjoint:
    the 3 face normals of each box and the 9 cross products of their edge directions.
    """
    axes_a, axes_b = a.axes, b.axes
    candidates = [axes_a[:, i] for i in range(3)] + [axes_b[:, i] for i in range(3)]
    for i in range(3):
        for j in range(3):
            cross = np.cross(axes_a[:, i], axes_b[:, j])
            norm = np.linalg.norm(cross)
            if norm > 1e-9:  # parallel edges give no new axis
                candidates.append(cross / norm)
    for axis in candidates:
        pa, pb = a.corners @ axis, b.corners @ axis
        if pa.max() + tolerance < pb.min() or pb.max() + tolerance < pa.min():
            return False
    return True


def collision_counts(cuboids: list[Cuboid], tolerance: float = 0.0) -> np.ndarray:
    """For each cuboid, how many of the others it intersects."""
    counts = np.zeros(len(cuboids), dtype=int)
    for i in range(len(cuboids)):
        for j in range(i + 1, len(cuboids)):
            if cuboids_intersect(cuboids[i], cuboids[j], tolerance):
                counts[i] += 1
                counts[j] += 1
    return counts
