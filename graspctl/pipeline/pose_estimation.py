"""Known objects' 6-D poses from detections (`graspctl estimate-poses`): for each detection, the class
and pose of the known model that best explains its measured points.

Per detection and candidate model (models whose size can hold what the detection shows):
1. hypotheses: the rotations that lay the model's box axes along the detection's principal axes
   (`aligned_starts`) and every rotation of a grid over SO(3) (90-degree steps), each placed so that
   the model's camera-facing side lies on the detection's points, the nearest of them moved by a few
   symmetric ICP steps, ranked by how near the seen points and the model's seen side lie to each
   other (`coarse_fit`);
2. for the models with the nearest hypotheses, nearest first, ICP refinement of their best few, point
   to plane, coarse then fine, until a pose verifies `GOOD_SCORE`;
3. verification against the measured depth: the model is rendered from the camera at the pose, and of
   the pixels where it shows, those within `agree_m` of the measured depth agree, those in front of the
   measured depth by more than that contradict it (the camera would have seen the model there), and
   those behind it are hidden by something else and count for nothing. The score is the share of
   unhidden model pixels that agree times the share of the detection's own pixels the model explains.
The best-scoring model and pose win; below `min_score` the detection keeps its cuboid and gets no
model, since a wrong model would mislead the planners' CAD checks more than no model.

A pose is reported modulo the model's symmetry: among the rotations that map the model onto itself
(found once per model, `model_symmetries`), the one that leaves the pose's rotation nearest to the
camera's axes is applied, so that equal objects get equal poses.
"""

from __future__ import annotations

import hashlib
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from graspctl.core.capture import Capture
from graspctl.core.cuboid import Cuboid
from graspctl.core.detection import Detection
from graspctl.core.option_checks import at_least, positive, within
from graspctl.core.transforms import axis_rotations
from graspctl.errors import InputError
from graspctl.io.cache import cache_folder, read_entry, write_entry
from graspctl.io.mesh_files import read_mesh

MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off")
YCB_MESH = "textured_simple_reoriented.obj"  # the pybullet YCB folders' visual mesh


@dataclass(frozen=True)
class PoseOptions:
    voxel_m: float = 0.004  # model and detection points are thinned to this spacing
    orientation_steps: int = 4  # the hypotheses' rotation grid: steps of 360/this about each axis
    screened: int = 6  # at most this many models, nearest the points first, refined and verified
    refined: int = 4  # best hypotheses per model refined by ICP and verified
    agree_m: float = 0.005  # rendered and measured depth this close agree
    min_score: float = 0.5  # below this the detection gets no model
    size_margin: float = 1.3  # a model is tried when the detection's extent fits in its own x this
    edge_px: int = 2  # mask pixels this near the mask's edge are left out (flying pixels)
    seed: int = 0

    def __post_init__(self) -> None:
        positive("voxel_m", self.voxel_m)
        within("orientation_steps", self.orientation_steps, 2, 24)
        within("refined", self.refined, 1, 100)
        within("screened", self.screened, 1, 1000)
        positive("agree_m", self.agree_m)
        within("min_score", self.min_score, 0.0, 1.0)
        at_least("size_margin", self.size_margin, 1.0)
        within("edge_px", self.edge_px, 0, 20)


@dataclass
class PoseModel:
    """One known object: its mesh (model frame, metres), surface samples with normals at the options'
    spacing, its box and its symmetries (rotations (k, 3, 3) mapping it onto itself)."""

    name: str
    source: Path
    vertices: np.ndarray  # (V, 3)
    triangles: np.ndarray  # (T, 3)
    points: np.ndarray  # (n, 3) surface samples
    normals: np.ndarray  # (n, 3)
    box_extents: np.ndarray  # (3,) the model's smallest box, along the axes of `box_pose`
    box_pose: np.ndarray  # (4, 4) that box's frame in the model's frame
    symmetries: np.ndarray = field(default_factory=lambda: np.eye(3)[None])
    orientations: dict[int, np.ndarray] = field(default_factory=dict)  # `start_rotations`, by grid steps
    alignments: np.ndarray | None = None  # `aligned_starts`' rotations into the box's frame, on first use
    raycasting: Any = None  # Open3D RaycastingScene of the mesh in its own frame, built on first use
    field: DistanceField | None = None  # distances to `points` on a grid, built on first use

    def start_rotations(self, steps: int) -> np.ndarray:
        """(k, 3, 3) the rotations the coarse fit starts from: the grid of `steps` per turn, less those
        that place this model as an earlier one does (`distinct_rotations`); found once per grid."""
        with _BUILDING:
            if steps not in self.orientations:
                self.orientations[steps] = distinct_rotations(_grid(steps), self.symmetries)
            return self.orientations[steps]

    def aligned_starts(self, seen_axes: np.ndarray) -> np.ndarray:
        """(k, 3, 3) the model-to-camera rotations that lay the model's box axes along the detection's
        principal axes `seen_axes` (3, 3), rows largest spread first, camera frame: every axis to every
        axis either way round, less those that place this model as an earlier one does."""
        with _BUILDING:
            if self.alignments is None:
                self.alignments = distinct_rotations(
                    _SIGNED_PERMUTATIONS @ self.box_pose[:3, :3].T, self.symmetries
                )
        # R = E^T A: A takes the model's frame to the seen axes' frame, E^T that frame to the camera's;
        # E^T A and E^T A' place the model alike exactly when A and A' do, so the distinct A are found once
        return seen_axes.T @ self.alignments

    def __getstate__(self) -> dict:
        return self.__dict__ | {
            "raycasting": None,
            "field": None,
        }  # a worker builds its own


