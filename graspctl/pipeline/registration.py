"""Three-view (or more) registration of partial object scans, and extraction of the object and table.

Stages, as in the issue: per view voxel downsampling and normals; an initial alignment from given poses
or else FPFH + RANSAC global registration; multi-scale ICP (coloured when colours exist, else
point-to-plane) on every pair of views; multiway pose-graph optimisation; merge; table plane by RANSAC;
the object as the largest DBSCAN cluster above the table; outlier removal; downsampling to target sizes.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from graspctl.core.capture import Capture
from graspctl.core.pointcloud import PointCloud
from graspctl.core.registration import Edge, RegistrationResult
from graspctl.core.transforms import invert
from graspctl.pipeline.timing import StageClock
from graspctl.pipeline.workers import usable_cores


@dataclass(frozen=True)
class RegistrationOptions:
    voxel_m: float = 0.004
    normal_radius_m: float = 0.012
    fpfh_radius_m: float = 0.03
    ransac_distance_m: float = 0.008
    ransac_iterations: int = 200_000
    icp_scales_m: tuple[float, ...] = (0.04, 0.015, 0.006)  # max correspondence distance per pass
    icp_iterations: int = 15
    use_color: bool = True
    min_fitness: float = 0.3
    # given poses of a pair that overlaps too little to refine are kept when the views agree otherwise:
    table_agreement_deg: float = 2.0  # their table planes' normals within this angle
    table_agreement_m: float = 0.005  # and offsets within this distance
    in_front_m: float = 0.02  # an object point this far in front of another view's measured surface
    # contradicts it; more than this share of them refuses the pair (real views that agree reach 19 %:
    # glossy or dark surfaces return no depth in one view, which then sees the table behind them)
    max_in_front: float = 0.3
    min_in_sight: float = 0.5  # and less than this share of one view's object along the other's sight
    ray_tolerance_rad: float = 0.02  # a point contradicts a view only where it saw through all this round it
    reconcile_tolerance: float = 0.02  # relative RMSE change taken as noise after a global alignment
    good_fit: float = 0.6  # an ICP schedule that fits this well is not second-guessed (see _refine)
    table_threshold_m: float = 0.005
    min_object_height_m: float = 0.006
    max_object_height_m: float = 0.35
    cluster_eps_m: float = 0.01
    cluster_min_points: int = 15
    object_points: int = 500
    table_points: int = 500
    dense_voxel_m: float = 0.002  # the object's dense cloud: every view's points near it, one per voxel
    table_radius_m: float = 0.25  # table points kept around the object
    roi_radius_m: float = 0.3  # each view is cropped to this radius around its median point
    crop_margin_m: float = 0.1  # table kept around the object for global registration
    yaw_step_deg: float = 10.0
    yaw_hypotheses: int = 3
    scan_points: int = 600  # source crop points scored per yaw and shift
    scan_shift_m: float = 0.03  # shifts along the table searched around the centroids' agreement
    scan_shift_step_m: float = 0.01
    color_tolerance: float = 0.015  # mean RGB difference (0-1) that still counts as the same surface
    plane_iterations: int = 500  # RANSAC trials for one view's table plane
    merged_plane_iterations: int = 1000  # and for the merged cloud's, which holds three views' points
    edge_length_ratio: float = 0.9  # global RANSAC: matched edges agree in length to this ratio
    ransac_confidence: float = 0.999  # global RANSAC stops once this sure of its best hypothesis
    edge_prune_threshold: float = 0.25  # pose graph: loop-closure edges below this weight are dropped
    outlier_neighbours: int = 20  # the object's statistical outlier filter: neighbours per point
    outlier_std_ratio: float = 2.0  # and the distance (in standard deviations) beyond which a point goes
    seed: int = 0


@dataclass
class ViewSet:
    """Partial clouds, each in its own camera frame, and optionally their poses in the reference view."""

    name: str
    clouds: list[PointCloud]
    T_ref_view: np.ndarray | None = None
    reference: int = 0
    view_ids: list[str] = field(default_factory=list)


def views_from_captures(name: str, captures: list[Capture], use_poses: bool = True) -> ViewSet:
    """Back-projected RGB-D captures; poses relative to the first capture when they all have one."""
    clouds = []
    for capture in captures:
        valid = np.isfinite(capture.depth)
        points = capture.intrinsics.backproject(capture.depth)[valid]
        clouds.append(PointCloud(points.astype(np.float32), colors=capture.color[valid]))
    poses = None
    world = [c.T_world_camera for c in captures]
    if use_poses and all(pose is not None for pose in world):
        known = [pose for pose in world if pose is not None]
        reference = invert(known[0])
        poses = np.array([reference @ pose for pose in known])
    return ViewSet(name, clouds, poses, 0, [c.id for c in captures])


RAY_NEIGHBOURS = 32  # measured points looked at around a line of sight


class RegistrationFailed(ValueError):
    """Views that do not overlap or do not align: never merged silently."""


class InitialPoses(NamedTuple):
    """Where refinement starts: `poses` (v, 4, 4) float T_ref_view, and what gave them."""

    poses: np.ndarray
    source: str  # "given poses" or "global registration"


class PairFit(NamedTuple):
    """One view pair refined by ICP: `transform` (4, 4) float maps view `source` into view `target`,
    `information` (6, 6) float is its information matrix, and the fit it started from."""

    source: int
    target: int
    transform: np.ndarray
    information: np.ndarray
    initial_fitness: float
    initial_rmse_m: float


class Reconciliation(NamedTuple):
    """The poses chosen from the candidate reconciliations, by name, with every pair scored under them."""

    name: str  # "pose graph", "pairwise to the reference" or "initial"
    poses: np.ndarray  # (v, 4, 4) float T_ref_view
    edges: list[Edge]


def register(
    views: ViewSet, options: RegistrationOptions = RegistrationOptions(), allow_poor: bool = False
) -> RegistrationResult:
    """Register a view set and extract the object and table from the merged views.

    Phases: prepare each view, initial poses (given, or global registration), ICP on every view pair,
    reconciliation of the pairs into one set of poses, the alignment checks, and extraction.
    Raises RegistrationFailed when a pair does not align, unless `allow_poor` turns that into a warning.
    """
    import open3d as o3d

    o3d.utility.random.seed(options.seed)
    clock = StageClock()
    # Open3D releases the GIL in its kernels, so views and view pairs run on all cores
    with ThreadPoolExecutor(max_workers=usable_cores()) as workers:
        prepared = list(workers.map(lambda cloud: _prepare(cloud, options), views.clouds))
        clock.lap("prepare")
        initial = _initial_poses(views, prepared, options)
        if initial.source == "global registration":
            clock.lap("global_registration")
        pairs = [(i, j) for i in range(len(prepared)) for j in range(i + 1, len(prepared))]
        fits = list(workers.map(lambda pair: _refine_pair(prepared, initial.poses, pair, options), pairs))
    clock.lap("icp")
    chosen = _reconcile(prepared, initial, fits, views.reference, options)
    clock.lap("pose_graph")
    kept = _keep_given_poses(prepared, initial, chosen, options, allow_poor)
    warnings = list(kept.values()) + _alignment_warnings(
        prepared, initial, chosen.edges, options, allow_poor, set(kept)
    )
    merged = [_transformed(view.fine, chosen.poses[k]) for k, view in enumerate(prepared)]
    plane, object_cloud, table_cloud = _extract(merged, options)
    dense = _dense_object(prepared, chosen.poses, object_cloud, options)
    clock.lap("extract")
    return RegistrationResult(
        name=views.name,
        reference=views.reference,
        T_ref_view=chosen.poses,
        edges=chosen.edges,
        table_plane=plane,
        object_cloud=object_cloud,
        table_cloud=table_cloud,
        object_dense=dense,
        merged_views=[_to_cloud(m) for m in merged],
        initial_from=initial.source,
        reconciled_by=chosen.name,
        timing_s=clock.laps,
        warnings=warnings,
    )


def _initial_poses(views: ViewSet, prepared: list[_View], options: RegistrationOptions) -> InitialPoses:
    """The views' given poses when they have them, else a global registration of the prepared views."""
    if views.T_ref_view is not None:
        return InitialPoses(np.asarray(views.T_ref_view, dtype=float), "given poses")
    return InitialPoses(_global_alignment(prepared, views.reference, options), "global registration")


