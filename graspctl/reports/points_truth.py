"""Ground truth given as points: real datasets publish an object's surface as points (YCB-Video's model
points at their poses, 6-DoF GraspNet's object cloud, a foreground mask's pixels), and the rest of the
scene only as the measured depth.

`PointsGroundTruthScene` answers the same questions as the mesh scene of `grasp_checks` (ray casts with
the first body hit and its surface normal, whether an object is free, what a gripper cloud is inside),
so that every grasp check runs unchanged on it. Each body is the union of balls of radius `radius_m`
around its points (at least 1.5 times the points' median spacing, so that no ray slips between them),
and normals are estimated from each point's neighbours. Published model points are sampled unevenly
(YCB-Video's are dense on curves and leave holes up to 14 mm wide on flat faces, where cups go): a ray
that passes through such a hole meets the points' alpha shape, the surface they span, which closes
holes and concavities narrower than about `ALPHA_M` and never reaches beyond the points themselves.
The measured depth outside every labelled object's pixels, and farther than `exclusion_m` from their
points, is one more body (`MEASURED_ID`): a finger that hits an unlabelled neighbour, the table or a
wall fails though nobody labelled it.

Where the published points cover only the side the camera saw (6-DoF GraspNet, mask pixels), a finger
closing from the hidden side first touches that surface from behind: `unobserved` marks such contacts,
whose surface nobody measured, and the two-finger check judges the friction cone on the observed
contact alone (the verdict says so). The report names the kind of ground truth of each row
(`ground_truth: points`), so such figures are never mistaken for mesh-based ones.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial import cKDTree

from graspctl.core.capture import Capture
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.core.transforms import plane_basis

if TYPE_CHECKING:
    from graspctl.reports.grasp_checks import CheckOptions

MEASURED_ID = "measured"
POINT_RADIUS_M = 0.002  # the smallest ball around a ground-truth point
GAP_FACTOR = 2.0  # a ray through a gap in the points is tried again with discs this much wider
# and meets the surface the points span, their alpha shape: published model points are sampled unevenly
# (YCB-Video's points.xyz are dense on curves and leave holes of 5-14 mm on flat faces); the shape closes
# holes and concavities narrower than about ALPHA_M and never reaches beyond the points' convex hull
ALPHA_M = 0.02
JOGGLE_M = 1e-6
SQUARE_COSINE = 0.5  # rays within 60 degrees of a surface's normal get the surface's exact distance
NORMAL_NEIGHBOURS = 16
EXCLUSION_M = 0.01  # measured points this close to a labelled object's points belong to it (or its edge)
# a contact reached moving towards the camera by less than 15 degrees off square to the line of sight
# lies on the outline the camera saw edge-on, not on the unseen side
GRAZING_SINE = float(np.sin(np.radians(15)))
MEASURED_VOXEL_M = 0.0015  # the measured rest of the scene is thinned to one point per voxel this size


def object_points(obj: ObjectLabel) -> np.ndarray:
    """The object's ground-truth points (n, 3) in the camera frame (its points moved by its pose)."""
    if obj.points is None:
        raise ValueError(f"object {obj.object_id} has no ground-truth points")
    pose = np.asarray(obj.pose, dtype=float)
    return np.asarray(obj.points, dtype=float) @ pose[:3, :3].T + pose[:3, 3]


def measured_rest(capture: Capture, labels: SceneLabels, instance_mask: np.ndarray | None) -> np.ndarray:
    """The measured points (m, 3) that belong to no labelled object: outside the labelled objects'
    instance pixels and farther than `EXCLUSION_M` from their ground-truth points, thinned to
    `MEASURED_VOXEL_M` voxels."""
    points = capture.intrinsics.backproject(capture.depth)
    keep = np.isfinite(capture.depth)
    if instance_mask is not None:
        labelled = [o.instance_id for o in labels.objects if o.instance_id is not None]
        keep &= ~np.isin(instance_mask, labelled)
    rest = points[keep].astype(float)
    if len(rest) == 0:
        return np.zeros((0, 3))
    keys = np.floor(rest / MEASURED_VOXEL_M).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    rest = rest[np.sort(first)]
    truths = [object_points(o) for o in labels.objects if o.points is not None]
    if truths:
        distance, _ = cKDTree(np.vstack(truths)).query(rest, distance_upper_bound=EXCLUSION_M)
        rest = rest[~np.isfinite(distance)]
    return rest