@dataclass(frozen=True)
class DistanceField:
    """Distance to the nearest of some points (n, 3), and which one it is, on a voxel grid around them:
    lookups for many points at once without a tree (true to a voxel's diagonal)."""

    origin: np.ndarray  # (3,) the first voxel's corner
    voxel_m: float
    distance: np.ndarray  # (X, Y, Z) float32
    nearest: np.ndarray  # (X, Y, Z) int32 index into the points

    @classmethod
    def around(cls, points: np.ndarray, voxel_m: float, margin_m: float) -> DistanceField:
        from scipy.ndimage import distance_transform_edt

        origin = points.min(axis=0) - margin_m - voxel_m
        cells = np.floor((points - origin) / voxel_m).astype(int)
        shape = tuple(int(v) for v in cells.max(axis=0) + int(np.ceil(margin_m / voxel_m)) + 2)
        owner = np.full(shape, -1, np.int32)
        owner[tuple(cells.T)] = np.arange(len(points), dtype=np.int32)
        distance, index = distance_transform_edt(owner < 0, sampling=voxel_m, return_indices=True)
        nearest = owner[tuple(index)]
        return cls(origin, voxel_m, distance.astype(np.float32), nearest)

    def query(self, points: np.ndarray, cap: float) -> tuple[np.ndarray, np.ndarray]:
        """(m,) distances of points (m, 3) to the nearest point, at most `cap` (off the grid: `cap`), and
        (m,) that point's index (-1 off the grid)."""
        x, y, z = np.floor((points - self.origin) / self.voxel_m).astype(np.int64).T
        size_x, size_y, size_z = self.distance.shape
        inside = (x >= 0) & (x < size_x) & (y >= 0) & (y < size_y) & (z >= 0) & (z < size_z)
        cell = np.where(inside, (x * size_y + y) * size_z + z, 0)
        distance = np.where(inside, np.minimum(self.distance.ravel()[cell], cap), cap)
        nearest = np.where(inside, self.nearest.ravel()[cell], -1)
        return distance, nearest


class ModelLibrary:
    """The known objects: every mesh file in the given folders (named by its stem), and every folder
    laid out as a pybullet YCB object (`<name>/textured_simple_reoriented.obj` with its URDF scale)."""

    def __init__(self, folders: list[Path], options: PoseOptions = PoseOptions()) -> None:
        self.options = options
        self.models: dict[str, PoseModel] = {}
        for folder in folders:
            folder = Path(folder)
            if not folder.is_dir():
                raise InputError(folder, "models folder not found")
            found = _model_files(folder)
            if not found:
                raise InputError(folder, f"no mesh files ({', '.join(MESH_SUFFIXES)}) or YCB folders")
            for name, (path, scale) in found.items():
                vertices, triangles = read_mesh(path)
                self.models.setdefault(name, _pose_model(name, path, vertices * scale, triangles, options))

    def __len__(self) -> int:
        return len(self.models)


def _model_files(folder: Path) -> dict[str, tuple[Path, float]]:
    """name -> (mesh file, scale) for the models of one folder."""
    found: dict[str, tuple[Path, float]] = {}
    for path in sorted(folder.iterdir()):
        if path.is_file() and path.suffix.lower() in MESH_SUFFIXES:
            found[path.stem] = (path, 1.0)
        elif path.is_dir() and (path / YCB_MESH).is_file():
            found[path.name] = (path / YCB_MESH, _urdf_scale(path / "model.urdf"))
    return found


