"""Pictures for the spheres planner, from three viewpoints: a grasp (the object cloud, the table and the
gripper at the chosen pose) and a gripper's model (its cloud, special ellipsoids, support regions and
workspace spheres)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from graspctl.io.atomic import save_figure_atomic
from graspctl.io.names import named_file
from graspctl.pipeline.planning import PlannedObject
from graspctl.pipeline.spheres.hand_model import HandModel
from graspctl.pipeline.spheres.special_ellipsoid import SpecialEllipsoids

Layer = tuple[np.ndarray, Any, str | None, float]  # points (n, 3), colour, legend label, marker size


def draw_hand_grasp(
    object_points: np.ndarray,
    table_points: np.ndarray | None,
    gripper_points: np.ndarray,
    path: str | Path,
    title: str,
) -> Path:
    """All points in one frame (the reference camera's); written atomically as a PNG."""
    every = np.concatenate([object_points, gripper_points])
    layers: list[Layer] = [(object_points, "#d03ad0", "object", 2), (gripper_points, "#1aa3c8", "gripper", 2)]
    if table_points is not None and len(table_points):
        centre, radius = every.mean(axis=0), max(np.ptp(every, axis=0).max() / 2, 0.05)
        near = table_points[np.linalg.norm(table_points - centre, axis=1) < 1.5 * radius]
        layers.insert(0, (near, "#999999", "table", 1))
    return _three_views(layers, every, path, title)


def draw_hand_model(model: HandModel, path: str | Path, power: float = 10.0) -> Path:
    """The gripper's cloud, its special ellipsoids and support regions (their surfaces) and each
    finger's workspace spheres, in the base frame."""
    from matplotlib import colormaps

    layers: list[Layer] = [(model.cloud, "#444444", "gripper cloud", 2)]
    layers.append(
        (model.ellipsoids.surface_points(300, power).reshape(-1, 3), "#1aa3c8", "special ellipsoids", 0.3)
    )
    layers.append(
        (model.support.surface_points(200, power).reshape(-1, 3), "#2ca02c", "support regions", 0.5)
    )
    colours = colormaps["autumn"](np.linspace(0, 1, max(len(model.sphere_centres), 2)))
    for finger, (centres, radii) in enumerate(zip(model.sphere_centres, model.sphere_radii, strict=True)):
        unit = SpecialEllipsoids.axis_aligned(np.zeros((1, 3)), np.ones((1, 3))).surface_points(60, 2.0)[0]
        spheres = (centres[:, None] + radii[:, None, None] * unit[None]).reshape(-1, 3)
        label = "workspace spheres" if finger == 0 else None
        layers.append((spheres, colours[finger], label, 0.5))
    return _three_views(layers, model.cloud, path, f"{model.name}: gripper model")


def _three_views(layers: list[Layer], focus: np.ndarray, path: str | Path, title: str) -> Path:
    """Point layers (points, colour, label, size) seen in perspective, from the side and from the top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(12, 4.2))
    every = focus
    centre, radius = every.mean(axis=0), max(np.ptp(every, axis=0).max() / 2, 0.05)
    for column, (elevation, azimuth, view) in enumerate(
        ((25, -60, "perspective"), (0, 0, "side"), (90, -90, "top"))
    ):
        axes = figure.add_subplot(1, 3, column + 1, projection="3d")
        for points, colour, label, size in layers:
            axes.scatter(*points.T, s=size, color=colour, label=label)
        for axis, low, high in zip("xyz", centre - radius, centre + radius, strict=True):
            getattr(axes, f"set_{axis}lim")(low, high)
        axes.view_init(elevation, azimuth)
        axes.set_title(f"{title}: {view}")
        if column == 0:
            axes.legend(loc="upper left", fontsize="small")
    return save_figure_atomic(figure, path, dpi=90)


def draw_planned_object(folder: str | Path, gripper_name: str, planned: PlannedObject) -> Path:
    """`<folder>/<view set>.png`: a view set's object, table and gripper at its chosen pose."""
    path = named_file(folder, planned.name, ".png", "view set")
    title = f"{planned.name} / {gripper_name}"
    return draw_hand_grasp(planned.points, planned.table_points, planned.gripper_points, path, title)