class PointsGroundTruthScene:
    """The labelled objects as point bodies, and the measured rest of the scene, in the camera frame."""

    kind = "points"

    def __init__(self, labels: SceneLabels, rest: np.ndarray | None = None, radius_m: float = POINT_RADIUS_M):
        self.labels = labels
        self.ids: list[str] = []
        self.meshes: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # object id -> (points, no triangles)
        bodies = []
        for obj in labels.objects:
            points = object_points(obj)
            self.meshes[obj.object_id] = (points, np.zeros((0, 3), np.int64))
            bodies.append((obj.object_id, points))
        if rest is not None and len(rest):
            bodies.append((MEASURED_ID, np.asarray(rest, dtype=float)))
        self.points = np.vstack([p for _, p in bodies]) if bodies else np.zeros((0, 3))
        self.body = np.concatenate([np.full(len(p), i) for i, (_, p) in enumerate(bodies)]).astype(int)
        self.ids = [name for name, _ in bodies]
        partial = {o.object_id for o in labels.objects if o.points_partial}
        self.partial = np.array([name in partial for name in self.ids], bool)
        self.tree = cKDTree(self.points)
        self.radius = np.array([max(radius_m, 1.5 * _spacing(p)) for _, p in bodies])
        # a flat pad on a noisy cloud touches a patch, not the single highest point
        self.contact_band_m = 2 * float(self.radius.max()) if len(self.radius) else 0.0
        self.normals = _normals(self.points, self.tree)
        self.surfaces, self.surface_ids = _spanned_surfaces(bodies[: len(labels.objects)])
        self.up = (
            np.asarray(labels.table_plane[:3], dtype=float)
            if labels.table_plane is not None
            else np.array([0, 0, -1.0])
        )

    def cast(
        self, origins: np.ndarray, direction: np.ndarray, length: float
    ) -> tuple[np.ndarray, list[str | None], np.ndarray]:
        """First hits of rays from `origins` (N, 3) along the unit `direction`(s): distance (inf when
        nothing within `length`), body id per ray (None for no hit), unit normals facing the ray (N, 3).

        Rays march in steps of a quarter of the smallest ball radius; a ray that passes between the
        balls (a gap in a sensor's cloud) is marched again with discs `GAP_FACTOR` times wider: balls of
        that radius cut to a ball's radius either side of the point's tangent plane, so that the ray
        must reach the surface through the gap, and one that stops or runs just above a densely
        measured surface (a fingertip 4 mm over the table) does not meet it."""
        origins = np.asarray(origins, dtype=float).reshape(-1, 3)
        directions = np.ascontiguousarray(np.broadcast_to(np.asarray(direction, dtype=float), origins.shape))
        t = np.full(len(origins), np.inf)
        point = np.zeros(len(origins), int)
        for scale in (1.0, GAP_FACTOR):
            missing = np.flatnonzero(~np.isfinite(t))
            if len(missing) == 0:
                break
            t[missing], point[missing] = self._march(origins[missing], directions[missing], length, scale)
        hit = np.isfinite(t)
        names = [self.ids[self.body[p]] if h else None for p, h in zip(point, hit, strict=True)]
        normals = np.zeros((len(origins), 3))
        normals[hit] = self.normals[point[hit]]
        spanned, spanned_names, spanned_normals = self._cast_surfaces(origins, directions, length)
        facing = np.einsum("nk,nk->n", normals, directions) > 0
        normals[facing] *= -1
        # a ball is hit up to its radius before the surface; a ray meeting the surface squarely is
        # taken on to the surface's plane at that point, so that heights (a cup rim's gap) are not biased
        cosine = -np.einsum("nk,nk->n", normals, directions)
        square = hit & (cosine > SQUARE_COSINE)
        if square.any():
            offset = np.einsum("nk,nk->n", self.points[point[square]] - origins[square], normals[square])
            exact = -offset / cosine[square]
            close = np.abs(exact - t[square]) <= 2 * self.radius.max()
            t[np.flatnonzero(square)[close]] = np.clip(exact[close], 0.0, length)
        # a ray that went through a hole between the points, on to a farther ball or nothing, meets
        # the surface the points span first
        through = np.flatnonzero(spanned < t - 2 * self.radius.max())
        t[through], normals[through] = spanned[through], spanned_normals[through]
        for k in through:
            names[k] = spanned_names[k]
        return t, names, normals

    def _cast_surfaces(
        self, origins: np.ndarray, directions: np.ndarray, length: float
    ) -> tuple[np.ndarray, list[str | None], np.ndarray]:
        """First hits on the labelled objects' spanned surfaces: distances (N,) (inf for none within
        `length`), body ids, and unit normals (N, 3) facing the rays."""
        if self.surfaces is None:
            return np.full(len(origins), np.inf), [None] * len(origins), np.zeros((len(origins), 3))
        import open3d as o3d

        rays = np.hstack([origins, directions]).astype(np.float32)
        hits = self.surfaces.cast_rays(o3d.core.Tensor(rays))
        t = hits["t_hit"].numpy().astype(float)
        t[t > length] = np.inf
        geometry = hits["geometry_ids"].numpy().astype(np.int64)
        names = [self.surface_ids[g] if np.isfinite(d) else None for g, d in zip(geometry, t, strict=True)]
        normals = hits["primitive_normals"].numpy().astype(float)
        normals[np.einsum("nk,nk->n", normals, directions) > 0] *= -1
        return t, names, normals

    def _march(
        self, origins: np.ndarray, directions: np.ndarray, length: float, scale: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Distance to the first ball along each ray (radii times `scale`, which above 1 are discs on
        the points' tangent planes), inf for none, and the index of its point."""
        step = self.radius.min() / 4
        steps = np.arange(0.0, length + step, step)
        samples = origins[:, None] + directions[:, None] * steps[None, :, None]
        distance, index = self.tree.query(
            samples.reshape(-1, 3), distance_upper_bound=scale * self.radius.max()
        )
        index = index.reshape(len(origins), len(steps))
        distance = distance.reshape(index.shape)
        found = np.isfinite(distance)
        nearest = np.minimum(index, len(self.body) - 1)
        bodies = np.where(found, self.body[nearest], 0)
        hit = found & (distance <= scale * self.radius[bodies])
        if scale > 1.0:  # a larger ball is a disc: the ray must reach the point's tangent plane
            offset = np.einsum(
                "nsk,nsk->ns",
                samples - self.points[nearest].reshape(samples.shape),
                self.normals[nearest].reshape(samples.shape),
            )
            hit &= np.abs(offset) <= self.radius[bodies]
        first = np.argmax(hit, axis=1)
        rows = np.arange(len(origins))
        return np.where(hit.any(axis=1), steps[first], np.inf), np.where(
            hit.any(axis=1), index[rows, first], 0
        )

    def unobserved(self, points: np.ndarray, names: list[str | None], direction: np.ndarray) -> np.ndarray:
        """Which hits (points (N, 3) where rays along `direction` first touched `names`) reached a
        partial body's seen surface from behind, moving towards the camera by more than
        `GRAZING_SINE` of their length: the real contact lies on the object's unseen side, somewhere
        before it. A ray closing square to the line of sight (a pinch under a camera looking down)
        meets the body at its outline, which the camera saw edge-on."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.zeros(len(points), bool)
        for k, name in enumerate(names):
            if name is None or not self.partial[self.ids.index(name)]:
                continue
            towards_camera = -points[k] / max(np.linalg.norm(points[k]), 1e-9)
            out[k] = float(np.asarray(direction, dtype=float) @ towards_camera) > GRAZING_SINE
        return out

    def is_free(self, object_id: str, options: CheckOptions) -> bool:
        """No other labelled object touches this one from above (rests on it)."""
        points = self.meshes[object_id][0]
        bottom = float((points @ self.up).min())
        tree = cKDTree(points)
        for other, (others, _) in self.meshes.items():
            if other == object_id or float((others @ self.up).min()) < bottom + options.rest_height_m:
                continue
            distance, _ = tree.query(others)
            if distance.min() < options.rest_distance_m + 2 * self.radius.min():
                return False
        return True

    def bodies(self) -> list[str]:
        """Every body: the labelled objects and the measured rest of the scene."""
        return list(self.ids)

    def surface_points(self, body: str) -> np.ndarray:
        """(n, 3) the body's points (a labelled object's, or the measured rest's)."""
        return self.points[self.body == self.ids.index(body)]

    def occupied(self, points: np.ndarray) -> str | None:
        """The first body any of the points lies within a ball of (the surface, thickened), or None."""
        distance, index = self.tree.query(np.asarray(points, dtype=float))
        inside = distance <= self.radius[self.body[index]]
        return self.ids[self.body[index[inside][0]]] if inside.any() else None

    def surface_within(self, centres: np.ndarray, radii: np.ndarray) -> str | None:
        """A labelled object whose points come within a radius of one of the sphere centres, or None."""
        for object_id, (points, _) in self.meshes.items():
            distance, _ = cKDTree(points).query(np.asarray(centres, dtype=float))
            if np.any(distance < radii):
                return object_id
        return None

    def narrowest_width(self, object_id: str) -> float:
        """The object's smallest extent across the up direction (every degree of a half turn)."""
        points = self.meshes[object_id][0]
        flat = points @ np.column_stack(plane_basis(self.up / np.linalg.norm(self.up)))
        angles = np.radians(np.arange(180))
        return float(np.ptp(flat @ np.stack([np.cos(angles), np.sin(angles)]), axis=0).min())

    def label(self, object_id: str) -> ObjectLabel:
        return self.labels.by_id(object_id)


def _spanned_surfaces(bodies: list[tuple[str, np.ndarray]]) -> tuple[Any, list[str]]:
    """A ray-casting scene of the surfaces the objects' points (n, 3) span (their alpha shapes, alpha
    `ALPHA_M`), and the object id of each of its geometries; (None, []) when no object's points span
    a surface."""
    import open3d as o3d

    scene, ids = o3d.t.geometry.RaycastingScene(), []
    for object_id, points in bodies:
        if len(points) < NORMAL_NEIGHBOURS:
            continue
        # a flat set of points (a plate, a sheet seen from one side) has no 3-D Delaunay tetrahedra:
        # moved by a micrometre, as Qhull's own joggle does
        joggle = np.random.default_rng(0).uniform(-JOGGLE_M, JOGGLE_M, points.shape)
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points + joggle))
        try:
            mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_alpha_shape(cloud, ALPHA_M)
        except RuntimeError:  # Qhull found the points degenerate even so: the balls alone answer
            continue
        if len(mesh.triangles) == 0:
            continue
        scene.add_triangles(
            np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.triangles, dtype=np.uint32)
        )
        ids.append(object_id)
    return (scene if ids else None), ids


def _spacing(points: np.ndarray) -> float:
    """Median distance of a point to its nearest neighbour (points (n, 3)); 0 for fewer than 2 points."""
    if len(points) < 2:
        return 0.0
    distance, _ = cKDTree(points).query(points, k=2)
    return float(np.median(distance[:, 1]))


def _normals(points: np.ndarray, tree: cKDTree) -> np.ndarray:
    """Unit normals (n, 3): the direction of least spread of each point's `NORMAL_NEIGHBOURS` nearest."""
    if len(points) < 3:
        return np.tile([0.0, 0.0, -1.0], (len(points), 1))
    k = min(NORMAL_NEIGHBOURS, len(points))
    _, index = tree.query(points, k=k)
    neighbours = points[index]
    centred = neighbours - neighbours.mean(axis=1, keepdims=True)
    covariance = np.einsum("nki,nkj->nij", centred, centred)
    return np.linalg.eigh(covariance)[1][:, :, 0]
