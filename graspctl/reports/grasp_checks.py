"""Whether a planned grasp would succeed, judged on the ground-truth scene (meshes at their labelled
poses, the table plane, bin walls), never on the planner's own inputs.

- two-finger: both fingers, opened a little wider than the planned opening, descend along the approach
  without touching anything (the target included); closed along the binormal, each first touches the
  target, and the line between the contacts lies within the friction cone (mu) of both contact normals;
- suction: the cup rim, tilting to the surface, is within `cup_gap_m` of it all round (the rim's points
  on the surface lie that close to one plane), on the target only, with the surface normal within
  `cup_angle_deg` of the approach, and the planned point is within `reach_m` of the surface along the
  approach (the arm's compliance absorbs smaller errors);
- double suction: both cups valid on the target; double-object suction: each cup valid on its own object;
- magnetic: the magnet point lies on a metallic target;
- and the target must be free: no other object rests on it.
- hand and jaw poses (the spheres planner): the open gripper's collision bodies hold no surface point
  (deeper than 0.5 mm in a mesh, 2 mm in measured points) and stay above the table, and its fingers,
  closed joint by joint on the target's surface points (`grippers.closing`), hold it: no finger on
  another body first, the thumb and another finger on the target, contacts that oppose. The spheres
  paper's own reach test (three fingertip workspaces on the target, the thumb opposing) is reported
  beside it (`reach_valid`);
- multi-cup (the multi-cup paper's planning accuracy): at least one active cup seals on the target, the
  object the grasp names or, for planners that name none, the one under the hand's centre; an active
  cup landing on another object is reported (`off_target`); whether the target is free is not part of
  that paper's measure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from graspctl.core.cuboid import Cuboid
from graspctl.core.grasp import Grasp
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.core.meshes import Mesh, box
from graspctl.core.transforms import make_transform, plane_basis
from graspctl.grippers.closing import ClosingOptions, ClosingScene, closing_model
from graspctl.grippers.spec import GripperSpec
from graspctl.io.mesh_files import read_mesh
from graspctl.reports.points_truth import MEASURED_ID

TABLE_ID = "table"
BACK_M = 0.05  # cups and magnets are checked from this far behind their contact
STATIC_ID = "static"
OBSTACLES = (TABLE_ID, STATIC_ID, MEASURED_ID)  # bodies that are never a grasp's target


DEFAULT_CUP_RADIUS_M = 0.01  # the cup of a gripper that names no diameter: 20 mm, the common small cup


@dataclass(frozen=True)
class CheckOptions:
    friction: float = 0.5
    cup_gap_m: float = 0.002
    cup_angle_deg: float = 15.0
    reach_m: float = 0.01
    open_margin_m: float = 0.005
    descent_m: float = 0.2  # how far above its final place a fingertip's way down is checked
    rest_distance_m: float = 0.002
    rest_height_m: float = 0.005
    ring_points: int = 16


SURFACE_SPACING_M = 0.002  # a mesh's surface points for closing fingers on: about one per this square
# how deep a surface point may lie inside the open gripper: meshes are exact, measured points are not
MESH_INSIDE_M = 0.0005
POINTS_INSIDE_M = 0.002
MAX_SURFACE_POINTS = 60_000


@dataclass
class Verdict:
    valid: bool
    reason: str
    target: str | None = None  # ground-truth object id the grasp acts on
    off_target: bool = False  # an active cup lands on another object
    details: dict[str, Any] = field(default_factory=dict)  # further per-capture fields of the check


class TruthScene(Protocol):
    """What the checks ask of ground truth: `GroundTruthScene` answers from meshes,
    `points_truth.PointsGroundTruthScene` from points."""

    kind: str
    labels: SceneLabels
    up: np.ndarray
    contact_band_m: float
    meshes: dict[str, tuple[np.ndarray, np.ndarray]]  # object id -> (vertices or points, triangles)

    def cast(
        self, origins: np.ndarray, direction: np.ndarray, length: float
    ) -> tuple[np.ndarray, list[str | None], np.ndarray]: ...

    def unobserved(
        self, points: np.ndarray, names: list[str | None], direction: np.ndarray
    ) -> np.ndarray: ...

    def is_free(self, object_id: str, options: CheckOptions) -> bool: ...

    def occupied(self, points: np.ndarray) -> str | None: ...

    def surface_within(self, centres: np.ndarray, radii: np.ndarray) -> str | None: ...

    def narrowest_width(self, object_id: str) -> float: ...

    def surface_points(self, body: str) -> np.ndarray: ...

    def bodies(self) -> list[str]: ...

    def label(self, object_id: str) -> ObjectLabel: ...


class GroundTruthScene:
    """The labelled bodies of one capture, in the camera frame, in one ray-casting scene (ground truth of
    kind "mesh"; `points_truth.PointsGroundTruthScene` answers the same questions from points)."""

    kind = "mesh"
    contact_band_m = 0.001  # pad rays this close behind the first touch are part of the contact patch

    def __init__(self, labels: SceneLabels, mesh_root: Path | None, mesh_cache: dict | None = None) -> None:
        import open3d as o3d

        self._o3d = o3d
        self.labels = labels
        self.scene = o3d.t.geometry.RaycastingScene()
        self.ids: list[str] = []
        self.meshes: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._object_scenes: dict[str, object] = {}
        cache = mesh_cache if mesh_cache is not None else {}
        for obj in labels.objects:
            vertices, triangles = object_mesh(obj, mesh_root, cache)
            moved = vertices @ obj.pose[:3, :3].T + obj.pose[:3, 3]
            self._add(obj.object_id, moved, triangles)
            self.meshes[obj.object_id] = (moved, triangles)
        if labels.table_plane is not None:
            self._add(TABLE_ID, *_table_slab(np.asarray(labels.table_plane, dtype=float)))
        self._statics: list[tuple[np.ndarray, np.ndarray]] = []
        self._surfaces: dict[str, np.ndarray] = {}
        for static in labels.extras.get("static", []):
            cuboid = Cuboid.from_dict(static["cuboid"])
            mesh = box(tuple(cuboid.extents), spacing=1.0)
            self._add(STATIC_ID, mesh.vertices @ cuboid.axes.T + cuboid.centroid, mesh.triangles)
            self._statics.append((mesh.vertices @ cuboid.axes.T + cuboid.centroid, mesh.triangles))
        self.up = (
            np.asarray(labels.table_plane[:3], dtype=float)
            if labels.table_plane is not None
            else np.array([0, 0, -1.0])
        )

    def _object_scene(self, object_id: str) -> Any:
        """A ray-casting scene of one object's mesh alone, built on first use and kept."""
        if object_id not in self._object_scenes:
            vertices, triangles = self.meshes[object_id]
            scene = self._o3d.t.geometry.RaycastingScene()
            scene.add_triangles(vertices.astype(np.float32), np.asarray(triangles, dtype=np.uint32))
            self._object_scenes[object_id] = scene
        return self._object_scenes[object_id]

    def _add(self, name: str, vertices: np.ndarray, triangles: np.ndarray) -> None:
        self.scene.add_triangles(vertices.astype(np.float32), np.asarray(triangles, dtype=np.uint32))
        self.ids.append(name)

    def cast(
        self, origins: np.ndarray, direction: np.ndarray, length: float
    ) -> tuple[np.ndarray, list[str | None], np.ndarray]:
        """First hits of rays from `origins` (N, 3) along the unit `direction`(s): distance (inf when
        nothing within `length`), body id per ray (None for no hit), unit normals (N, 3)."""
        o3d = self._o3d
        origins = np.asarray(origins, dtype=float).reshape(-1, 3)
        directions = np.broadcast_to(np.asarray(direction, dtype=float), origins.shape)
        rays = np.hstack([origins, directions]).astype(np.float32)
        hits = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = hits["t_hit"].numpy().astype(float)
        geometry = hits["geometry_ids"].numpy().astype(np.int64)
        t[t > length] = np.inf
        names = [self.ids[g] if np.isfinite(d) else None for g, d in zip(geometry, t, strict=True)]
        return t, names, hits["primitive_normals"].numpy().astype(float)

    def unobserved(self, points: np.ndarray, names: list[str | None], direction: np.ndarray) -> np.ndarray:
        """Meshes are whole: every contact is observed (see `PointsGroundTruthScene.unobserved`)."""
        return np.zeros(len(names), bool)

    def is_free(self, object_id: str, options: CheckOptions) -> bool:
        """No other object touches this one from above (rests on it)."""
        o3d = self._o3d
        vertices, _ = self.meshes[object_id]
        scene = self._object_scene(object_id)
        bottom = float((vertices @ self.up).min())
        for other, (points, _) in self.meshes.items():
            if other == object_id or float((points @ self.up).min()) < bottom + options.rest_height_m:
                continue
            distance = scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()
            if distance.min() < options.rest_distance_m:
                return False
        return True

    def occupied(self, points: np.ndarray) -> str | None:
        """The first object any of the points lies inside (watertight meshes), or None."""
        o3d = self._o3d
        for object_id in self.meshes:
            scene = self._object_scene(object_id)
            if scene.compute_occupancy(o3d.core.Tensor(points.astype(np.float32))).numpy().any():
                return object_id
        return None

    def surface_within(self, centres: np.ndarray, radii: np.ndarray) -> str | None:
        """An object whose surface comes within a radius of one of the sphere centres, or None."""
        o3d = self._o3d
        for object_id in self.meshes:
            distance = (
                self._object_scene(object_id)
                .compute_distance(o3d.core.Tensor(centres.astype(np.float32)))
                .numpy()
            )
            if np.any(distance < radii):
                return object_id
        return None

    def narrowest_width(self, object_id: str) -> float:
        """The object's smallest extent across the table's normal (every degree of a half turn): the
        opening a gripper needs to close around it from above or from the side."""
        vertices = self.meshes[object_id][0]
        flat = vertices @ np.column_stack(plane_basis(self.up / np.linalg.norm(self.up)))
        angles = np.radians(np.arange(180))
        extents = np.ptp(flat @ np.stack([np.cos(angles), np.sin(angles)]), axis=0)
        return float(extents.min())

    def bodies(self) -> list[str]:
        """Every body with surface points: the labelled objects and the static structure (bin walls)."""
        return [*self.meshes, *([STATIC_ID] if self._statics else [])]

    def surface_points(self, body: str) -> np.ndarray:
        """(n, 3) points spread over a body's surface, about one per `SURFACE_SPACING_M` square (at
        most `MAX_SURFACE_POINTS`), the same for every call."""
        if body not in self._surfaces:
            mesh = _joined(self._statics) if body == STATIC_ID else Mesh(*self.meshes[body])
            count = int(min(MAX_SURFACE_POINTS, max(100, mesh.triangle_areas.sum() / SURFACE_SPACING_M**2)))
            self._surfaces[body] = mesh.sample_surface(count, np.random.default_rng(0))[0]
        return self._surfaces[body]

    def label(self, object_id: str) -> ObjectLabel:
        return self.labels.by_id(object_id)


