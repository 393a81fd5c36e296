"""The spheres planner's search (paper 002, section III): position samples in the object's box times
orientation samples, the table and object collision tests on special ellipsoids, the metrics psi1-psi4,
and the best pose. Candidates go through in batches: table first (cheap), the object test on what is
left, the metrics on the collision-free."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graspctl.core.option_checks import at_least, non_negative, one_of, within
from graspctl.pipeline.spheres.hand_model import HandModel
from graspctl.pipeline.spheres.metric_grid import MetricGrid, build_metric_grid
from graspctl.pipeline.spheres.metrics import (
    MetricWeights,
    centroid_metric,
    encapsulation_metric,
    sphere_metric,
    support_metric,
    total_metric,
)
from graspctl.pipeline.spheres.orientations import grid_rotations, uniform_rotations
from graspctl.pipeline.workers import forked_pool

MAX_POSITIONS = 100_000  # position samples; with the Allegro's 2916 rotations a search is then ~3e8 poses
MAX_GRID_STEPS = 36  # orientation grid steps per axis (10-degree steps)
SAMPLINGS = ("grid", "uniform")
MAX_CLOSE_TOP_K = 500
SHIFT_AXES = tuple((axis, side) for axis in range(3) for side in (-1.0, 1.0))  # closing stage's shifts
PER_ROTATION = 2  # ranked poses kept per rotation: the runners-up differ in orientation, not by a step


@dataclass(frozen=True)
class SpheresOptions:
    positions: int = 1000  # n_s
    grid_steps: int | None = None  # orientation grid steps per axis: 4 (64) for jaws, 18 (5832) for hands
    sampling: str = "grid"  # "grid" (deduplicated) or "uniform" (as many rotations, uniform on SO(3))
    power: float = 10.0  # l
    table_clearance_m: float = 0.0
    workers: int = 2  # processes for large searches (the Allegro's full grid)
    weights: MetricWeights = field(default_factory=MetricWeights)
    # the planner's closing stage (an addition to the paper): the best `close_top_k` poses are closed
    # on the object's full cloud in turn (grippers.closing); close_check=false gives the paper's
    # search alone
    close_check: bool = True
    close_top_k: int = 50
    # the friction the planner's closing grants its contacts: below the 0.5 evaluate grants, a margin
    # for the measured cloud (noisy, its underside unseen) against the true surface
    close_friction: float = 0.4
    # a pose that holds is closed again shifted by close_shift_m both ways along each gripper axis
    # (the registered cloud lies off the true surface by millimetres); the first that also holds at
    # close_shifts_held of the six shifted poses is the grasp, else the one held at most of them
    # (0: the first that holds, unshifted; None: 5 for hands, 0 for jaw grippers, whose two flat pads
    # hold as well unshifted)
    close_shift_m: float = 0.003
    close_shifts_held: int | None = None

    def shifts_needed(self, kind: str) -> int:
        """close_shifts_held for a gripper of this kind ("parallel" or "hand")."""
        if self.close_shifts_held is not None:
            return self.close_shifts_held
        return 0 if kind == "parallel" else 5

    def __post_init__(self) -> None:
        within("positions", self.positions, 1, MAX_POSITIONS)
        if self.grid_steps is not None:
            within("grid_steps", self.grid_steps, 1, MAX_GRID_STEPS)
        one_of("sampling", self.sampling, SAMPLINGS)
        at_least("power", self.power, 2)
        non_negative("table_clearance_m", self.table_clearance_m)
        within("workers", self.workers, 1, 64)
        within("close_top_k", self.close_top_k, 1, MAX_CLOSE_TOP_K)
        within("close_friction", self.close_friction, 0.05, 2.0)
        within("close_shift_m", self.close_shift_m, 1e-4, 0.02)
        if self.close_shifts_held is not None:
            within("close_shifts_held", self.close_shifts_held, 0, len(SHIFT_AXES))


SCORE_NAMES = ("psi1_centroid", "psi2_spheres", "psi3_support", "psi4_encapsulation", "total")


@dataclass
class RankedPose:
    pose: np.ndarray  # 4x4 gripper base frame in the cloud's frame
    scores: dict[str, float]  # SCORE_NAMES


@dataclass
class SpheresResult:
    ranked: list[RankedPose]  # the best poses, best first (at most `top` of them)
    candidates: int
    collision_free: int
    timing_s: dict[str, float]

    @property
    def pose(self) -> np.ndarray | None:
        """The best pose (4x4), or None when no candidate was free and reached the object."""
        return self.ranked[0].pose if self.ranked else None

    @property
    def scores(self) -> dict[str, float]:
        return self.ranked[0].scores if self.ranked else {}


_GRIDS: dict[tuple[int, float], MetricGrid] = {}


def metric_grid(model: HandModel, power: float) -> MetricGrid:
    """The model's metric grid, built on first use."""
    key = (id(model), power)
    if key not in _GRIDS:
        _GRIDS[key] = build_metric_grid(model, power)
    return _GRIDS[key]