def _refine_pair(
    prepared: list[_View], initial: np.ndarray, pair: tuple[int, int], options: RegistrationOptions
) -> PairFit:
    """ICP of view i onto view j from their initial poses (v, 4, 4) float, with the fit it started from."""
    import open3d as o3d

    i, j = pair
    start = invert(initial[j]) @ initial[i]  # view i into view j
    before = o3d.pipelines.registration.evaluate_registration(
        prepared[i].fine, prepared[j].fine, options.icp_scales_m[-1], start
    )
    transform, information, _, _ = _refine(prepared[i], prepared[j], start, options)
    return PairFit(i, j, transform, information, before.fitness, before.inlier_rmse)


def _reconcile(
    prepared: list[_View],
    initial: InitialPoses,
    fits: list[PairFit],
    reference: int,
    options: RegistrationOptions,
) -> Reconciliation:
    """The first of pose graph, pairwise-to-the-reference and initial poses that leaves no view pair
    worse off than it started.

    Given poses are a measurement and must never be made worse; a global alignment is already refined
    view by view, and RMSE changes within `reconcile_tolerance` are noise there. A pair without inliers
    at the start (views placed apart) cannot be made worse.
    """
    fine = [view.fine for view in prepared]
    candidates = {
        "pose graph": _optimise(initial.poses, fits, reference, options),
        "pairwise to the reference": _spanning(initial.poses, fits, reference),
        "initial": initial.poses,
    }
    tolerance = 0.0 if initial.source == "given poses" else options.reconcile_tolerance
    limits = [f.initial_rmse_m * (1 + tolerance) if f.initial_fitness > 0 else np.inf for f in fits]
    scored = {name: _pair_scores(fine, fits, poses, options) for name, poses in candidates.items()}
    chosen = next(
        (
            name
            for name, scores in scored.items()
            if all(rmse <= limit for limit, (_, rmse) in zip(limits, scores, strict=True))
        ),
        "initial",
    )
    edges = [
        Edge(f.source, f.target, fitness, rmse, f.initial_fitness, f.initial_rmse_m)
        for f, (fitness, rmse) in zip(fits, scored[chosen], strict=True)
    ]
    return Reconciliation(chosen, candidates[chosen], edges)


