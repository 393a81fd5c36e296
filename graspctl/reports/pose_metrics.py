"""Estimated poses against labels: ADD-S between the labelled object (its mesh at its labelled pose, or
its published points) and the detection's model at the estimated pose."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from graspctl.core.detection import Detection
from graspctl.core.labels import ObjectLabel
from graspctl.io.mesh_files import read_mesh
from graspctl.reports.grasp_checks import object_mesh
from graspctl.reports.points_truth import object_points

ADD_S_GOOD_M = 0.01  # a pose this near (ADD-S) is right
POSE_MIN_VISIBLE = 0.5  # only objects at least this visible are judged
SURFACE_SAMPLES = 4000  # points sampled on each surface


def surface_points(vertices: np.ndarray, triangles: np.ndarray, count: int = SURFACE_SAMPLES) -> np.ndarray:
    """(count, 3) points spread over a mesh's surface by area (seeded, so the same mesh gives the same
    points)."""
    corners = vertices[triangles]  # (T, 3, 3)
    areas = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    rng = np.random.default_rng(0)
    chosen = rng.choice(len(triangles), count, p=areas / areas.sum())
    u, v = rng.random(count), rng.random(count)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    a, b, c = corners[chosen, 0], corners[chosen, 1], corners[chosen, 2]
    return a + u[:, None] * (b - a) + v[:, None] * (c - a)


def add_s(truth: np.ndarray, estimate: np.ndarray) -> float:
    """Mean distance from each true surface point (n, 3) to the nearest estimated one (m, 3): ADD-S,
    blind to an object's symmetries as it should be."""
    return float(cKDTree(estimate).query(truth)[0].mean())


def pose_error(
    detection: Detection, obj: ObjectLabel, detections_folder: Path, mesh_root: Path | None, cache: dict
) -> float | None:
    """ADD-S (m) of the detection's pose against the labelled object, None when the detection has no
    model and pose. The detection's mesh resolves against its own file's folder."""
    if detection.pose is None or detection.mesh is None:
        return None
    path = Path(detection.mesh)
    path = path if path.is_absolute() else detections_folder / path
    if str(path) not in cache:
        cache[str(path)] = read_mesh(path)
    estimate = _posed(surface_points(*cache[str(path)]), detection.pose)
    if obj.points is not None:
        truth = object_points(obj)
    else:
        truth = _posed(surface_points(*object_mesh(obj, mesh_root, cache)), np.asarray(obj.pose, dtype=float))
    return add_s(truth, estimate)


def _posed(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    return points @ pose[:3, :3].T + pose[:3, 3]