def _urdf_scale(urdf: Path) -> float:
    """The visual mesh's uniform scale in a pybullet object URDF (1 without one)."""
    if not urdf.is_file():
        return 1.0
    import xml.etree.ElementTree as ET

    try:
        mesh = ET.parse(urdf).getroot().find(".//visual//mesh")
        values = [float(v) for v in (mesh.get("scale", "1 1 1") if mesh is not None else "1").split()]
    except (ET.ParseError, ValueError) as err:
        raise InputError(urdf, f"not a readable object URDF ({err})") from None
    if not values or any(v <= 0 for v in values) or max(values) - min(values) > 1e-9:
        raise InputError(urdf, "the mesh scale must be one positive value for all axes")
    return values[0]


def _pose_model(
    name: str, source: Path, vertices: np.ndarray, triangles: np.ndarray, options: PoseOptions
) -> PoseModel:
    """The model of one mesh: its surface samples, box and symmetries computed once and then kept in
    the cache folder (`$GRASPCTL_CACHE`, else ~/.cache/graspctl), keyed by the mesh and the options."""
    digest = hashlib.sha256(f"{MODEL_CACHE_VERSION}|{options.voxel_m}|{options.seed}".encode())
    digest.update(np.ascontiguousarray(vertices, dtype=float).tobytes())
    digest.update(np.ascontiguousarray(triangles, dtype=np.int64).tobytes())
    path = cache_folder() / "pose_models" / f"{digest.hexdigest()[:20]}.npz"
    samples = _read_samples(path)
    if samples is None:
        samples = model_samples(vertices, triangles, options)
        _write_samples(path, samples)
    return PoseModel(
        name,
        source,
        vertices,
        triangles,
        samples.points,
        samples.normals,
        samples.box_extents,
        samples.box_pose,
        samples.symmetries,
    )


@dataclass(frozen=True)
class ModelSamples:
    """What pose estimation computes from a mesh once (`model_samples`)."""

    points: np.ndarray  # (n, 3) surface samples at the options' spacing
    normals: np.ndarray  # (n, 3)
    box_extents: np.ndarray  # (3,)
    box_pose: np.ndarray  # (4, 4) the smallest box's frame in the model's frame
    symmetries: np.ndarray  # (k, 3, 3), identity first


def model_samples(vertices: np.ndarray, triangles: np.ndarray, options: PoseOptions) -> ModelSamples:
    """A mesh's (vertices (V, 3), triangles (T, 3)) surface samples with normals (about four per
    `voxel_m` square, thinned to one per `voxel_m` voxel), its smallest box and its symmetries."""
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(triangles)
    )
    area = mesh.get_surface_area()
    count = int(np.clip(4 * area / options.voxel_m**2, 500, 20_000))
    o3d.utility.random.seed(options.seed)
    cloud = mesh.sample_points_uniformly(count, use_triangle_normal=True).voxel_down_sample(options.voxel_m)
    # the box's axes from the smallest box of the surface samples (a scan's many vertices make that
    # search slow), its size from every vertex
    box = o3d.geometry.OrientedBoundingBox.create_from_points_minimal(cloud.points)
    axes = np.asarray(box.R, dtype=float).copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    local = vertices @ axes
    low, high = local.min(axis=0), local.max(axis=0)
    box_pose = np.eye(4)
    box_pose[:3, :3], box_pose[:3, 3] = axes, axes @ ((low + high) / 2)
    points = np.asarray(cloud.points)
    return ModelSamples(
        points, np.asarray(cloud.normals), high - low, box_pose, model_symmetries(points, options.voxel_m)
    )


def _write_samples(path: Path, samples: ModelSamples) -> None:
    write_entry(path, {name: getattr(samples, name) for name in ModelSamples.__dataclass_fields__})


def _read_samples(path: Path) -> ModelSamples | None:
    """The cached samples, or None when there are none or the entry is damaged (then computed again)."""
    arrays = read_entry(path, ModelSamples.__dataclass_fields__)
    if arrays is None:
        return None
    try:
        samples = ModelSamples(**{name: array.astype(float) for name, array in arrays.items()})
    except (TypeError, ValueError):
        return None
    shapes_ok = (
        samples.points.ndim == 2
        and samples.points.shape[1:] == (3,)
        and samples.normals.shape == samples.points.shape
        and len(samples.points) > 0
        and samples.box_extents.shape == (3,)
        and samples.box_pose.shape == (4, 4)
        and samples.symmetries.ndim == 3
        and samples.symmetries.shape[1:] == (3, 3)
        and len(samples.symmetries) > 0
    )
    return samples if shapes_ok else None