def _keep_given_poses(
    prepared: list[_View],
    initial: InitialPoses,
    chosen: Reconciliation,
    options: RegistrationOptions,
    allow_poor: bool,
) -> dict[tuple[int, int], str]:
    """With given poses, the pairs that refinement leaves below `min_fitness` (views that see different
    sides of the object overlap little) and that agree under the reconciled poses (which leave no pair
    worse than the given poses did): their table planes coincide and neither view's object stands in
    front of what the other measured. Each is kept, with its warning, by pair; a pair that disagrees
    raises RegistrationFailed naming it and why. Without given poses, or with `allow_poor`, none."""
    poor = [e for e in chosen.edges if e.fitness < options.min_fitness]
    if initial.source != "given poses" or allow_poor:
        return {}
    kept = {}
    for edge in poor:
        disagreement = _disagreement(prepared, chosen.poses, edge.source, edge.target, options)
        if disagreement:
            raise RegistrationFailed(
                f"views {edge.source} and {edge.target} do not align (fitness {edge.fitness:.2f} < "
                f"{options.min_fitness}) and their given poses disagree: {disagreement}"
            )
        kept[(edge.source, edge.target)] = (
            f"views {edge.source} and {edge.target} overlap little (fitness {edge.fitness:.2f} < "
            f"{options.min_fitness}); their given poses are kept: the table planes agree and neither "
            "view's object stands in front of the other's surface"
        )
    return kept


def _disagreement(
    prepared: list[_View], poses: np.ndarray, i: int, j: int, options: RegistrationOptions
) -> str | None:
    """Why views i and j cannot both be right under `poses` (v, 4, 4) float, or None: their table planes
    differ by more than `table_agreement_deg` / `table_agreement_m`, one view's object lies mostly
    outside the other's sight (less than `min_in_sight`), or more than `max_in_front` of its points lie
    `in_front_m` in front of the surface the other view measured along the same line of sight (free
    space that view saw through)."""
    planes = [_plane_moved(prepared[k].plane, poses[k]) for k in (i, j)]
    if planes[0][:3] @ planes[1][:3] < 0:
        planes[1] = -planes[1]
    angle = float(np.degrees(np.arccos(np.clip(planes[0][:3] @ planes[1][:3], -1.0, 1.0))))
    offset = abs(float(planes[0][3] - planes[1][3]))
    if angle > options.table_agreement_deg or offset > options.table_agreement_m:
        return f"their table planes differ by {angle:.1f} degrees and {offset * 1000:.0f} mm"
    for a, b in ((i, j), (j, i)):
        into_b = invert(poses[b]) @ poses[a]
        objects = _standing_object(prepared[a], options) @ into_b[:3, :3].T + into_b[:3, 3]
        sight = sight_lines(objects, np.asarray(prepared[b].fine.points), options)
        if sight.in_sight < options.min_in_sight:
            return f"view {a}'s object lies outside what view {b} saw ({sight.in_sight:.0%} of it in sight)"
        if sight.in_front > options.max_in_front:
            return f"{sight.in_front:.0%} of view {a}'s object points lie in front of what view {b} measured"
    return None


def _standing_object(view: _View, options: RegistrationOptions) -> np.ndarray:
    """(n, 3) the view's largest cluster of points standing on its table (its object, in its frame)."""
    points = np.asarray(view.objects.points)
    standing = view.objects.select_by_index(
        np.flatnonzero(points @ view.plane[:3] + view.plane[3] > 2 * options.min_object_height_m)
    )
    labels = np.asarray(standing.cluster_dbscan(options.cluster_eps_m, options.cluster_min_points))
    if labels.size == 0 or labels.max() < 0:
        return np.zeros((0, 3))
    return np.asarray(standing.points)[labels == np.bincount(labels[labels >= 0]).argmax()]