def _joined(parts: list[tuple[np.ndarray, np.ndarray]]) -> Mesh:
    """Several meshes (vertices, triangles) as one."""
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    triangles = np.vstack([t + o for (_, t), o in zip(parts, offsets, strict=True)])
    return Mesh(np.vstack([v for v, _ in parts]), triangles)


MESHES_READ: dict = {}  # ground-truth meshes read so far, per process (the checks' and the simulation's)


def object_mesh(obj: ObjectLabel, mesh_root: Path | None, cache: dict) -> tuple[np.ndarray, np.ndarray]:
    """The object's mesh (vertices (V, 3), triangles (T, 3)) in its own frame: its labelled mesh file
    (relative to `mesh_root`; read once into `cache`), else a box of its cuboid's extents."""
    if obj.mesh is None:
        if obj.cuboid is None:
            raise ValueError(f"object {obj.object_id} has only a pose (no mesh, points or cuboid)")
        local = Cuboid.from_pose_extents(np.eye(3), np.zeros(3), obj.cuboid.extents)
        mesh = box(tuple(local.extents), spacing=1.0)
        return mesh.vertices, mesh.triangles
    path = Path(obj.mesh)
    if not path.is_absolute() and mesh_root is not None:
        path = mesh_root / path
    if str(path) not in cache:
        cache[str(path)] = read_mesh(path)
    return cache[str(path)]