def model_symmetries(points: np.ndarray, spacing: float) -> np.ndarray:
    """The rotations (k, 3, 3), identity first, that map a model's surface points (n, 3) onto themselves
    within `spacing` (95 % of the turned points that near a point of the model): turns in 30-degree
    steps about its principal axes through its centroid (a box keeps its half turns, a can every
    step about its axis)."""
    centre = points.mean(axis=0)
    local = points - centre
    _, _, axes = np.linalg.svd(local, full_matrices=False)
    tree = cKDTree(local)
    found = [np.eye(3)]
    for axis in axes:
        for angle in np.radians(np.arange(30, 360, 30)):
            rotation = _axis_rotation(axis, angle)
            distance, _ = tree.query(local @ rotation.T)
            if np.percentile(distance, 95) < spacing and not any(
                np.allclose(rotation, r, atol=1e-6) for r in found
            ):
                found.append(rotation)
    return np.array(found)


def distinct_rotations(rotations: np.ndarray, symmetries: np.ndarray) -> np.ndarray:
    """Of the model-to-camera rotations (k, 3, 3), those that place the model differently: a rotation
    within `SAME_ROTATION_RAD` of an earlier one turned by one of the model's symmetries (s, 3, 3),
    R_j S, puts the same surface in the same place and is dropped. Returns (k', 3, 3), in order."""
    # the angle between R_i and R_j S from the trace of R_i^T R_j S
    traces = np.einsum("iab,jac,sbc->ijs", rotations, rotations, symmetries, optimize=True)
    same = traces.max(axis=2) > 1 + 2 * np.cos(SAME_ROTATION_RAD)
    kept: list[int] = []
    for i in range(len(rotations)):
        if not any(same[i, j] for j in kept):
            kept.append(i)
    return rotations[kept]


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@dataclass
class PoseEstimate:
    """What the estimator found for one detection: the chosen model (None when none scored
    `min_score`), its pose (4x4 model to camera), its score and the best score of every model refined."""

    object_id: str
    model: str | None
    pose: np.ndarray | None
    score: float
    scores: dict[str, float]


@dataclass
class PoseResult:
    detections: list[Detection]  # the input detections, with class, mesh, pose and cuboid where found
    estimates: list[PoseEstimate]
    timing_s: dict[str, float]


def estimate_poses(
    capture: Capture,
    detections: list[Detection],
    library: ModelLibrary,
    options: PoseOptions | None = None,
    mesh_names: dict[str, str] | None = None,
    threads: int = 1,
) -> PoseResult:
    """Class and pose of every detection (see the module's description). `mesh_names` maps a model's
    name to the mesh reference written into its detections (default: the model's file). With
    `threads` > 1 that many detections are estimated at once (numpy, scipy and Open3D work outside
    Python's lock); each detection's estimate is its own, so the results are the same."""
    options = options or library.options
    start = time.perf_counter()
    with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):
        estimates = _estimates(capture, detections, library, options, threads)
    out = []
    for detection, estimate in zip(detections, estimates, strict=True):
        if estimate.model is None or estimate.pose is None:
            out.append(detection)
            continue
        model = library.models[estimate.model]
        reference = (mesh_names or {}).get(model.name, str(model.source))
        out.append(
            replace(
                detection,
                class_name=model.name,
                pose=estimate.pose,
                mesh=reference,
                pose_score=estimate.score,
                cuboid=model_cuboid(model, estimate.pose),
            )
        )
    return PoseResult(out, estimates, {"total": time.perf_counter() - start})


def _estimates(
    capture: Capture, detections: list[Detection], library: ModelLibrary, options: PoseOptions, threads: int
) -> list[PoseEstimate]:
    """Each detection's estimate, in order; `threads` at once, the largest detections first (they take
    longest, so that the threads finish together)."""
    cloud = capture.intrinsics.backproject(capture.depth)  # (H, W, 3), shared by the detections

    def estimate_one(detection: Detection) -> PoseEstimate:
        points, pixels = detection_points(capture, cloud, detection, options)
        return _estimate_one(detection.object_id, points, pixels, capture, library, options)

    if threads <= 1 or len(detections) <= 1:
        return [estimate_one(detection) for detection in detections]
    sizes = [int(d.mask.sum()) if d.mask is not None else 0 for d in detections]
    order = sorted(range(len(detections)), key=lambda i: -sizes[i])
    with ThreadPoolExecutor(min(threads, len(detections))) as pool:
        done = dict(zip(order, pool.map(estimate_one, [detections[i] for i in order]), strict=True))
    return [done[i] for i in range(len(detections))]


def model_cuboid(model: PoseModel, pose: np.ndarray) -> Cuboid:
    """The model's smallest box at `pose` (4x4 model to camera), in the camera frame."""
    box = pose @ model.box_pose
    return Cuboid.from_pose_extents(box[:3, :3], box[:3, 3], model.box_extents)