def _plane_moved(plane: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(4,) the plane (a, b, c, d) of a view's frame in the frame `pose` (4, 4) maps that view into."""
    normal = pose[:3, :3] @ plane[:3]
    return np.append(normal, plane[3] - normal @ pose[:3, 3])


class SightLines(NamedTuple):
    """Points seen from another view's camera: the share along lines of sight it measured, and of those
    the share in front of every surface it measured there."""

    in_sight: float
    in_front: float


def sight_lines(points: np.ndarray, measured: np.ndarray, options: RegistrationOptions) -> SightLines:
    """How `points` (n, 3), in a camera's frame, stand against what that camera measured (`measured`
    (m, 3), same frame): the share of them within `ray_tolerance_rad` of a measured line of sight, and
    of those the share more than `in_front_m` nearer the camera than every surface measured within that
    tolerance: well inside a region the camera saw through, not at a silhouette's edge, where a few
    millimetres of pose error put a point beside the surface."""
    from scipy.spatial import cKDTree

    if not len(points) or not len(measured):
        return SightLines(0.0, 0.0)
    ranges, seen = np.linalg.norm(points, axis=1), np.linalg.norm(measured, axis=1)
    gap, nearest = cKDTree(measured / seen[:, None]).query(
        points / ranges[:, None], k=RAY_NEIGHBOURS, distance_upper_bound=options.ray_tolerance_rad
    )
    along = np.isfinite(gap[:, 0])
    if not along.any():
        return SightLines(0.0, 0.0)
    surface = np.where(np.isfinite(gap), seen[np.minimum(nearest, len(seen) - 1)], np.inf).min(axis=1)
    return SightLines(
        float(along.mean()), float(np.mean(ranges[along] < surface[along] - options.in_front_m))
    )


def _alignment_warnings(
    prepared: list[_View],
    initial: InitialPoses,
    edges: list[Edge],
    options: RegistrationOptions,
    allow_poor: bool,
    kept: set[tuple[int, int]] | None = None,
) -> list[str]:
    """What the caller should know about the alignment; a pair below `min_fitness` raises
    RegistrationFailed unless `allow_poor` or its given poses were `kept` (`_keep_given_poses`)."""
    warnings = []
    if initial.source == "global registration" and not all(view.fine.has_colors() for view in prepared):
        warnings.append(
            "the views have neither poses nor colours: global alignment went by shape alone, and an "
            "object that looks the same turned (a box, a can) can merge wrongly; give poses if they exist"
        )
    for edge in edges:
        if edge.fitness < options.min_fitness and (edge.source, edge.target) not in (kept or set()):
            message = (
                f"views {edge.source} and {edge.target} do not align (fitness {edge.fitness:.2f} < "
                f"{options.min_fitness}); the merge would be wrong"
            )
            if not allow_poor:
                raise RegistrationFailed(message)
            warnings.append(message)
    return warnings


@dataclass
class _View:
    """One view at each coarse ICP scale and at the working resolution, normals facing its camera."""

    coarse: list[Any]  # open3d clouds, one per coarse scale
    fine: Any  # open3d cloud
    objects: Any  # open3d cloud: the fine points standing above the view's table plane
    plane: np.ndarray  # (4,) float: the view's table plane in its own frame, normal towards its camera
    full: np.ndarray  # (n, 3) float: the view's points in its region of interest, at full resolution


def fit_plane(cloud: Any, threshold_m: float, iterations: int) -> tuple[np.ndarray, list[int]]:
    """The dominant plane of an open3d cloud by RANSAC (three points a hypothesis): `plane` (4,) float
    (a, b, c, d) with a unit normal pointing towards the camera at the origin (d >= 0), and the inlier
    indices."""
    plane, inliers = cloud.segment_plane(threshold_m, 3, iterations)
    plane = np.asarray(plane, dtype=float)
    plane /= np.linalg.norm(plane[:3])
    return (-plane if plane[3] < 0 else plane), inliers


def _prepare(cloud: PointCloud, options: RegistrationOptions) -> _View:
    """The view cropped to `roi_radius_m` around what it looks at (the table far away adds cost and,
    for textured tables, repeated patterns), at each coarse scale and at the working resolution."""
    finite = np.isfinite(cloud.points).all(axis=1)
    points = cloud.points[finite]
    if len(points) < 100:
        raise RegistrationFailed("a view holds fewer than 100 points")
    center = np.median(points[:: max(1, len(points) // 20000)], axis=0)
    keep = np.linalg.norm(points - center, axis=1) < options.roi_radius_m
    colors = None if cloud.colors is None else cloud.colors[finite][keep]
    full = PointCloud(points[keep], colors).to_open3d()
    coarse = [_level(full, max(options.voxel_m, scale / 3), options) for scale in options.icp_scales_m[:-1]]
    fine = _level(full, options.voxel_m, options)
    plane, _ = fit_plane(fine, options.table_threshold_m, options.plane_iterations)
    height = np.abs(np.asarray(fine.points) @ plane[:3] + plane[3])
    objects = fine.select_by_index(np.flatnonzero(height > 2 * options.min_object_height_m))
    chosen = objects if len(objects.points) >= options.cluster_min_points else fine
    return _View(coarse, fine, chosen, plane, np.asarray(points[keep], dtype=float))


def _level(cloud: Any, voxel: float, options: RegistrationOptions) -> Any:
    import open3d as o3d

    level = cloud.voxel_down_sample(voxel)
    radius = max(options.normal_radius_m, 3 * voxel)
    level.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=30))
    level.orient_normals_towards_camera_location(np.zeros(3))
    return level


def _fpfh(cloud: Any, options: RegistrationOptions) -> Any:
    import open3d as o3d

    return o3d.pipelines.registration.compute_fpfh_feature(
        cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=options.fpfh_radius_m, max_nn=100)
    )


def _global_alignment(views: list[_View], reference: int, options: RegistrationOptions) -> np.ndarray:
    """Poses T_ref_view without a prior: for each view, hypotheses from FPFH + RANSAC on the object and
    the table around it, and from a search of the rotation about the table normal (the views of an object
    on a table differ mainly by that and a shift along the table); each is refined by ICP and the one
    whose object and surrounding table agree best with the reference, in shape and colour, is kept."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    crops = [_object_crop(v, options) for v in views]
    features = [_fpfh(c, options) for c in crops]
    frames = [_table_frame(v, c, options) for v, c in zip(views, crops, strict=True)]
    poses = np.repeat(np.eye(4)[None], len(views), axis=0)
    target = crops[reference]
    tree = cKDTree(frames[reference].crop)  # the reference crop, scored against by every view
    for k, crop in enumerate(crops):
        if k == reference:
            continue
        ransac = reg.registration_ransac_based_on_feature_matching(
            crop,
            target,
            features[k],
            features[reference],
            True,
            options.ransac_distance_m,
            reg.TransformationEstimationPointToPoint(False),
            3,
            [
                reg.CorrespondenceCheckerBasedOnEdgeLength(options.edge_length_ratio),
                reg.CorrespondenceCheckerBasedOnDistance(options.ransac_distance_m),
            ],
            reg.RANSACConvergenceCriteria(options.ransac_iterations, options.ransac_confidence),
        )
        hypotheses = [ransac.transformation, *_yaw_hypotheses(frames[k], frames[reference], tree, options)]
        best, best_fit = hypotheses[0], -1.0
        for start in hypotheses:
            if not _same_up(start, frames[k], frames[reference]):
                continue  # turned over: the table would be upside down
            transform, _, _, _ = _refine(views[k], views[reference], start, options)
            in_table = invert(frames[reference].T_view_table) @ transform @ frames[k].T_view_table
            fit = _agreement(frames[k], frames[reference], tree, in_table, options)
            if fit > best_fit and _same_up(transform, frames[k], frames[reference]):
                best, best_fit = transform, fit
        poses[k] = best
    return poses


def _object_crop(view: _View, options: RegistrationOptions) -> Any:
    """The view's points within a margin of its object (the whole recorded table would dominate)."""
    center = np.asarray(view.objects.points).mean(axis=0)
    reach = np.linalg.norm(np.asarray(view.objects.points) - center, axis=1).max() + options.crop_margin_m
    points = np.asarray(view.fine.points)
    return view.fine.select_by_index(np.flatnonzero(np.linalg.norm(points - center, axis=1) < reach))


@dataclass
class _TableFrame:
    T_view_table: np.ndarray  # table frame: z up the table normal, origin under the object
    object_xy: np.ndarray  # the object's points in the table frame, (N, 3)
    crop: np.ndarray  # the object and the table around it, in the table frame
    crop_colors: np.ndarray | None  # their colours (0-1), when the view has colours


def _table_frame(view: _View, crop: Any, options: RegistrationOptions) -> _TableFrame:
    plane, _ = fit_plane(view.fine, options.table_threshold_m, options.plane_iterations)
    normal = plane[:3]
    objects = np.asarray(view.objects.points)
    center = objects.mean(axis=0)
    origin = center - (center @ normal + plane[3]) * normal
    x = np.cross(normal, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    frame = np.eye(4)
    frame[:3, :3] = np.column_stack([x, np.cross(normal, x), normal])
    frame[:3, 3] = origin
    crop_points = (np.asarray(crop.points) - origin) @ frame[:3, :3]
    colors = np.asarray(crop.colors) if crop.has_colors() else None
    return _TableFrame(frame, (objects - origin) @ frame[:3, :3], crop_points, colors)


def _same_up(transform: np.ndarray, source: _TableFrame, target: _TableFrame, max_deg: float = 20.0) -> bool:
    """Whether `transform` (source view into target view) keeps the two tables' normals together."""
    up_source = transform[:3, :3] @ source.T_view_table[:3, 2]
    return bool(up_source @ target.T_view_table[:3, 2] > np.cos(np.radians(max_deg)))


def _yaw_hypotheses(
    source: _TableFrame, target: _TableFrame, tree: cKDTree, options: RegistrationOptions
) -> list[np.ndarray]:
    """The best rotations about the table normal, each with its best shift along the table, scored by
    how much of the source crop lands on the target crop with the same colour (a box looks the same
    turned half round; the table's texture around it does not), as source-view-to-target-view
    transforms. Shifts are searched around the one that makes the object centroids agree (partial views
    see different sides, so those centroids differ by centimetres, as much as the texture's cells);
    each distinct peak of the coarse scan is then scanned again finely around itself. `tree` holds
    the target crop."""
    scored_points = _scored_points(source)
    step = max(1, len(scored_points) // options.scan_points)
    scan = _Scan(scored_points[::step], None if source.crop_colors is None else source.crop_colors[::step])
    coarse_step, fine_step = np.radians(options.yaw_step_deg), np.radians(options.yaw_step_deg / 4)
    reach = options.scan_shift_m
    scored = []
    for yaw in np.arange(0, 2 * np.pi, coarse_step):
        centred = target.object_xy.mean(axis=0) - source.object_xy.mean(axis=0) @ _turn(yaw).T
        centred[2] = 0.0  # both stand on the table
        share, shift = scan.best(yaw, centred, reach, options.scan_shift_step_m, target, tree, options)
        scored.append((share, shift, yaw))
    scored.sort(key=lambda item: -item[0])
    peaks: list[tuple] = []
    for item in scored:  # distinct peaks: neighbours of a kept yaw are the same hypothesis
        if all(_angle_between(item[2], other[2]) > 2 * coarse_step for other in peaks):
            peaks.append(item)
        if len(peaks) == options.yaw_hypotheses:
            break
    hypotheses = []
    for _, shift, yaw in peaks:
        near, fine_shift = options.scan_shift_step_m, options.scan_shift_step_m / 4
        fine = [
            (*scan.best(y, shift, near, fine_shift, target, tree, options), y)
            for y in yaw + fine_step * np.arange(-2, 3)
        ]
        _, best_shift, best_yaw = max(fine, key=lambda item: item[0])
        in_table = np.eye(4)
        in_table[:3, :3], in_table[:3, 3] = _turn(best_yaw), best_shift
        hypotheses.append(target.T_view_table @ in_table @ invert(source.T_view_table))
    return hypotheses


@dataclass
class _Scan:
    """A subsample of a source crop, scored against a target crop under many turns and shifts."""

    points: np.ndarray
    colors: np.ndarray | None

    def best(
        self,
        yaw: float,
        centre: np.ndarray,
        reach: float,
        step: float,
        target: _TableFrame,
        tree: cKDTree,
        options: RegistrationOptions,
    ) -> tuple[float, np.ndarray]:
        """(share on the target, shift) for the best shift on a square grid of `step` within `reach`
        of `centre`, the source turned by `yaw` about the table normal."""
        offsets = np.arange(-reach, reach + 1e-9, step)
        shifts = centre + np.array([[dx, dy, 0.0] for dx in offsets for dy in offsets])
        moved = (self.points @ _turn(yaw).T)[None] + shifts[:, None]
        colors = None if self.colors is None else np.tile(self.colors, (len(shifts), 1))
        same = _same_surface(moved.reshape(-1, 3), colors, target, tree, options).reshape(len(shifts), -1)
        shares = same.mean(axis=1)
        best = int(np.argmax(shares))
        return float(shares[best]), shifts[best]


def _turn(yaw: float) -> np.ndarray:
    return np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])


def _angle_between(a: float, b: float) -> float:
    return abs((a - b + np.pi) % (2 * np.pi) - np.pi)


def _agreement(
    source: _TableFrame,
    target: _TableFrame,
    tree: cKDTree,
    in_table: np.ndarray,
    options: RegistrationOptions,
) -> float:
    """Share of the source crop on the target crop after `in_table` (a transform between the two table
    frames)."""
    moved = _scored_points(source) @ in_table[:3, :3].T + in_table[:3, 3]
    return float(_same_surface(moved, source.crop_colors, target, tree, options).mean())


def _scored_points(frame: _TableFrame) -> np.ndarray:
    """The crop when it has colours (the table's texture tells turned views apart), else the object's
    points alone (a plain table matches itself under any turn and would outvote the object)."""
    return frame.crop if frame.crop_colors is not None else frame.object_xy


def _same_surface(
    moved: np.ndarray,
    colors: np.ndarray | None,
    target: _TableFrame,
    tree: cKDTree,
    options: RegistrationOptions,
) -> np.ndarray:
    """Whether each moved source point lies within the RANSAC distance of the target crop, and has the
    same colour when both have colours."""
    return _landing(moved, colors, tree, target.crop_colors, options.ransac_distance_m, options)


def _landing(
    moved: np.ndarray,
    colors: np.ndarray | None,
    tree: cKDTree,
    target_colors: np.ndarray | None,
    distance: float,
    options: RegistrationOptions,
) -> np.ndarray:
    """Whether each moved point has a target point (in `tree`) within `distance`, of the same colour
    (within `color_tolerance`) when both sides have colours."""
    found, index = tree.query(moved, distance_upper_bound=distance)
    matched = np.isfinite(found)
    if colors is None or target_colors is None:
        return matched
    same = np.zeros(len(moved), bool)
    difference = np.abs(colors[matched] - target_colors[index[matched]]).mean(axis=1)
    same[matched] = difference < options.color_tolerance
    return same


def _refine(
    source: _View, target: _View, start: np.ndarray, options: RegistrationOptions
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Coarse-to-fine ICP: coloured when both views have colours, else point-to-point (point-to-plane
    spins a scene of a table and a round object about its axis, a direction it cannot observe). Each
    schedule from the coarsest, the next one, ... the finest alone is run from the start, and the result
    that fits best at the finest scale is kept, never one worse than the start. The fit is the share of
    points landing on the target with the same colour (a slide along the table misplaces its texture),
    or without colours the share of the object's points landing on the target (the table fits a slid
    alignment too; objects do not). Returns the transform, its information matrix, fitness and inlier
    RMSE."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    final = options.icp_scales_m[-1]
    fit = _FitScore(source, target, options)
    transform, best = start, fit(start)
    for k in range(len(options.icp_scales_m)):  # coarsest first; a coarse pass can slide off
        try:
            candidate = _icp(source, target, start, options, options.icp_scales_m[k:])
        except RuntimeError:  # Open3D: no correspondences at this distance from the start
            continue
        score = fit(candidate)
        if score > best + 1e-6:
            transform, best = candidate, score
        if best >= options.good_fit:
            break
    check = reg.evaluate_registration(source.fine, target.fine, final, transform)
    info = reg.get_information_matrix_from_point_clouds(source.fine, target.fine, final, transform)
    return transform, info, check.fitness, check.inlier_rmse


class _FitScore:
    """How well a transform puts the source view on the target, at the finest ICP scale."""

    def __init__(self, source: _View, target: _View, options: RegistrationOptions) -> None:
        self.options = options
        colored = options.use_color and source.fine.has_colors() and target.fine.has_colors()
        chosen = source.fine if colored else source.objects
        self.points = np.asarray(chosen.points)
        self.colors = np.asarray(chosen.colors) if colored else None
        self.target_colors = np.asarray(target.fine.colors) if colored else None
        self.tree = cKDTree(np.asarray(target.fine.points))

    def __call__(self, transform: np.ndarray) -> float:
        moved = self.points @ transform[:3, :3].T + transform[:3, 3]
        final = self.options.icp_scales_m[-1]
        landed = _landing(moved, self.colors, self.tree, self.target_colors, final, self.options)
        return float(landed.mean())


def _icp(
    source: _View, target: _View, start: np.ndarray, options: RegistrationOptions, scales: tuple[float, ...]
) -> np.ndarray:
    import open3d as o3d

    reg = o3d.pipelines.registration
    colored = options.use_color and source.fine.has_colors() and target.fine.has_colors()
    criteria = reg.ICPConvergenceCriteria(max_iteration=options.icp_iterations)
    levels = dict(
        zip(
            options.icp_scales_m,
            [*zip(source.coarse, target.coarse, strict=True), (source.fine, target.fine)],
            strict=True,
        )
    )
    transform = start
    for distance in scales:
        a, b = levels[distance]
        if colored:
            estimation = reg.TransformationEstimationForColoredICP()
            result = reg.registration_colored_icp(a, b, distance, transform, estimation, criteria)
        else:
            estimation = reg.TransformationEstimationPointToPoint()
            result = reg.registration_icp(a, b, distance, transform, estimation, criteria)
        transform = result.transformation
    return transform


def _optimise(
    initial: np.ndarray, fits: list[PairFit], reference: int, options: RegistrationOptions
) -> np.ndarray:
    """Multiway registration: the pose graph over all refined pairs, optimised with the reference view
    fixed; `initial` (v, 4, 4) float in, the optimised (v, 4, 4) float T_ref_view out."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    graph = reg.PoseGraph()
    for pose in initial:
        graph.nodes.append(reg.PoseGraphNode(pose))
    for fit in fits:
        # an edge maps the source view into the target view: T_j^-1 T_i
        graph.edges.append(
            reg.PoseGraphEdge(fit.source, fit.target, fit.transform, fit.information, uncertain=False)
        )
    reg.global_optimization(
        graph,
        reg.GlobalOptimizationLevenbergMarquardt(),
        reg.GlobalOptimizationConvergenceCriteria(),
        reg.GlobalOptimizationOption(
            max_correspondence_distance=options.icp_scales_m[-1],
            edge_prune_threshold=options.edge_prune_threshold,
            reference_node=reference,
        ),
    )
    poses = np.array([np.asarray(node.pose) for node in graph.nodes])
    return np.einsum("ij,njk->nik", invert(poses[reference]), poses)  # the reference view is the identity


def _pair_scores(
    fine: list[Any], fits: list[PairFit], poses: np.ndarray, options: RegistrationOptions
) -> list[tuple[float, float]]:
    """(fitness, inlier RMSE) of every view pair under `poses` (v, 4, 4) float, at the finest ICP scale."""
    import open3d as o3d

    evaluate = o3d.pipelines.registration.evaluate_registration
    scores = []
    for fit in fits:
        relative = invert(poses[fit.target]) @ poses[fit.source]
        result = evaluate(fine[fit.source], fine[fit.target], options.icp_scales_m[-1], relative)
        scores.append((result.fitness, result.inlier_rmse))
    return scores


def _spanning(initial: np.ndarray, fits: list[PairFit], reference: int) -> np.ndarray:
    """Each view placed by its own refined pair with the reference view: (v, 4, 4) float T_ref_view."""
    poses = initial.copy()
    for fit in fits:
        if fit.target == reference:
            poses[fit.source] = fit.transform
        elif fit.source == reference:
            poses[fit.target] = invert(fit.transform)
    return poses


def _transformed(cloud: Any, pose: np.ndarray) -> Any:
    import copy

    moved = copy.deepcopy(cloud)
    moved.transform(pose)
    return moved


def _extract(merged: list[Any], options: RegistrationOptions) -> tuple[np.ndarray, PointCloud, PointCloud]:
    """Table plane, object cluster above it, and the two clouds at their target sizes."""

    everything = merged[0]
    for cloud in merged[1:]:
        everything = everything + cloud
    everything = everything.voxel_down_sample(options.voxel_m)
    plane, table_index = fit_plane(everything, options.table_threshold_m, options.merged_plane_iterations)
    points = np.asarray(everything.points)
    height = points @ plane[:3] + plane[3]
    above = np.flatnonzero((height > options.min_object_height_m) & (height < options.max_object_height_m))
    candidates = everything.select_by_index(above)
    labels = np.asarray(candidates.cluster_dbscan(options.cluster_eps_m, options.cluster_min_points))
    if labels.size == 0 or labels.max() < 0:
        raise RegistrationFailed("no object above the table plane")
    # the object stands out of the table: the cluster with the most points well above it
    tall = height[above] > 3 * options.min_object_height_m
    chosen = np.bincount(labels[(labels >= 0) & tall], minlength=labels.max() + 1).argmax()
    obj = candidates.select_by_index(np.flatnonzero(labels == chosen))
    obj, _ = obj.remove_statistical_outlier(options.outlier_neighbours, options.outlier_std_ratio)
    table = everything.select_by_index(table_index)
    center = np.asarray(obj.points).mean(axis=0)
    near = np.linalg.norm(np.asarray(table.points) - center, axis=1) < options.table_radius_m
    table = table.select_by_index(np.flatnonzero(near))
    obj = _at_most(obj, options.object_points)
    table = _at_most(table, options.table_points)
    return plane, _to_cloud(obj), _to_cloud(table)


def _dense_object(
    views: list[_View], poses: np.ndarray, object_cloud: PointCloud, options: RegistrationOptions
) -> PointCloud:
    """The object at full resolution: every view's points (in the reference frame, `poses` (v, 4, 4))
    within `voxel_m` of the extracted object's points, one per `dense_voxel_m` voxel. The extracted
    object has `object_points` points for the planners' searches; checks at a chosen pose want the
    surface between them."""
    from scipy.spatial import cKDTree

    tree = cKDTree(object_cloud.points)
    merged = np.vstack(
        [view.full @ pose[:3, :3].T + pose[:3, 3] for view, pose in zip(views, poses, strict=True)]
    )
    low, high = (
        object_cloud.points.min(axis=0) - options.voxel_m,
        object_cloud.points.max(axis=0) + options.voxel_m,
    )
    merged = merged[((merged >= low) & (merged <= high)).all(axis=1)]
    distance, _ = tree.query(merged, distance_upper_bound=options.voxel_m)
    near = merged[np.isfinite(distance)]
    _, first = np.unique(np.floor(near / options.dense_voxel_m).astype(np.int64), axis=0, return_index=True)
    return PointCloud(near[np.sort(first)].astype(np.float32))


def _at_most(cloud: Any, count: int) -> Any:
    return cloud.farthest_point_down_sample(count) if len(cloud.points) > count else cloud


def _to_cloud(cloud: Any) -> PointCloud:
    colors = (np.asarray(cloud.colors) * 255).round().astype(np.uint8) if cloud.has_colors() else None
    normals = np.asarray(cloud.normals, dtype=np.float32) if cloud.has_normals() else None
    return PointCloud(np.asarray(cloud.points, dtype=np.float32), colors=colors, normals=normals)
