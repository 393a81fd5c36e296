"""A picture of a spheres-planner grasp: the object cloud, the table and the gripper at the chosen pose,
from three viewpoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspctl.io.atomic import save_figure_atomic


def draw_hand_grasp(
    object_points: np.ndarray,
    table_points: np.ndarray | None,
    gripper_points: np.ndarray,
    path: str | Path,
    title: str,
) -> Path:
    """All points in one frame (the reference camera's); written atomically as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(12, 4.2))
    every = np.concatenate([object_points, gripper_points])
    centre, radius = every.mean(axis=0), max(np.ptp(every, axis=0).max() / 2, 0.05)
    for column, (elevation, azimuth, view) in enumerate(
        ((25, -60, "perspective"), (0, 0, "side"), (90, -90, "top"))
    ):
        axes = figure.add_subplot(1, 3, column + 1, projection="3d")
        if table_points is not None and len(table_points):
            near = table_points[np.linalg.norm(table_points - centre, axis=1) < 1.5 * radius]
            axes.scatter(*near.T, s=1, c="#999999", label="table")
        axes.scatter(*object_points.T, s=2, c="#d03ad0", label="object")
        axes.scatter(*gripper_points.T, s=2, c="#1aa3c8", label="gripper")
        for axis, low, high in zip("xyz", centre - radius, centre + radius, strict=True):
            getattr(axes, f"set_{axis}lim")(low, high)
        axes.view_init(elevation, azimuth)
        axes.set_title(f"{title}: {view}")
        if column == 0:
            axes.legend(loc="upper left", fontsize="small")
    return save_figure_atomic(figure, path, dpi=90)