def detection_points(
    capture: Capture, cloud: np.ndarray, detection: Detection, options: PoseOptions
) -> tuple[np.ndarray, np.ndarray]:
    """The detection's measured points (n, 3) in the camera frame and their pixels (n, 2) as (row,
    column), from the capture's back-projected depth `cloud` (H, W, 3): its mask less `edge_px` at the
    border, else the depth inside its cuboid."""
    import cv2

    valid = np.isfinite(capture.depth)
    if detection.mask is not None and detection.mask.any():
        mask = detection.mask.astype(bool)
        if options.edge_px:
            kernel = np.ones((2 * options.edge_px + 1,) * 2, np.uint8)
            eroded = cv2.erode(mask.astype(np.uint8), kernel) > 0
            mask = eroded if eroded.sum() >= 50 else mask
        chosen = mask & valid
    else:
        chosen = valid.copy()
        chosen[valid] = detection.cuboid.contains(cloud[valid], tol=0.005)
    rows, cols = np.nonzero(chosen)
    return cloud[rows, cols].astype(float), np.stack([rows, cols], axis=1)


def _estimate_one(
    object_id: str,
    points: np.ndarray,
    pixels: np.ndarray,
    capture: Capture,
    library: ModelLibrary,
    options: PoseOptions,
) -> PoseEstimate:
    if len(points) < 30:
        return PoseEstimate(object_id, None, None, 0.0, {})
    import open3d as o3d

    scene = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).voxel_down_sample(options.voxel_m)
    seen_points = np.asarray(scene.points)
    if len(seen_points) < MIN_SEEN_POINTS:  # too small a surface to place a model on
        return PoseEstimate(object_id, None, None, 0.0, {})
    seen, seen_axes = _principal_spans(seen_points)
    seen_field = seen_distances(seen_points)
    window = _window(pixels, capture.depth.shape, margin=20)
    hypotheses = []
    for model in library.models.values():
        if np.any(seen > np.sort(model.box_extents)[::-1] * options.size_margin + 2 * options.voxel_m):
            continue  # the detection shows more than this model holds
        rotations = np.concatenate(
            [model.aligned_starts(seen_axes), model.start_rotations(options.orientation_steps)]
        )
        found = coarse_fit(model, seen_points, rotations, options, seen_field)
        hypotheses.append((float(found[2][0]), model.name, found))
    # only the models whose hypotheses come nearest the points are refined and verified, nearest first
    hypotheses.sort(key=lambda h: h[0])
    fits: dict[str, tuple[float, np.ndarray]] = {}
    moving = _thinned(scene, ICP_POINTS, options.seed)
    for _, name, (rotations, translations, _) in hypotheses[: options.screened]:
        model = library.models[name]
        fits[name] = _refine(model, moving, rotations, translations, capture, pixels, window, options)
        if fits[name][0] >= GOOD_SCORE:
            break  # as within a model: a pose verified this well is not searched further
    scores = {name: score for name, (score, _) in fits.items()}
    if not fits or max(scores.values()) < options.min_score:
        return PoseEstimate(object_id, None, None, max(scores.values(), default=0.0), scores)
    name = max(scores, key=lambda n: scores[n])
    score, pose = fits[name]
    pose = canonical_pose(pose, library.models[name])
    return PoseEstimate(object_id, name, pose, score, scores)


def _thinned(cloud: Any, count: int, seed: int) -> Any:
    """The Open3D point cloud, or `count` of its points drawn at random (the same for the same seed)."""
    import open3d as o3d

    points = np.asarray(cloud.points)
    if len(points) <= count:
        return cloud
    chosen = np.sort(np.random.default_rng(seed).choice(len(points), count, replace=False))
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[chosen]))


