"""Separating-axis test for oriented boxes: the multimodal planner counts collisions between cuboids."""

from __future__ import annotations

import numpy as np

from graspctl.core.cuboid import Cuboid


def cuboids_intersect(a: Cuboid, b: Cuboid, tolerance: float = 0.0) -> bool:
    """True when the boxes overlap or lie within `tolerance` of each other (touching counts).

    Two convex boxes are disjoint exactly when their projections on one of 15 axes are disjoint:
    the 3 face normals of each box and the 9 cross products of their edge directions.
    """
    reach = (np.linalg.norm(a.extents) + np.linalg.norm(b.extents)) / 2 + tolerance
    if np.linalg.norm(a.centroid - b.centroid) > reach:  # bounding spheres apart: nothing to test
        return False
    axes_a, axes_b = a.axes.T, b.axes.T
    crosses = np.cross(axes_a[:, None, :], axes_b[None, :, :]).reshape(9, 3)
    norms = np.linalg.norm(crosses, axis=1)
    crosses = crosses[norms > 1e-9] / norms[norms > 1e-9, None]  # parallel edges give no new axis
    axes = np.vstack([axes_a, axes_b, crosses]).T
    pa, pb = a.corners @ axes, b.corners @ axes
    separated = (pa.max(axis=0) + tolerance < pb.min(axis=0)) | (pb.max(axis=0) + tolerance < pa.min(axis=0))
    return not bool(separated.any())


def collision_counts(cuboids: list[Cuboid], tolerance: float = 0.0) -> np.ndarray:
    """For each cuboid, how many of the others it intersects."""
    counts = np.zeros(len(cuboids), dtype=int)
    for i in range(len(cuboids)):
        for j in range(i + 1, len(cuboids)):
            if cuboids_intersect(cuboids[i], cuboids[j], tolerance):
                counts[i] += 1
                counts[j] += 1
    return counts


def footprints_overlap(a: Cuboid, b: Cuboid, up: np.ndarray, tolerance: float = 0.0) -> bool:
    """True when the boxes' shadows on a plane normal to `up` (3,) overlap or lie within `tolerance`.

    A box's shadow is a convex polygon whose edges run along the shadows of the box's 3 edge
    directions, so two shadows are disjoint exactly when they are apart along one of the 6 in-plane
    normals of those edges, `up x axis`.
    """
    up = np.asarray(up, float) / np.linalg.norm(up)
    normals = np.cross(up, np.vstack([a.axes.T, b.axes.T]))
    norms = np.linalg.norm(normals, axis=1)
    normals = normals[norms > 1e-9] / norms[norms > 1e-9, None]  # an axis along up casts no edge
    pa, pb = a.corners @ normals.T, b.corners @ normals.T
    separated = (pa.max(axis=0) + tolerance < pb.min(axis=0)) | (pb.max(axis=0) + tolerance < pa.min(axis=0))
    return not bool(separated.any())
