"""Pictures of merged point clouds: each view in its own colour from three viewpoints, so that a person
can judge a registration at a glance."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspctl.core.registration import RegistrationResult
from graspctl.io.atomic import save_figure_atomic

VIEW_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown")


def draw_views(result: RegistrationResult, path: str | Path, points_per_view: int = 6000) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    center = result.object_cloud.points.mean(axis=0)
    views = []
    for cloud in result.merged_views:
        near = cloud.points[np.linalg.norm(cloud.points - center, axis=1) < 0.25]
        count = min(points_per_view, len(near))
        pick = rng.choice(len(near), size=count, replace=False) if len(near) else np.zeros(0, int)
        views.append(near[pick])
    figure = plt.figure(figsize=(13, 4.5))
    for column, (elevation, azimuth) in enumerate(((-60, -90), (-20, -30), (-20, 60))):
        axes = figure.add_subplot(1, 3, column + 1, projection="3d")
        for k, points in enumerate(views):
            if len(points):
                axes.scatter(*points.T, s=0.4, color=VIEW_COLORS[k % len(VIEW_COLORS)], label=f"view {k}")
        axes.scatter(*result.object_cloud.points.T, s=2, color="black", label="object")
        for axis, c in zip("xyz", center, strict=True):
            getattr(axes, f"set_{axis}lim")(c - 0.15, c + 0.15)
        axes.view_init(elevation, azimuth)
        axes.set_title(f"{result.name} ({elevation}, {azimuth})")
        if column == 0:
            axes.legend(markerscale=8, fontsize=7, loc="upper left")
    return save_figure_atomic(figure, path, dpi=80)