def _table_slab(
    plane: np.ndarray, size: float = 4.0, thickness: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    normal = plane[:3] / np.linalg.norm(plane[:3])
    origin = -plane[3] * normal
    u, v = plane_basis(normal)
    mesh = box((size, size, thickness), spacing=size)
    frame = np.column_stack([u, v, normal])
    return mesh.vertices @ frame.T + origin - normal * thickness / 2, mesh.triangles


def check_grasp(grasp: Grasp, scene: TruthScene, gripper: GripperSpec, options: CheckOptions) -> Verdict:
    if grasp.modality == "two_finger":
        verdict = _two_finger(grasp, scene, gripper, options)
    elif grasp.modality in ("suction", "double_suction", "double_object_suction"):
        verdict = _cups(grasp, scene, gripper, options)
    elif grasp.modality == "magnetic":
        verdict = _magnetic(grasp, scene, options)
    elif grasp.modality == "hand":
        verdict = _hand(grasp, scene, gripper, options)
    elif grasp.modality == "multi_cup":
        return _multi_cup(grasp, scene, gripper, options)
    else:
        return Verdict(False, f"modality {grasp.modality} is not checked here")
    if verdict.valid:
        for target in (verdict.target or "").split("+"):
            if not scene.is_free(target, options):
                return Verdict(False, "target is not free (an object rests on it)", verdict.target)
    return verdict


def _two_finger(grasp: Grasp, scene: TruthScene, gripper: GripperSpec, options: CheckOptions) -> Verdict:
    axis, binormal, approach = grasp.rotation.T
    length, thickness = gripper.fingertip_size_m
    height = length  # square pads: the planner centres them `length / 2` above their lowest point
    opening = grasp.opening_m if grasp.opening_m is not None else gripper.max_opening_m
    open_width = min(opening + 2 * options.open_margin_m, gripper.max_opening_m)
    if opening > gripper.max_opening_m:
        return Verdict(False, "opening beyond the gripper's clearance")
    grid_a = np.linspace(-length / 2, length / 2, 5)
    grid_h = np.linspace(-height / 2, height / 2, 5)
    grid_t = np.linspace(-thickness / 2, thickness / 2, 3)
    contacts, normals, targets, observed = [], [], [], []
    for side in (1.0, -1.0):
        inner = grasp.position + side * binormal * open_width / 2
        # descent: the fingertip's footprint swept from above to its final place
        centre = inner + side * binormal * thickness / 2
        bottom = centre + approach * height / 2
        footprint = bottom + grid_a[:, None, None] * axis + grid_t[None, :, None] * binormal
        start = footprint.reshape(-1, 3) - approach * options.descent_m
        t, names, _ = scene.cast(start, approach, options.descent_m)
        if np.isfinite(t).any():
            hit = next(n for n, d in zip(names, t, strict=True) if np.isfinite(d))
            return Verdict(False, f"fingertip hits {hit} on the way down")
        # closing: the pad moves along -side * binormal until it first touches something
        pad = inner + grid_a[:, None, None] * axis + grid_h[None, :, None] * approach
        t, names, hit_normals = scene.cast(pad.reshape(-1, 3), -side * binormal, open_width)
        if not np.isfinite(t).any():
            return Verdict(False, "a finger closes on nothing")
        first = t.min()
        touching = np.flatnonzero(t <= first + scene.contact_band_m)
        bodies = {names[i] for i in touching}
        if len(bodies) != 1 or next(iter(bodies)) in OBSTACLES:
            return Verdict(False, f"a finger first touches {', '.join(sorted(map(str, bodies)))}")
        points = pad.reshape(-1, 3)[touching] - side * binormal * t[touching, None]
        normal = hit_normals[touching].mean(axis=0)
        contacts.append(points.mean(axis=0))
        normals.append(normal / np.linalg.norm(normal))
        targets.append(next(iter(bodies)))
        hidden = scene.unobserved(points, [names[i] for i in touching], -side * binormal)
        observed.append(not hidden.mean() > 0.5)
    if targets[0] != targets[1]:
        return Verdict(False, f"the fingers touch different objects ({targets[0]}, {targets[1]})")
    if not any(observed):
        return Verdict(False, "neither contact was observed", targets[0])
    cone = np.arctan(options.friction)
    if not all(observed):  # the hidden side's surface is unknown: the seen contact must face the closing
        k = observed.index(True)
        side = 1.0 if k == 0 else -1.0
        angle = np.arccos(np.clip(side * binormal @ normals[k], -1, 1))
        if angle > cone:
            return Verdict(
                False, f"observed contact outside the friction cone ({np.degrees(angle):.0f} deg)", targets[0]
            )
        return Verdict(True, "antipodal (one contact unobserved)", targets[0])
    line = contacts[1] - contacts[0]
    distance = np.linalg.norm(line)
    if distance < 1e-6:
        return Verdict(False, "the fingers meet", targets[0])
    line /= distance
    angle_first = np.arccos(np.clip(line @ -normals[0], -1, 1))
    angle_second = np.arccos(np.clip(-line @ -normals[1], -1, 1))
    if max(angle_first, angle_second) > cone:
        return Verdict(
            False,
            f"contacts outside the friction cone ({np.degrees(max(angle_first, angle_second)):.0f} deg)",
            targets[0],
        )
    return Verdict(True, "antipodal", targets[0])


def _cups(grasp: Grasp, scene: TruthScene, gripper: GripperSpec, options: CheckOptions) -> Verdict:
    radius = gripper.cup_diameters_m[0] / 2 if gripper.cup_diameters_m else DEFAULT_CUP_RADIUS_M
    cups = grasp.contacts if len(grasp.contacts) else grasp.position[None]
    if grasp.modality in ("double_suction", "double_object_suction") and len(cups) != 2:
        return Verdict(False, "a double suction grasp needs two cup contacts")
    targets = []
    for cup in cups:
        verdict = _cup(cup, grasp.rotation, radius, scene, options)
        if not verdict.valid:
            return verdict
        targets.append(verdict.target)
    if grasp.modality == "double_object_suction":
        if targets[0] == targets[1]:
            return Verdict(False, "both cups on the same object", targets[0])
        return Verdict(True, "both cups seal", "+".join(t for t in targets if t))
    if len(set(targets)) != 1:
        return Verdict(False, "the cups are on different objects")
    return Verdict(True, "cup seals" if len(cups) == 1 else "both cups seal", targets[0])


def _landing(
    points: np.ndarray, approach: np.ndarray, scene: TruthScene, options: CheckOptions, tool: str
) -> tuple[Verdict | None, str | None, np.ndarray, list[str | None], np.ndarray]:
    """Rays from BACK_M behind each point along the approach. The first point must land on an object
    (not the table or a wall) within `reach_m`: (a failure verdict or None, its target, distances,
    bodies and normals of all rays)."""
    t, names, normals = scene.cast(points - approach * BACK_M, approach, 2 * BACK_M)
    target = names[0]
    if not np.isfinite(t[0]):
        return Verdict(False, f"nothing under the {tool}"), None, t, names, normals
    if target in OBSTACLES:
        return Verdict(False, f"{tool} on the {target}"), None, t, names, normals
    if abs(t[0] - BACK_M) > options.reach_m:
        failure = Verdict(False, f"{tool} {abs(t[0] - BACK_M) * 1000:.0f} mm off the surface", target)
        return failure, target, t, names, normals
    return None, target, t, names, normals


def _cup(
    centre: np.ndarray, rotation: np.ndarray, radius: float, scene: TruthScene, options: CheckOptions
) -> Verdict:
    axis, binormal, approach = rotation.T
    angles = np.arange(options.ring_points) * 2 * np.pi / options.ring_points
    ring = centre + radius * (np.cos(angles)[:, None] * axis + np.sin(angles)[:, None] * binormal)
    failure, target, t, names, normals = _landing(np.vstack([centre, ring]), approach, scene, options, "cup")
    if failure is not None:
        return failure
    if any(n != target for n in names):
        return Verdict(False, "cup rim off the target", target)
    rim = ring + approach * (t[1:, None] - BACK_M)
    gap = _plane_spread(rim)
    if gap > options.cup_gap_m:
        return Verdict(False, f"cup rim gap {gap * 1000:.1f} mm", target)
    tilt = np.degrees(np.arccos(np.clip(normals[0] @ -approach, -1, 1)))
    if tilt > options.cup_angle_deg:
        return Verdict(False, f"surface {tilt:.0f} deg from the approach", target)
    return Verdict(True, "cup seals", target)


def _multi_cup(grasp: Grasp, scene: TruthScene, gripper: GripperSpec, options: CheckOptions) -> Verdict:
    approach = grasp.approach
    if not len(grasp.contacts):
        return Verdict(False, "no active cup", grasp.object_id or None)
    t, names, _ = scene.cast(grasp.contacts - approach * BACK_M, approach, 2 * BACK_M)
    landed = [n for n, d in zip(names, t, strict=True) if n is not None and n not in OBSTACLES]
    landed = [n for n, d in zip(names, t, strict=True) if n in landed and d <= BACK_M + options.reach_m]
    if grasp.object_id in scene.meshes:
        target = grasp.object_id
    elif landed:  # a planner that names no object aims at the one most of its active cups land on
        target = max(dict.fromkeys(landed), key=landed.count)
    else:
        return Verdict(False, "no active cup lands on an object")
    off_target = any(name != target for name in landed)
    radius = max(gripper.cup_diameters_m) / 2 if gripper.cup_diameters_m else DEFAULT_CUP_RADIUS_M
    verdicts = [_cup(cup, grasp.rotation, radius, scene, options) for cup in grasp.contacts]
    sealing = sum(v.valid and v.target == target for v in verdicts)
    if sealing:
        return Verdict(True, f"{sealing} of {len(verdicts)} active cups seal", target, off_target)
    reasons = [v.reason for v in verdicts if v.target in (None, target)] or [v.reason for v in verdicts]
    return Verdict(False, reasons[0], target, off_target)


def _hand(grasp: Grasp, scene: TruthScene, gripper: GripperSpec, options: CheckOptions) -> Verdict:
    """A gripper-frame pose with open fingers (the spheres planner): the gripper's collision bodies at
    the pose must hold no point of the true bodies and stay above the table, and the fingers, closed on
    the target, must hold it (`grippers.closing`); the paper's reach test goes with it in `details`."""
    from graspctl.pipeline.spheres.hand_model import hand_model_for

    model = hand_model_for(gripper)
    reach = _reach(grasp, scene, gripper, model, options)
    details = {"reach_valid": reach.valid, "reach_reason": reach.reason}
    target = _nearest_object(scene, grasp.rotation @ model.workspace_centroid + grasp.position)
    if target is None:
        return Verdict(False, "no labelled object", None, details=details)
    closing_options = ClosingOptions(inside_m=MESH_INSIDE_M if scene.kind == "mesh" else POINTS_INSIDE_M)
    closing = closing_model(gripper).close(
        make_transform(grasp.rotation, grasp.position), _closing_scene(scene, target), closing_options
    )
    details["closing_contacts"] = len(closing.contacts)
    return Verdict(closing.holds, closing.reason, target, details=details)


_CLOSING_SCENES: list[tuple[TruthScene, str, ClosingScene]] = []  # the last one built, per process


def _closing_scene(scene: TruthScene, target: str) -> ClosingScene:
    """The target's surface points, every other body's and the table, for closing fingers on (the
    last one is kept: the grasp files of one capture share it)."""
    if _CLOSING_SCENES and _CLOSING_SCENES[0][0] is scene and _CLOSING_SCENES[0][1] == target:
        return _CLOSING_SCENES[0][2]
    others = {body: scene.surface_points(body) for body in scene.bodies() if body != target}
    plane = None if scene.labels.table_plane is None else np.asarray(scene.labels.table_plane, dtype=float)
    built = ClosingScene(scene.surface_points(target), plane, others, target_name=target)
    _CLOSING_SCENES[:] = [(scene, target, built)]
    return built


def _nearest_object(scene: TruthScene, point: np.ndarray) -> str | None:
    """The labelled object whose surface comes nearest the point (the hand's workspace centre)."""
    distances = {
        obj.object_id: float(np.linalg.norm(scene.surface_points(obj.object_id) - point, axis=1).min())
        for obj in scene.labels.objects
    }
    return min(distances, key=lambda k: distances[k]) if distances else None


def _reach(
    grasp: Grasp, scene: TruthScene, gripper: GripperSpec, model: Any, options: CheckOptions
) -> Verdict:
    """The spheres paper's success test: the gripper's point model at the pose is above the table and
    outside every body; then a jaw gripper closes onto the target with antipodal contacts, and a hand
    needs three fingertip workspaces on the target's surface with the thumb opposing the others."""
    pose_points = model.cloud @ grasp.rotation.T + grasp.position
    if scene.labels.table_plane is not None:
        plane = np.asarray(scene.labels.table_plane, dtype=float)
        if (pose_points @ plane[:3] + plane[3]).min() < 0:
            return Verdict(False, "gripper below the table")
    inside = scene.occupied(pose_points)
    if inside is not None:
        return Verdict(False, f"gripper inside {inside}")
    if gripper.kind == "parallel":
        centre = grasp.rotation @ model.workspace_centroid + grasp.position
        closing = Grasp(
            grasp.object_id,
            "two_finger",
            centre,
            grasp.rotation,
            grasp.score,
            opening_m=gripper.max_opening_m - 2 * options.open_margin_m,
        )
        return _two_finger(closing, scene, gripper, options)
    reached, target = [], None
    for finger, (centres, radii) in enumerate(zip(model.sphere_centres, model.sphere_radii, strict=True)):
        world = centres @ grasp.rotation.T + grasp.position
        touched = scene.surface_within(world, radii)
        if touched:
            reached.append(finger)
            target = target or touched
    if len(reached) < 3 or 0 not in reached:
        return Verdict(False, f"{len(reached)} fingertip workspaces reach the object", target)
    if target is None:
        return Verdict(False, "no fingertip workspace reaches the object")
    obj = scene.meshes[target][0].mean(axis=0)
    fingers = model.finger_centroids @ grasp.rotation.T + grasp.position
    if (fingers[0] - obj) @ (fingers[1:].mean(axis=0) - obj) >= 0:
        return Verdict(False, "the thumb does not oppose the fingers", target)
    return Verdict(True, f"{len(reached)} fingers reach, thumb opposing", target)


def _plane_spread(points: np.ndarray) -> float:
    """Peak-to-peak distance of points from their least-squares plane: how far a cup rim that tilts
    to the surface stays from sealing all round."""
    centred = points - points.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
    return float(np.ptp(centred @ normal))


def _magnetic(grasp: Grasp, scene: TruthScene, options: CheckOptions) -> Verdict:
    failure, target, *_ = _landing(grasp.position[None], grasp.approach, scene, options, "magnet")
    if failure is not None or target is None:
        return failure or Verdict(False, "nothing under the magnet")
    if not scene.label(target).metallic:
        return Verdict(False, "magnet on a non-metallic object", target)
    return Verdict(True, "magnet on metal", target)