def object_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid, the axes of the object's bounding box (columns, right-handed) and the box (low, high
    corners) in those axes.

    The box is the smallest one found over the cloud's convex hull (Open3D's minimal oriented box): its
    faces lie along a box's or a carton's faces, and the orientation grid of 90-degree steps is taken in
    it, so a jaw closes square to them. Principal axes miss a cuboid's faces by 10-30 degrees when the
    cloud lacks its bottom or two of its sides are nearly equal; they remain for clouds too flat for a
    hull."""
    centroid = points.mean(axis=0)
    spread = np.linalg.svd(points - centroid, full_matrices=False)
    axes = spread[2].T
    if len(points) >= 4 and spread[1][-1] > 1e-6 * spread[1][0]:
        import open3d as o3d

        box = o3d.geometry.OrientedBoundingBox.create_from_points_minimal(o3d.utility.Vector3dVector(points))
        axes = np.asarray(box.R, dtype=float).copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    local = (points - centroid) @ axes
    return centroid, axes, np.stack([local.min(axis=0), local.max(axis=0)])


def position_samples(centroid: np.ndarray, axes: np.ndarray, box: np.ndarray, count: int) -> np.ndarray:
    """About `count` points on a regular grid filling the object's box (`object_frame`'s; k per axis,
    k^3 <= count)."""
    k = max(1, round(count ** (1 / 3)))
    grid = np.stack(np.meshgrid(*(np.linspace(box[0, i], box[1, i], k) for i in range(3)), indexing="ij"), -1)
    return centroid + grid.reshape(-1, 3) @ axes.T


def orientation_samples(model: HandModel, kind: str, options: SpheresOptions, axes: np.ndarray) -> np.ndarray:
    steps = options.grid_steps or (4 if kind == "parallel" else 18)
    grid = grid_rotations(steps)
    rotations = grid if options.sampling == "grid" else uniform_rotations(len(grid), seed=0)
    return np.einsum("ij,njk->nik", axes, rotations)  # the grid is taken in the object's frame


def search(
    object_points: np.ndarray,
    table_plane: np.ndarray | None,
    model: HandModel,
    kind: str,
    options: SpheresOptions | None = None,
) -> SpheresResult:
    """The best collision-free pose of the gripper for the object cloud; `table_plane` (a, b, c, d) with
    its normal towards the object side, in the cloud's frame.

    For one rotation R the candidates differ only by where the workspace centroid goes (p), and the
    object's points in the gripper frame are R^T P - tau with tau = R^T p - c_ws. So per rotation:
    the table test is one minimum over the gripper cloud; the object test is, for each ellipsoid, a
    nearest-neighbour query in the power-l norm (cKDTree's Minkowski p) of the scaled taus among the
    scaled points: a point is inside exactly when its l-distance is below 1."""
    options = options or SpheresOptions()
    start = time.perf_counter()
    points = np.asarray(object_points, dtype=float)
    centroid, axes, box = object_frame(points)
    positions = position_samples(centroid, axes, box, options.positions)
    rotations = orientation_samples(model, kind, options, axes)
    grid = metric_grid(model, options.power)
    top = options.close_top_k if options.close_check else 1
    job = _Job(model, grid, points, centroid, positions, table_plane, options, top)
    total = len(rotations) * len(positions)
    if options.workers > 1 and total >= PARALLEL_FROM:
        chunks = np.array_split(np.arange(len(rotations)), 4 * options.workers)
        with forked_pool(options.workers, _hold_job, (job,)) as pool:
            parts = list(pool.map(_run_held_job, [rotations[c] for c in chunks]))
    else:
        parts = [job.run(rotations)]
    best = sorted((c for part in parts for c in part.best), key=lambda c: -c[0])[:top]
    timing = {key: sum(part.timing[key] for part in parts) for key in ("collision", "metrics")}
    timing["total"] = time.perf_counter() - start
    ranked = []
    for _, rotation, translation, scores in best:
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rotation, translation
        ranked.append(RankedPose(pose, dict(zip(SCORE_NAMES, map(float, scores), strict=True))))
    return SpheresResult(ranked, total, sum(part.free for part in parts), timing)


PARALLEL_FROM = 200_000  # candidates; below this a second process costs more than it saves
_HELD: list = []  # in a forked worker, its search (inherited at the fork, not pickled for every task)


def _hold_job(job: _Job) -> None:
    _HELD[:] = [job]


def _run_held_job(rotations: np.ndarray) -> _Part:
    return _HELD[0].run(rotations)


@dataclass
class _Job:
    """The search over a subset of the rotations (picklable: processes take one subset each)."""

    model: HandModel
    grid: MetricGrid
    points: np.ndarray
    centroid: np.ndarray
    positions: np.ndarray
    table_plane: np.ndarray | None
    options: SpheresOptions
    top: int = 1  # candidates kept

    def run(self, rotations: np.ndarray) -> _Part:
        """The best candidates of these rotations (at most PER_ROTATION each, `top` in all)."""
        from scipy.spatial import cKDTree

        model, options, positions, points = self.model, self.options, self.positions, self.points
        part = _Part([], 0, {"collision": 0.0, "metrics": 0.0})
        # the ellipsoids nearest the workspace centroid first: the object is there, so they reject the
        # most candidates and leave the others fewer to test (the outcome does not depend on the order)
        nearest = np.argsort(np.linalg.norm(model.ellipsoids.offsets - model.workspace_centroid, axis=1))
        ellipsoids = [(model.ellipsoids.offsets[e], model.ellipsoids.semi_axes[e]) for e in nearest]
        for rotation in rotations:
            clock = time.perf_counter()
            taus = positions @ rotation - model.workspace_centroid
            keep = np.ones(len(positions), bool)
            if self.table_plane is not None:  # the table's special ellipsoid, far wider than any gripper
                normal, offset = self.table_plane[:3], self.table_plane[3]
                up = rotation.T @ normal
                lowest = (
                    (model.cloud @ up).min() + positions @ normal - model.workspace_centroid @ up + offset
                )
                keep &= lowest > options.table_clearance_m
            rotated = points @ rotation
            for centre, semi in ellipsoids:
                if not keep.any():
                    break
                tree = cKDTree((rotated - centre) / semi, balanced_tree=False, compact_nodes=False)
                keep[np.flatnonzero(keep)[_any_within_one(tree, taus[keep] / semi, options.power)]] = False
            part.timing["collision"] += time.perf_counter() - clock
            if not keep.any():
                continue
            clock = time.perf_counter()
            part.free += int(keep.sum())
            p = positions[keep]
            t = p - rotation @ model.workspace_centroid
            scores = _metrics(model, self.grid, rotated, taus[keep], self.centroid, p, rotation, t, options)
            # section III-B relaxes "every finger reaches the object" so that small objects can be held
            # by some fingers; a pose where no finger's workspace holds an object point grasps nothing
            total = np.where(scores[:, 1] > 0, scores[:, 4], -np.inf)
            for k in np.argsort(-total, kind="stable")[:PER_ROTATION]:
                if np.isfinite(total[k]):
                    part.best.append((float(total[k]), rotation, t[k], scores[k]))
            part.best = sorted(part.best, key=lambda c: -c[0])[: self.top]
            part.timing["metrics"] += time.perf_counter() - clock
        return part


@dataclass
class _Part:
    """What a search over some rotations found: its best candidates (total, rotation, translation,
    scores), the collision-free count and the time spent per phase."""

    best: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]
    free: int
    timing: dict[str, float]


def _any_within_one(tree: Any, queries: np.ndarray, power: float) -> np.ndarray:
    """For each query, whether a tree point lies within power-l distance 1 of it (inside the unit
    special ellipsoid). That ball lies inside the unit cube and holds the cube of half-side 3^(-1/l), so
    the cheaper Chebyshev distance settles most queries and the power-l distance only the rest."""
    chebyshev, _ = tree.query(queries, k=1, p=np.inf, distance_upper_bound=1.0)
    hit = chebyshev < 3.0 ** (-1.0 / power)
    unsure = np.flatnonzero(~hit & (chebyshev < 1.0))
    if len(unsure):
        exact, _ = tree.query(queries[unsure], k=1, p=power, distance_upper_bound=1.0)
        hit[unsure] = exact < 1.0
    return hit


def _metrics(
    model: HandModel,
    grid: MetricGrid,
    rotated: np.ndarray,
    taus: np.ndarray,
    centroid: np.ndarray,
    positions: np.ndarray,
    rotation: np.ndarray,
    translations: np.ndarray,
    options: SpheresOptions,
) -> np.ndarray:
    """(N, 5): psi1..psi4 and the weighted total for the collision-free candidates of one rotation
    (object points in each gripper frame: `rotated` - tau), the sphere and support counts looked up in
    the metric grid."""
    psi1 = centroid_metric(np.linalg.norm(positions - centroid, axis=1), options.weights)
    on_finger, spheres, regions = grid.tally(rotated, taus)
    psi2 = sphere_metric(on_finger, spheres)
    psi3 = support_metric(regions)
    object_centroids = (centroid - translations) @ rotation
    psi4 = encapsulation_metric(object_centroids, model.finger_centroids, model.opposition_axes)
    psi = np.stack([psi1, psi2, psi3, psi4], axis=1)
    return np.column_stack([psi, total_metric(psi, options.weights)])