def _principal_spans(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The extents (3,) of the points (n, 3) along their principal axes, large to small (2.5th-97.5th
    percentile spans, so that stray points do not count), and those axes (3, 3), one per row, largest
    variance first, a right-handed frame."""
    local = points - points.mean(axis=0)
    _, _, axes = np.linalg.svd(local, full_matrices=False)
    axes[2] *= np.sign(np.linalg.det(axes))  # the smallest axis's sign is arbitrary
    spread = local @ axes.T
    return np.sort(np.percentile(spread, 97.5, axis=0) - np.percentile(spread, 2.5, axis=0))[::-1], axes


def _refine(
    model: PoseModel,
    scene: object,
    rotations: np.ndarray,
    translations: np.ndarray,
    capture: Capture,
    pixels: np.ndarray,
    window: tuple[int, int, int, int],
    options: PoseOptions,
) -> tuple[float, np.ndarray]:
    """The best verified model-to-camera pose (4x4) and its score, from the `refined` first of the
    model's hypotheses (`coarse_fit`'s, best first): each refined by ICP of the detection's points onto
    the model (the seen points all have a counterpart on the model, not the other way round) and
    verified against the depth. Stops early once one scores `GOOD_SCORE`."""
    import open3d as o3d

    registration = o3d.pipelines.registration
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model.points))
    target.normals = o3d.utility.Vector3dVector(model.normals)
    best: tuple[float, np.ndarray] | None = None
    for rotation, translation in zip(
        rotations[: options.refined], translations[: options.refined], strict=True
    ):
        start = np.eye(4)  # camera to model: the inverse of the hypothesis
        start[:3, :3], start[:3, 3] = rotation.T, -rotation.T @ translation
        transform = start
        for scale in (4.0, 1.5):
            transform = registration.registration_icp(
                scene,
                target,
                scale * options.voxel_m,
                transform,
                registration.TransformationEstimationPointToPlane(),
                registration.ICPConvergenceCriteria(max_iteration=ICP_ITERATIONS),
            ).transformation
        pose = np.linalg.inv(np.asarray(transform))
        score = verify(model, pose, capture, pixels, window, options)
        if best is None or score > best[0]:
            best = (score, pose)
        if score >= GOOD_SCORE:
            break
    assert best is not None
    return best


def seen_distances(seen: np.ndarray) -> DistanceField:
    """The distance field of a detection's points (n, 3), out to `COARSE_CAP_M` around them, at
    `SEEN_FIELD_VOXEL_M` or coarser for a large detection (at most about `SEEN_FIELD_CELLS` voxels)."""
    span = float(np.ptp(seen, axis=0).max()) + 2 * COARSE_CAP_M
    voxel = max(SEEN_FIELD_VOXEL_M, span / SEEN_FIELD_CELLS ** (1 / 3))
    return DistanceField.around(seen, voxel, COARSE_CAP_M)


def coarse_fit(
    model: PoseModel,
    seen: np.ndarray,
    rotations: np.ndarray,
    options: PoseOptions,
    seen_field: DistanceField | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hypotheses for the model at the seen points (n, 3), camera frame, one per rotation (k, 3, 3):
    placed with the centroid of the model's surface as the camera sees it (points weighted by their
    normal's cosine with the view, 0 facing away) on the seen points' centroid, then moved by
    `COARSE_ITERATIONS` symmetric ICP steps (seen points to their nearest model points, and the seen
    side of the model to its nearest seen points), and scored by the mean distance of the seen points
    to the model plus the weighted mean distance of the model's seen side to the seen points, each
    capped at `COARSE_CAP_M`; only the `COARSE_KEPT` nearest placements take the ICP steps.
    `seen_field` is `seen_distances(seen)`, when the caller fits several models to the same points.
    Returned best first: rotations (h, 3, 3), translations (h, 3), distances (h,), h = min(k,
    `COARSE_KEPT`)."""
    centre = seen.mean(axis=0)
    view = -centre / np.linalg.norm(centre)  # from the object towards the camera
    rng = np.random.default_rng(options.seed)
    sample = seen[rng.choice(len(seen), min(len(seen), COARSE_POINTS), replace=False)]  # (s, 3)
    chosen = rng.choice(len(model.points), min(len(model.points), COARSE_POINTS), replace=False)
    some, some_normals = model.points[chosen], model.normals[chosen]
    facing = np.maximum(_view_in_model(rotations, view) @ model.normals.T, 0.0)  # (k, m)
    shown = facing @ model.points / np.maximum(facing.sum(axis=1, keepdims=True), 1e-9)
    translations = centre - np.einsum("kij,kj->ki", rotations, shown)
    with _BUILDING:
        if model.field is None:
            model.field = DistanceField.around(model.points, FIELD_VOXEL_M, COARSE_CAP_M)
    if seen_field is None:
        seen_field = seen_distances(seen)
    count = len(rotations)
    for step in range(COARSE_ITERATIONS + 1):
        local = (sample[None] - translations[:, None]) @ rotations  # R^T (s - t), (k, s, 3)
        ahead, to_model = model.field.query(local.reshape(-1, 3), COARSE_CAP_M)
        placed = (rotations.reshape(-1, 3) @ some.T).reshape(count, 3, -1).transpose(0, 2, 1)
        placed += translations[:, None]  # R q + t, (k, q, 3)
        back, to_seen = seen_field.query(placed.reshape(-1, 3), COARSE_CAP_M)
        ahead, back = ahead.reshape(count, -1), back.reshape(count, -1)
        to_model, to_seen = to_model.reshape(count, -1), to_seen.reshape(count, -1)
        weight = np.maximum(_view_in_model(rotations, view) @ some_normals.T, 0.0)
        score = np.minimum(ahead, COARSE_CAP_M).mean(axis=1) + (np.minimum(back, COARSE_CAP_M) * weight).sum(
            axis=1
        ) / np.maximum(weight.sum(axis=1), 1e-9)
        if step == COARSE_ITERATIONS:
            break
        if step == 0 and count > COARSE_KEPT:  # only the nearest placements take the ICP steps
            kept = np.argsort(score, kind="stable")[:COARSE_KEPT]
            rotations, translations, ahead, back, weight, to_model, to_seen = (
                values[kept] for values in (rotations, translations, ahead, back, weight, to_model, to_seen)
            )
            count = len(kept)
        pairs_model = np.concatenate(
            [
                model.points[np.minimum(to_model, len(model.points) - 1)],
                np.broadcast_to(some, (count, *some.shape)),
            ],
            axis=1,
        )
        pairs_seen = np.concatenate(
            [
                np.broadcast_to(sample, (count, *sample.shape)),
                seen[np.minimum(to_seen, len(seen) - 1)],
            ],
            axis=1,
        )
        pair_weight = np.concatenate(
            [(ahead < COARSE_CAP_M).astype(float), weight * (back < COARSE_CAP_M)], axis=1
        )
        rotations, translations = _rigid_fits(pairs_model, pairs_seen, pair_weight)
    order = np.argsort(score, kind="stable")
    return rotations[order], translations[order], score[order]


