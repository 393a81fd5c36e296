"""Physically plausible rest poses: stable-pose placement with collision checks (no dynamics simulation).

Each object is put down in one of its stable poses (a convex-hull facet whose support polygon contains the
projection of the centre of mass), then dropped straight down until first contact with the table, the bin
or objects already placed, found by ray casting along the motion from the vertices of both sides. A drop
that ends on other objects is kept only when the centre of mass lies over the polygon of its contact points.
`dense` scenes then slide objects that stand on the table towards their neighbours until they touch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

from graspctl.core.meshes import Mesh
from graspctl.core.transforms import plane_basis
from graspctl.synth.catalog import ObjectClass

CONTACT_TOL_M = 0.0015
CLEARANCE_M = 1e-4  # left between touching surfaces so that contact never becomes penetration


@dataclass(frozen=True)
class StablePose:
    """Rotation (object to world) that puts a hull facet on the ground, the facet's area and whether the
    face that then looks up is flat too."""

    rotation: np.ndarray
    area: float
    flat_top: bool


@dataclass
class PlacedObject:
    object_id: str
    object_class: ObjectClass
    T_world_object: np.ndarray

    @cached_property
    def world_mesh(self) -> Mesh:
        return self.object_class.mesh.transformed(self.T_world_object)

    @property
    def center_of_mass(self) -> np.ndarray:
        return (
            self.T_world_object[:3, :3] @ self.object_class.mesh.center_of_mass + self.T_world_object[:3, 3]
        )


@dataclass
class StaticBody:
    """Table top, bin floor or wall: geometry that only supports and blocks."""

    name: str
    mesh: Mesh
    color: tuple[int, int, int]
    center: np.ndarray
    extents: np.ndarray


@dataclass
class Layout:
    static: list[StaticBody]
    objects: list[PlacedObject] = field(default_factory=list)


_STABLE_CACHE: dict[int, list[StablePose]] = {}
SUPPORT_TOL_M = 0.002  # hull vertices this close to the ground plane carry the object
STABILITY_MARGIN_M = 0.003  # the centre of mass must project this far inside the support polygon
MIN_FLAT_TOP_M2 = 1.2e-3


def stable_poses(mesh: Mesh) -> list[StablePose]:
    """Resting poses on a plane: hull facets whose support polygon holds the centre of mass.

    The support of a facet is every hull vertex within `SUPPORT_TOL_M` of its plane, so that scanned
    meshes, whose flat faces break into many slightly tilted facets, still rest on the whole face.
    Facets within 5 degrees of a better-supported one are the same pose and are dropped.
    """
    key = id(mesh)
    if key in _STABLE_CACHE:
        return _STABLE_CACHE[key]
    hull = ConvexHull(mesh.vertices)
    points = hull.points[hull.vertices]
    normals, offsets = hull.equations[:, :3], hull.equations[:, 3]
    same_pose = np.cos(np.radians(5))
    directions: list[int] = []
    for facet in np.argsort(-_facet_areas(hull)):  # one facet per direction, the largest
        if all(normals[facet] @ normals[k] < same_pose for k in directions):
            directions.append(facet)
    com = mesh.center_of_mass
    poses = []
    for facet in directions:
        normal = normals[facet]
        support = points[points @ normal + offsets[facet] > -SUPPORT_TOL_M]
        u, v = plane_basis(normal)
        try:
            polygon = ConvexHull(np.column_stack([support @ u, support @ v]))
        except QhullError:
            continue
        margin = -(polygon.equations[:, :2] @ [com @ u, com @ v] + polygon.equations[:, 2]).max()
        if margin < STABILITY_MARGIN_M:
            continue
        rotation = Rotation.align_vectors([[0.0, 0.0, -1.0]], [normal])[0].as_matrix()
        poses.append(StablePose(rotation, float(polygon.volume), _flat_top(mesh, -normal)))
    _STABLE_CACHE[key] = poses
    return poses


def _flat_top(mesh: Mesh, up: np.ndarray) -> bool:
    """Whether the surface looking `up` is a flat face: the band of triangles within 2 mm of the top
    faces up (within 10 degrees) over at least `MIN_FLAT_TOP_M2` and 80 % of its area; a curved top
    such as a lying can has a band whose normals fan out."""
    top = (mesh.vertices @ up).max()
    band = mesh.vertices[mesh.triangles].mean(axis=1) @ up > top - SUPPORT_TOL_M
    facing = mesh.triangle_normals @ up > np.cos(np.radians(10))
    flat = mesh.triangle_areas[band & facing].sum()
    return bool(flat >= MIN_FLAT_TOP_M2 and flat >= 0.8 * mesh.triangle_areas[band].sum())


def _facet_areas(hull: ConvexHull) -> np.ndarray:
    a, b, c = (hull.points[hull.simplices[:, k]] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def yawed(pose: StablePose, yaw: float, xy: np.ndarray, mesh: Mesh) -> np.ndarray:
    """T_world_object for `pose` turned by `yaw` about z, at `xy`, with its lowest point on z = 0."""
    rotation = Rotation.from_euler("z", yaw).as_matrix() @ pose.rotation
    lowest = (mesh.vertices @ rotation.T)[:, 2].min()
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = [xy[0], xy[1], -lowest]
    return transform


def footprint(mesh: Mesh) -> np.ndarray:
    """Convex hull of the world-frame vertices seen from above (k, 2), counter-clockwise."""
    xy = mesh.vertices[:, :2]
    return xy[ConvexHull(xy).vertices]


def footprints_apart(a: np.ndarray, b: np.ndarray, margin: float) -> bool:
    """Separating-axis test of two convex polygons, requiring a gap of at least `margin` on some axis."""
    for polygon in (a, b):
        edges = np.roll(polygon, -1, axis=0) - polygon
        axes = np.column_stack([edges[:, 1], -edges[:, 0]])
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        pa, pb = a @ axes.T, b @ axes.T
        gap = np.maximum(pb.min(axis=0) - pa.max(axis=0), pa.min(axis=0) - pb.max(axis=0))
        if gap.max() >= margin:
            return True
    return False


class CollisionWorld:
    """Ray-casting scene of everything placed so far, for sweeping a new object until first contact."""

    def __init__(self, layout: Layout) -> None:
        import open3d as o3d

        self._o3d = o3d
        self.bodies = [s.mesh for s in layout.static] + [o.world_mesh for o in layout.objects]
        self.object_meshes = [o.world_mesh for o in layout.objects]
        self._scene = self._scene_of(self.bodies)
        self._object_scene = self._scene_of(self.object_meshes) if self.object_meshes else None

    def _scene_of(self, bodies: list[Mesh]) -> Any:
        scene = self._o3d.t.geometry.RaycastingScene()
        for mesh in bodies:
            scene.add_triangles(mesh.vertices.astype(np.float32), mesh.triangles.astype(np.uint32))
        return scene

    def _cast(self, scene: Any, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        rays = np.empty((len(origins), 6), np.float32)
        rays[:, :3] = origins
        rays[:, 3:] = direction
        return scene.cast_rays(self._o3d.core.Tensor(rays))["t_hit"].numpy()

    def sweep(
        self, moving: Mesh, direction: np.ndarray, objects_only: bool = False
    ) -> tuple[float, np.ndarray]:
        """How far `moving` can travel along `direction` before touching, and the contact points."""
        scene = self._object_scene if objects_only else self._scene
        bodies = self.object_meshes if objects_only else self.bodies
        if scene is None:
            return np.inf, np.zeros((0, 3))
        forward = self._cast(scene, moving.vertices, direction)
        # obstacle vertices that can meet the moving object: inside its shadow across the motion
        across = np.column_stack(plane_basis(direction))
        shadow = moving.vertices @ across
        others = np.concatenate([b.vertices for b in bodies])
        projected = others @ across
        near = np.all(
            (projected >= shadow.min(axis=0) - 0.01) & (projected <= shadow.max(axis=0) + 0.01), axis=1
        )
        candidates = others[near]
        backward = np.full(0, np.inf)
        if len(candidates):
            own = self._scene_of([moving])
            backward = self._cast(own, candidates, -direction)
        distance = min(forward.min(initial=np.inf), backward.min(initial=np.inf))
        if not np.isfinite(distance):
            return np.inf, np.zeros((0, 3))
        contacts = np.concatenate(
            [
                moving.vertices[forward <= distance + CONTACT_TOL_M] + distance * direction,
                candidates[backward <= distance + CONTACT_TOL_M],
            ]
        )
        return float(distance), contacts


def supported(center_of_mass: np.ndarray, contacts: np.ndarray, margin: float = 0.001) -> bool:
    """The centre of mass projects inside the convex polygon of the contact points (with a margin)."""
    if len(contacts) < 3:
        return False
    try:
        hull = ConvexHull(contacts[:, :2])
    except QhullError:
        return False
    return bool((hull.equations[:, :2] @ center_of_mass[:2] + hull.equations[:, 2]).max() < -margin)


def drop(world: CollisionWorld, placed: PlacedObject, start_height: float) -> PlacedObject | None:
    """Lower the object from `start_height` above its pose until contact; None when it would not be stable."""
    down = np.array([0.0, 0.0, -1.0])
    lifted = placed.T_world_object.copy()
    lifted[2, 3] += start_height
    candidate = PlacedObject(placed.object_id, placed.object_class, lifted)
    distance, contacts = world.sweep(candidate.world_mesh, down)
    if not np.isfinite(distance):
        return None
    lifted[2, 3] -= distance - CLEARANCE_M
    result = PlacedObject(placed.object_id, placed.object_class, lifted)
    if not supported(result.center_of_mass, contacts):
        return None
    return result


def slide(world: CollisionWorld, placed: PlacedObject, direction: np.ndarray, limit: float) -> PlacedObject:
    """Slide along a horizontal direction towards other objects until it touches one (at most `limit`)."""
    distance, _ = world.sweep(placed.world_mesh, direction, objects_only=True)
    travel = min(distance - CLEARANCE_M, limit)
    if travel <= 0 or not np.isfinite(travel):
        return placed
    moved = placed.T_world_object.copy()
    moved[:3, 3] += travel * direction
    return PlacedObject(placed.object_id, placed.object_class, moved)
