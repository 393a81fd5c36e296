"""What registering a view set produces: the views' poses in the reference view, the edges that were
aligned, and the merged object and table clouds."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from graspctl.core.pointcloud import PointCloud


@dataclass
class Edge:
    """One aligned pair of views: fitness and inlier RMSE before (initial) and after refinement."""

    source: int
    target: int
    fitness: float
    inlier_rmse_m: float
    initial_fitness: float
    initial_rmse_m: float


@dataclass
class RegistrationResult:
    name: str
    reference: int
    T_ref_view: np.ndarray
    edges: list[Edge]
    table_plane: np.ndarray  # (a, b, c, d) in the reference view, normal towards its camera
    object_cloud: PointCloud
    table_cloud: PointCloud
    merged_views: list[PointCloud]  # each view's downsampled points in the reference frame
    initial_from: str  # "given poses" or "global registration"
    reconciled_by: str  # "pose graph", "pairwise to the reference" or "initial"
    timing_s: dict[str, float]
    warnings: list[str] = field(default_factory=list)
    object_dense: PointCloud | None = None  # the object at full resolution (for checks at a pose)