def _view_in_model(rotations: np.ndarray, view: np.ndarray) -> np.ndarray:
    """(k, 3) the camera-frame direction `view` (3,) in the model frame of each rotation (k, 3, 3)."""
    return view @ rotations


def _rigid_fits(
    model_points: np.ndarray, seen: np.ndarray, weight: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For k hypotheses, the rotation (k, 3, 3) and translation (k, 3) that best move model points
    (k, n, 3) onto their partners (k, n, 3) with weights (k, n) (Kabsch, weighted least squares)."""
    total = np.maximum(weight.sum(axis=1, keepdims=True), 1e-9)
    model_mean = (weight[:, None] @ model_points)[:, 0] / total
    seen_mean = (weight[:, None] @ seen)[:, 0] / total
    weighted = (model_points - model_mean[:, None]) * weight[..., None]
    spread = weighted.transpose(0, 2, 1) @ (seen - seen_mean[:, None])  # (k, 3, 3)
    u, _, vt = np.linalg.svd(spread)
    flip = np.ones((len(weight), 3))
    flip[:, 2] = np.sign(np.linalg.det(np.einsum("kji,klj->kil", vt, u)))
    rotations = np.einsum("kji,kj,klj->kil", vt, flip, u)  # V diag(1, 1, det) U^T
    return rotations, seen_mean - np.einsum("kij,kj->ki", rotations, model_mean)


_SIGNED_PERMUTATIONS = axis_rotations()  # each box axis onto each seen axis, either way round


def _grid(steps: int) -> np.ndarray:
    from graspctl.pipeline.spheres.orientations import grid_rotations

    return grid_rotations(steps)


# numpy's and scipy's BLAS threads while poses are estimated: their products and SVDs here are of 3x3
# and (k, 100, 3) arrays, too small to share, and a thread pool per call only competes with the
# detections' own threads (`threads`); on the 2-core machine one BLAS thread was 1.5x faster
BLAS_THREADS = 1
_BUILDING = threading.Lock()  # what a model builds on first use is built once, by one thread
GOOD_SCORE = 0.9  # a pose verified this well is not searched further
RENDER_STEP = 2  # verification looks at every second pixel each way
COARSE_POINTS = 100  # seen points, and model points, that rank the hypotheses
MIN_SEEN_POINTS = 10  # a detection thinned to fewer points than this (1.6 cm2 at 4 mm) gets no model
COARSE_CAP_M = 0.02  # a seen point farther than this from the model counts as this far
COARSE_ITERATIONS = 3  # point-to-point steps every hypothesis kept takes before the ranking
COARSE_KEPT = 16  # hypotheses, the nearest as first placed, that take those steps (8 lost 1 pose in 246)
FIELD_VOXEL_M = 0.002  # the models' distance fields
SEEN_FIELD_VOXEL_M = 0.003  # a detection's (its points are `voxel_m` apart; at 2 mm it took 3x as long)
SAME_ROTATION_RAD = np.radians(15)  # rotations this close are one hypothesis (the grid's step is 90)
MODEL_CACHE_VERSION = 1  # raise when `model_samples` changes
ICP_POINTS = 500  # a detection's points that ICP moves onto a model, at most (its cost grows with them)
ICP_ITERATIONS = 12  # ICP steps per refinement stage (30 found no more poses within 1 cm)
SEEN_FIELD_CELLS = 2_000_000  # a detection's field is coarser than SEEN_FIELD_VOXEL_M beyond this many voxels


def _window(pixels: np.ndarray, shape: tuple[int, ...], margin: int) -> tuple[int, int, int, int]:
    """(row0, row1, col0, col1): the pixels' bounding box grown by `margin`, inside the image."""
    low = np.maximum(pixels.min(axis=0) - margin, 0)
    high = np.minimum(pixels.max(axis=0) + margin + 1, shape[:2])
    return int(low[0]), int(high[0]), int(low[1]), int(high[1])


def render_depth(
    model: PoseModel, pose: np.ndarray, capture: Capture, window: tuple[int, int, int, int]
) -> np.ndarray:
    """The model's depth (h, w) seen from the camera at `pose` over every `RENDER_STEP`-th pixel of the
    window in each direction (inf where the model does not show)."""
    import open3d as o3d

    row0, row1, col0, col1 = window
    intrinsics = capture.intrinsics
    rows, cols = np.mgrid[row0:row1:RENDER_STEP, col0:col1:RENDER_STEP]
    rays_dir = np.stack(
        [(cols - intrinsics.cx) / intrinsics.fx, (rows - intrinsics.cy) / intrinsics.fy, np.ones(rows.shape)],
        axis=-1,
    )
    with _BUILDING:
        if model.raycasting is None:  # built once, in the model's frame; the rays are moved there instead
            scene = o3d.t.geometry.RaycastingScene()
            scene.add_triangles(model.vertices.astype(np.float32), model.triangles.astype(np.uint32))
            # the first cast builds the search tree: here, so that threads only ever read it
            scene.cast_rays(o3d.core.Tensor(np.array([[0, 0, 0, 0, 0, 1]], np.float32)))
            model.raycasting = scene
    rotation, translation = pose[:3, :3], pose[:3, 3]
    origins = np.broadcast_to(-rotation.T @ translation, rays_dir.shape)
    rays = np.concatenate([origins, rays_dir @ rotation], axis=-1).astype(np.float32)
    # the directions have unit z in the camera frame, so the hit distance along them is the depth
    return model.raycasting.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()


def verify(
    model: PoseModel,
    pose: np.ndarray,
    capture: Capture,
    pixels: np.ndarray,
    window: tuple[int, int, int, int],
    options: PoseOptions,
) -> float:
    """The pose's score against the measured depth (see the module's description), in [0, 1]."""
    rendered = render_depth(model, pose, capture, window)
    row0, row1, col0, col1 = window
    measured = capture.depth[row0:row1:RENDER_STEP, col0:col1:RENDER_STEP]
    shows = np.isfinite(rendered) & np.isfinite(measured)
    agree = shows & (np.abs(rendered - measured) <= options.agree_m)
    contradicts = shows & (rendered < measured - options.agree_m)
    unhidden = int(agree.sum() + contradicts.sum())
    if unhidden == 0 or len(pixels) == 0:
        return 0.0
    on_grid = pixels[((pixels[:, 0] - row0) % RENDER_STEP == 0) & ((pixels[:, 1] - col0) % RENDER_STEP == 0)]
    if len(on_grid) == 0:
        return 0.0
    inside = agree[(on_grid[:, 0] - row0) // RENDER_STEP, (on_grid[:, 1] - col0) // RENDER_STEP]
    return float(agree.sum() / unhidden * inside.mean())


def canonical_pose(pose: np.ndarray, model: PoseModel) -> np.ndarray:
    """The pose (4x4) moved by the model's symmetry that brings its rotation nearest the identity
    (the camera's axes), about the model's centroid."""
    if len(model.symmetries) == 1:
        return pose
    centre = model.points.mean(axis=0)
    best, best_trace = pose, -np.inf
    for symmetry in model.symmetries:
        rotation = pose[:3, :3] @ symmetry.T
        trace = float(np.trace(rotation))
        if trace > best_trace + 1e-9:
            moved = np.eye(4)
            moved[:3, :3] = rotation
            # the centroid stays where it was: R c + t = R' c + t'
            moved[:3, 3] = pose[:3, :3] @ centre + pose[:3, 3] - rotation @ centre
            best, best_trace = moved, trace
    return best
