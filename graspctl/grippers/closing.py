"""Closing a URDF gripper's fingers onto points: the test that a planned pose really grasps.

The gripper stands at its pose in the open configuration; its collision geometry (the URDF's boxes,
spheres and meshes, each taken as its convex hull) must hold no scene point deeper than `inside_m` and
stay above the table. Then each finger closes alone, thumb first, its joints moving together from the
open configuration towards the closed one (`GripperSpec.closed_joints`) in steps of at most `step_rad`
or `step_m`, until one of its bodies first comes within `contact_m` of a point or reaches the table, or
the finger reaches the closed configuration. A finger stops at what it touches first, as a
position-controlled finger stops against a surface.

The grasp holds when the thumb (the first fingertip frame; for a jaw gripper its first jaw) and at least
one other finger stop on the target, no finger stops on another body first (a finger the table stops
rests there and holds nothing, unless `table_stops_finger` is off), and the contacts, with the palm's
where the target touches it, oppose: no direction exists along which the target could leave every
contact's friction cone (coefficient `friction`; each contact's normal from the target's own surface,
`ClosingScene.contact_normal`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial.distance import cdist

from graspctl.core.option_checks import non_negative, positive, within
from graspctl.errors import InputError
from graspctl.grippers.kinematics import GripperKinematics, finger_frames, frames_below, package_dirs
from graspctl.grippers.spec import GripperSpec

TABLE = "table"
# why a closing fails, by kind (ClosingResult.failure)
INSIDE = "inside the open gripper"
BELOW_TABLE = "open gripper below the table"
OTHER_FIRST = "a finger meets something else first"
THUMB_MISSES = "the thumb closes on nothing"
THUMB_ALONE = "only the thumb touches the target"
NOT_OPPOSING = "the contacts do not oppose"
OPPOSITION_DIRECTIONS = 2000  # unit directions sampled for the opposition test
NORMAL_DIRECTIONS = 8000  # and for contact normals (about 2.3 degrees apart)
SWEEP_CHUNK = 8  # closing steps tested together
MAX_SWEEPS = 64  # finger sweeps kept per gripper (one per finger and open configuration)


@dataclass(frozen=True)
class ClosingOptions:
    step_rad: float = 0.02  # largest joint step of a closing finger (revolute joints)
    step_m: float = 0.002  # and of a prismatic one (at most contact_m, so that no point is stepped over)
    contact_m: float = 0.002  # a point this close to a body's surface (or inside it) touches it
    inside_m: float = 0.002  # at the open pose, a point deeper than this inside a body is a collision
    friction: float = 0.5  # coefficient of the contacts' friction cones
    support_radius_m: float = 0.01  # target points this near a contact decide its normal
    support_slack_m: float = 0.0002  # how far beyond the best-fitting plane's a supporting plane may cut
    # a finger the table stops before it reaches the target rests there and holds nothing, as the
    # fingers of a hand that picks a flat object do; false: such a finger fails the grasp
    table_stops_finger: bool = True

    def __post_init__(self) -> None:
        within("step_rad", self.step_rad, 1e-4, 0.2)
        within("step_m", self.step_m, 1e-5, 0.01)
        within("contact_m", self.contact_m, 0.0, 0.02)
        within("inside_m", self.inside_m, 0.0, 0.02)
        positive("friction", self.friction)
        positive("support_radius_m", self.support_radius_m)
        non_negative("support_slack_m", self.support_slack_m)


@dataclass
class FingerContact:
    """How one finger ended: what it touched first (the target's or another body's name, `TABLE`, or
    None when it closed on nothing), where, the target's inward surface normal there, and its joints."""

    finger: str  # its fingertip frame
    touched: str | None
    point: np.ndarray | None  # (3,) in the scene's frame
    normal: np.ndarray | None  # (3,) unit, into the target
    joints: dict[str, float]
    on_target: bool = False


@dataclass
class ClosingResult:
    holds: bool
    reason: str
    fingers: list[FingerContact]
    closed_joints: dict[str, float]  # every joint where the fingers stopped
    inside_open: int = 0  # scene points inside the gripper at the open pose
    failure: str | None = None  # the kind of failure (INSIDE, ..., NOT_OPPOSING), None when it holds

    @property
    def on_target(self) -> list[FingerContact]:
        """The fingers that touch the target."""
        return [f for f in self.fingers if f.on_target and f.point is not None]

    @property
    def contacts(self) -> np.ndarray:
        """(k, 3) the points where fingers touch the target (`on_target`'s order)."""
        points = [f.point for f in self.on_target]
        return np.array(points) if points else np.zeros((0, 3))


@dataclass
class _Body:
    """One collision body as a convex shape in its own frame: `signed` is its distance function."""

    name: str
    geometry: int  # index in the pinocchio geometry model
    finger: int | None  # index in the fingertip frames, None for the palm
    vertices: np.ndarray  # (V, 3) hull vertices (points on a sphere's surface for a sphere)
    normals: np.ndarray  # (F, 3) outward unit face normals (empty for a sphere)
    offsets: np.ndarray  # (F,) so that normals @ p + offsets <= 0 inside
    sphere_radius: float | None = None
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))
    reach: float = 0.0  # the farthest vertex from `centre`

    def signed(self, local: np.ndarray, exact_within: float) -> np.ndarray:
        """(n,) distance outside the body (negative inside) of points (n, 3) in the body's frame; for
        polytopes the largest face distance, exact near the faces and a lower bound farther out. A
        point more than `exact_within` outside the hull's box gets its distance to the box, a lower
        bound of the hull's: every test against a distance up to `exact_within` decides alike."""
        if self.sphere_radius is not None:
            return np.linalg.norm(local, axis=1) - self.sphere_radius
        low, high = self.vertices.min(axis=0), self.vertices.max(axis=0)
        out = np.maximum(low - local, local - high).max(axis=1)
        close = out <= exact_within
        if close.any():
            out[close] = (local[close] @ self.normals.T + self.offsets).max(axis=1)
        return out

    def outward(self, local: np.ndarray) -> np.ndarray:
        """(n, 3) the body's outward unit normal (its frame) at the surface nearest each point (n, 3)
        near it: the way the body pushes what it touches there."""
        if self.sphere_radius is not None:
            return local / np.maximum(np.linalg.norm(local, axis=1, keepdims=True), 1e-12)
        return self.normals[np.argmax(local @ self.normals.T + self.offsets, axis=1)]


@dataclass
class _Finger:
    tip: str
    joints: np.ndarray  # indices into q of the joints that move while it closes
    closed: np.ndarray  # their closed values


class ClosingModel:
    """A URDF gripper's collision bodies and fingers, ready to close at any pose."""

    def __init__(self, spec: GripperSpec) -> None:
        import pinocchio as pin

        self.spec = spec
        self.kinematics = GripperKinematics(spec)
        model = self.kinematics.model
        self._pin = pin
        self.geometry = pin.buildGeomFromUrdf(
            model, str(spec.urdf), pin.COLLISION, package_dirs=package_dirs()
        )
        self._data = model.createData()
        self._geometry_data = self.geometry.createData()
        self._base = model.getFrameId(spec.base_frame)
        self.fingers = _fingers(self.kinematics, spec)
        chains = finger_frames(self.kinematics, spec.fingertip_frames)
        below = frames_below(model, self._base)
        self.bodies: list[_Body] = []
        for index, obj in enumerate(self.geometry.geometryObjects):
            if obj.parentFrame not in below:
                continue
            frame = model.frames[obj.parentFrame].name
            finger = next((k for k, chain in enumerate(chains) if frame in chain), None)
            body = _convex_body(obj, index, finger)
            if body is not None:
                self.bodies.append(body)
        if not any(b.finger is not None for b in self.bodies):
            raise InputError(Path(spec.urdf or spec.name), "no collision body moves with a finger")
        self.q_open = self.kinematics.open_configuration
        self._sweeps: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

    def placements(self, q: np.ndarray, bodies: list[int] | None = None) -> list[np.ndarray]:
        """4x4 pose of each body (in `bodies` order, or the given body numbers) in the gripper's base
        frame at configuration q."""
        pin = self._pin
        model = self.kinematics.model
        pin.forwardKinematics(model, self._data, q)
        pin.updateFramePlacements(model, self._data)
        pin.updateGeometryPlacements(model, self._data, self.geometry, self._geometry_data)
        base_inv = self._data.oMf[self._base].inverse()
        chosen = self.bodies if bodies is None else [self.bodies[k] for k in bodies]
        return [(base_inv * self._geometry_data.oMg[b.geometry]).homogeneous for b in chosen]

    def close(
        self,
        pose: np.ndarray,
        scene: ClosingScene,
        options: ClosingOptions = ClosingOptions(),
        q_open: np.ndarray | None = None,
    ) -> ClosingResult:
        """Close the gripper at `pose` (4x4, its base frame in the scene's frame) in `scene`, from the
        open configuration (`q_open`, default the description's)."""
        q0 = self.q_open if q_open is None else np.asarray(q_open, dtype=float)
        open_at = self.placements(q0)
        # what lies near each body at the open pose: for the test of points inside it and the palm's touch
        open_worlds = [pose @ placement for placement in open_at]
        reaches = [body.reach + options.contact_m for body in self.bodies]
        open_depths = scene.depths_of_many(self.bodies, open_worlds, reaches, options.contact_m)
        inside, hit = self._inside(scene, open_depths, options)
        if inside:
            return ClosingResult(
                False, f"{inside} points of {hit} inside the open gripper", [], {}, inside, INSIDE
            )
        if scene.below_table(pose, self.bodies, open_at, options.inside_m):
            return ClosingResult(False, "the open gripper is below the table", [], {}, 0, BELOW_TABLE)
        q = q0.copy()
        fingers: list[FingerContact] = []
        for k, finger in enumerate(self.fingers):  # thumb first: the others need not close once it fails
            fingers.append(self._close_finger(finger, k, scene, pose, q0, q, options))
            if _spoils(fingers[-1], k, options):
                break
        closed = dict(zip(self.kinematics.joint_names, map(float, q), strict=True))
        if _spoils(fingers[-1], len(fingers) - 1, options):
            return _verdict(fingers, [], closed, options)
        palm = [
            touch
            for body, world, found in zip(self.bodies, open_worlds, open_depths, strict=True)
            if body.finger is None and (touch := scene.touch(body, world, options, found)) is not None
        ]
        palm_normals = [t.normal for t in palm if t.target and t.normal is not None]
        return _verdict(fingers, palm_normals, closed, options)

    def _inside(
        self,
        scene: ClosingScene,
        depths: list[list[tuple[int, np.ndarray, np.ndarray]]],
        options: ClosingOptions,
    ) -> tuple[int, str]:
        """How many scene points lie deeper than `inside_m` in any body, and whose they are, from each
        body's `ClosingScene.depths` (exact inside every body)."""
        count, names = 0, set()
        for found in depths:
            for number, depth, _ in found:
                deep = int((depth < -options.inside_m).sum())
                if deep:
                    count += deep
                    names.add(scene.bodies[number][0])
        return count, " and ".join(sorted(names))

    def _close_finger(
        self,
        finger: _Finger,
        index: int,
        scene: ClosingScene,
        pose: np.ndarray,
        q0: np.ndarray,
        q: np.ndarray,
        options: ClosingOptions,
    ) -> FingerContact:
        """Step the finger from q0 towards its closed values until a body touches something; writes
        the finger's stopping joints into q."""
        configurations, placements = self._sweep(index, q0, options)
        moving = [b for b in self.bodies if b.finger == index]
        for first in range(0, len(configurations), SWEEP_CHUNK):  # a chunk at a time: most fingers stop early
            worlds = np.einsum("ij,sbjk->sbik", pose, placements[first : first + SWEEP_CHUNK])  # (S, B, 4, 4)
            found = scene.first_touching_step(moving, worlds, options)
            if found is not None:
                step, body = found
                q[finger.joints] = configurations[first + step][finger.joints]
                touch = scene.first_touch([moving[body]], [worlds[step, body]], options)
                assert touch is not None
                return FingerContact(
                    finger.tip, touch.body, touch.point, touch.normal, self._joints(finger, q), touch.target
                )
        q[finger.joints] = configurations[-1][finger.joints]
        return FingerContact(finger.tip, None, None, None, self._joints(finger, q))

    def _sweep(self, index: int, q0: np.ndarray, options: ClosingOptions) -> tuple[np.ndarray, np.ndarray]:
        """A finger's closing steps from q0: configurations (S, nq) and its bodies' placements in the
        base frame (S, B, 4, 4). They do not depend on the pose, so each is computed once and kept."""
        key = (index, q0.tobytes(), options.step_rad, options.step_m)
        if key not in self._sweeps:
            finger = self.fingers[index]
            start = q0[finger.joints]
            travel = finger.closed - start
            revolute = np.array([self.revolute(j) for j in finger.joints])
            steps = np.where(revolute, np.abs(travel) / options.step_rad, np.abs(travel) / options.step_m)
            count = max(1, int(np.ceil(steps.max(initial=0.0))))
            configurations = np.repeat(q0[None], count, axis=0)
            configurations[:, finger.joints] = start + np.outer(np.arange(1, count + 1) / count, travel)
            bodies = [k for k, b in enumerate(self.bodies) if b.finger == index]
            placements = np.array([self.placements(c, bodies) for c in configurations])
            if len(self._sweeps) > MAX_SWEEPS:
                self._sweeps.clear()
            self._sweeps[key] = (configurations, placements)
        return self._sweeps[key]

    def revolute(self, joint: int) -> bool:
        """Whether the joint at this index of q turns (else it slides)."""
        model = self.kinematics.model
        kind = model.joints[_joint_of(model, joint)].shortname()
        return "Prismatic" not in kind and not kind.startswith("JointModelP")

    def _joints(self, finger: _Finger, q: np.ndarray) -> dict[str, float]:
        names = self.kinematics.joint_names
        return {names[j]: float(q[j]) for j in finger.joints}


def _centre(body: _Body, world: np.ndarray) -> np.ndarray:
    """(3,) the body's centre in the scene's frame, for the body at `world` (its 4x4 pose there)."""
    return world[:3, :3] @ body.centre + world[:3, 3]


class Touch(NamedTuple):
    """What a gripper body touches: the scene body's name (or `TABLE`), the contact point (3,), and on
    the target (`target`) the inward unit normal there."""

    body: str
    point: np.ndarray
    normal: np.ndarray | None
    target: bool


class ClosingScene:
    """What closing fingers may touch, in one frame: the target's points (n, 3), the points (m, 3) of
    every other body by name, and the table plane (a, b, c, d) with its normal towards the objects.
    Built once, closed on at any number of poses."""

    def __init__(
        self,
        target: np.ndarray,
        table_plane: np.ndarray | None = None,
        others: dict[str, np.ndarray] | None = None,
        target_name: str = "target",
    ) -> None:
        self.target = np.asarray(target, dtype=float).reshape(-1, 3)
        if len(self.target) < 3:
            raise ValueError("the target has fewer than 3 points")
        self.table_plane = None if table_plane is None else np.asarray(table_plane, dtype=float)
        bodies = [
            (target_name, self.target),
            *((n, np.asarray(p, float).reshape(-1, 3)) for n, p in (others or {}).items()),
        ]
        self.bodies = [(name, points) for name, points in bodies if len(points)]
        self.trees = [cKDTree(points) for _, points in self.bodies]

    def depths(
        self, body: _Body, world: np.ndarray, radius: float, exact_within: float
    ) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """(scene body number, signed distances (k,), point indices (k,)) of each scene body's points
        within `radius` of the gripper body's centre, for the gripper body at `world` (its 4x4 pose);
        distances beyond `exact_within` are lower bounds (`_Body.signed`)."""
        return self.depths_of_many([body], [world], [radius], exact_within)[0]

    def depths_of_many(
        self, bodies: list[_Body], worlds: list[np.ndarray], radii: list[float], exact_within: float
    ) -> list[list[tuple[int, np.ndarray, np.ndarray]]]:
        """`depths` for several gripper bodies at once (one neighbour query per scene body for all of
        them), in `bodies` order."""
        centres = np.array([_centre(body, world) for body, world in zip(bodies, worlds, strict=True)])
        found: list[list[tuple[int, np.ndarray, np.ndarray]]] = [[] for _ in bodies]
        for number, ((_, points), tree) in enumerate(zip(self.bodies, self.trees, strict=True)):
            for k, near in enumerate(tree.query_ball_point(centres, np.asarray(radii, dtype=float))):
                if near:
                    near = np.asarray(near, dtype=int)
                    local = (points[near] - worlds[k][:3, 3]) @ worlds[k][:3, :3]
                    found[k].append((number, bodies[k].signed(local, exact_within), near))
        return found

    def below_table(
        self, pose: np.ndarray, bodies: list[_Body], placements: list[np.ndarray], tolerance_m: float
    ) -> bool:
        """Whether any body (at `pose` @ its placement) reaches deeper than `tolerance_m` below the table."""
        return any(self._below([b], [pose @ p], tolerance_m) for b, p in zip(bodies, placements, strict=True))

    def _below(self, bodies: list[_Body], worlds: list[np.ndarray], tolerance_m: float) -> bool:
        if self.table_plane is None:
            return False
        normal, offset = self.table_plane[:3], self.table_plane[3]
        for body, world in zip(bodies, worlds, strict=True):
            vertices = body.vertices @ world[:3, :3].T + world[:3, 3]
            if (vertices @ normal + offset).min() < -tolerance_m:
                return True
        return False

    def first_touching_step(
        self, bodies: list[_Body], worlds: np.ndarray, options: ClosingOptions
    ) -> tuple[int, int] | None:
        """The first of S steps at which any of the bodies (poses `worlds` (S, B, 4, 4)) touches a
        point or reaches below the table, and the first body (in `bodies` order) that does then; None
        when none does. Every body's whole sweep at once."""
        steps, count = worlds.shape[:2]
        rotations, translations = worlds[:, :, :3, :3], worlds[:, :, :3, 3]  # (S, B, 3, 3), (S, B, 3)
        firsts = np.full(count, steps)
        if self.table_plane is not None:
            # a vertex's height is its dot product with the table normal in the body's frame
            ups = np.einsum("sbji,j->sbi", rotations, self.table_plane[:3])
            lifts = translations @ self.table_plane[:3] + self.table_plane[3]  # (S, B)
            for b, body in enumerate(bodies):
                below = np.flatnonzero((ups[:, b] @ body.vertices.T).min(axis=1) + lifts[:, b] < 0)
                if len(below):
                    firsts[b] = below[0]
        centres = np.einsum("sbij,bj->sbi", rotations, np.array([b.centre for b in bodies])) + translations
        reach = np.array([b.reach for b in bodies]) + options.contact_m
        flat = centres.reshape(-1, 3)
        middle = flat.mean(axis=0)
        radius = float(np.linalg.norm(flat - middle, axis=1).max() + reach.max())
        for (_, points), tree in zip(self.bodies, self.trees, strict=True):
            near = tree.query_ball_point(middle, radius)
            if not near:
                continue
            # only the (step, body, point) triples within the body's reach of its centre at that step
            chosen = points[near]
            pairs, index = np.nonzero(cdist(flat, chosen) <= np.tile(reach, steps)[:, None])
            if not len(pairs):
                continue
            at, owner = np.divmod(pairs, count)
            local = np.einsum("ni,nij->nj", chosen[index] - translations[at, owner], rotations[at, owner])
            for b, body in enumerate(bodies):
                mine = owner == b
                if mine.any():
                    touching = at[mine][body.signed(local[mine], options.contact_m) <= options.contact_m]
                    if len(touching):
                        firsts[b] = min(firsts[b], int(touching.min()))
        step = int(firsts.min(initial=steps))
        return (step, int(np.argmax(firsts == step))) if step < steps else None

    def first_touch(
        self, bodies: list[_Body], worlds: list[np.ndarray], options: ClosingOptions
    ) -> Touch | None:
        """What gripper bodies (at `worlds`, their 4x4 poses) touch first, or None."""
        for body, world in zip(bodies, worlds, strict=True):
            if self._below([body], [world], 0.0):
                return Touch(TABLE, _centre(body, world), None, False)
            touch = self.touch(body, world, options)
            if touch is not None:
                return touch
        return None

    def touch(
        self,
        body: _Body,
        world: np.ndarray,
        options: ClosingOptions,
        depths: list[tuple[int, np.ndarray, np.ndarray]] | None = None,
    ) -> Touch | None:
        """The scene body one gripper body at `world` touches (points within `contact_m`), the contact
        point, and on the target the inward contact normal (`contact_normal`, for the way the gripper
        body pushes there: its face's outward normal); None when it touches nothing. `depths`: the
        body's `depths` there within reach + `contact_m`, exact to `contact_m`, when already known."""
        if depths is None:
            depths = self.depths(body, world, body.reach + options.contact_m, options.contact_m)
        for number, depth, index in depths:
            touching = depth <= options.contact_m
            if not touching.any():
                continue
            name, points = self.bodies[number]
            near = index[touching]
            point = points[near].mean(axis=0)
            if number != 0:  # not the target
                return Touch(name, point, None, False)
            local = (points[near] - world[:3, 3]) @ world[:3, :3]
            push = world[:3, :3] @ body.outward(local).mean(axis=0)
            return Touch(name, point, self.contact_normal(points[near], push, options), True)
        return None

    def contact_normal(self, touched: np.ndarray, push: np.ndarray, options: ClosingOptions) -> np.ndarray:
        """(3,) the inward unit normal of the target where a gripper body pushing along `push` touches
        the points `touched` (k, 3): of the planes that support the target's surface there (every target
        point within `support_radius_m` lies behind the plane, to `support_slack_m` beyond the best
        plane's fit), the one whose normal comes nearest the push. On a face that is the face's normal;
        on an edge or a corner, where a flat pad presses, the edge's normal nearest the pad's: the
        surface itself decides, not normals estimated across the edge."""
        push = push / max(float(np.linalg.norm(push)), 1e-12)
        contact = touched[np.argmax(touched @ -push)]  # the touched point nearest the pushing body
        patch = self.target[self.trees[0].query_ball_point(contact, options.support_radius_m)] - contact
        directions = _sphere_directions(NORMAL_DIRECTIONS)
        outward = directions[directions @ push < 0]  # the surface faces the body that pushes on it
        lift = (patch @ outward.T).max(axis=0)  # how far the patch reaches in front of each plane
        supporting = outward[lift <= lift.min() + options.support_slack_m]
        return -supporting[np.argmax(supporting @ -push)]


def _spoils(finger: FingerContact, index: int, options: ClosingOptions) -> bool:
    """Whether this finger's ending fails the grasp whatever the others do: the thumb (index 0) off the
    target, or any finger on another body (or on the table, unless the table may stop it)."""
    if index == 0:
        return not finger.on_target
    if finger.touched == TABLE:
        return not options.table_stops_finger
    return finger.touched is not None and not finger.on_target


def _verdict(
    fingers: list[FingerContact], palm: list[np.ndarray], closed: dict[str, float], options: ClosingOptions
) -> ClosingResult:
    """Whether the finger contacts, with the palm's (its inward normals, where the target rests on the
    palm), hold the target (see the module's description)."""
    for finger in fingers:
        if finger.touched == TABLE and options.table_stops_finger and finger is not fingers[0]:
            continue
        if finger.touched is not None and not finger.on_target:
            reason = f"{finger.finger} meets the {finger.touched} first"
            return ClosingResult(False, reason, fingers, closed, failure=OTHER_FIRST)
    on_target = [f for f in fingers if f.on_target]
    if not fingers[0].on_target:
        reason = f"{fingers[0].finger} (the thumb) closes on nothing"
        return ClosingResult(False, reason, fingers, closed, failure=THUMB_MISSES)
    if len(on_target) < 2:
        return ClosingResult(False, THUMB_ALONE, fingers, closed, failure=THUMB_ALONE)
    normals = np.array([f.normal for f in on_target if f.normal is not None] + palm)
    if len(normals) < 2 or not opposing(normals, options.friction):
        return ClosingResult(False, NOT_OPPOSING, fingers, closed, failure=NOT_OPPOSING)
    return ClosingResult(True, f"{len(on_target)} fingers close on the target", fingers, closed)


def opposing(normals: np.ndarray, friction: float) -> bool:
    """Whether contacts with inward unit normals (k, 3) and friction cones of coefficient `friction`
    leave the object no free direction: for every unit direction u some contact's cone holds a force
    with no component along u, i.e. min over contacts of u . n <= sin(atan(friction))."""
    directions = _sphere_directions(OPPOSITION_DIRECTIONS)
    limit = np.sin(np.arctan(friction))
    return bool((directions @ normals.T).min(axis=1).max() <= limit)


@lru_cache(maxsize=2)
def _sphere_directions(count: int) -> np.ndarray:
    """(count, 3) unit vectors spread evenly on the sphere (a Fibonacci lattice)."""
    k = np.arange(count) + 0.5
    polar = np.arccos(1 - 2 * k / count)
    azimuth = np.pi * (1 + 5**0.5) * k
    return np.column_stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)])


def _fingers(kinematics: GripperKinematics, spec: GripperSpec) -> list[_Finger]:
    """Each fingertip's closing joints and their closed values, from the description's closed_joints."""
    if not spec.closed_joints:
        raise InputError(Path(spec.source or spec.name), "the gripper description gives no closed_joints")
    names = kinematics.joint_names
    chains = finger_frames(kinematics, spec.fingertip_frames)
    fingers = []
    for tip, chain in zip(spec.fingertip_frames, chains, strict=True):
        joints, closed = [], []
        for name, value in spec.closed_joints.items():
            if name not in names:
                raise InputError(Path(spec.source or spec.name), f"closed_joints names {name!r}, not a joint")
            if name in chain:
                index = names.index(name)
                limit = {"upper": kinematics.upper[index], "lower": kinematics.lower[index]}
                joints.append(index)
                closed.append(float(limit[value]) if isinstance(value, str) else float(value))
        fingers.append(
            _Finger(tip, np.array(joints, dtype=int), np.clip(closed, *_limits(kinematics, joints)))
        )
    return fingers


def _limits(kinematics: GripperKinematics, joints: list[int]) -> tuple[np.ndarray, np.ndarray]:
    return kinematics.lower[joints], kinematics.upper[joints]


def _joint_of(model: Any, q_index: int) -> int:
    """The joint whose configuration starts at q index `q_index`."""
    return next(j for j in range(1, model.njoints) if model.joints[j].idx_q == q_index)


def _convex_body(obj: Any, index: int, finger: int | None) -> _Body | None:
    """The collision object's convex shape in its own frame (a box, a sphere, or a mesh's hull)."""
    shape = type(obj.geometry).__name__
    if shape == "Sphere":
        radius = float(obj.geometry.radius)
        vertices = radius * _sphere_directions(64)
        return _Body(
            obj.name, index, finger, vertices, np.zeros((0, 3)), np.zeros(0), radius, np.zeros(3), radius
        )
    if shape == "Box":
        half = np.asarray(obj.geometry.halfSide, dtype=float)
        vertices = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3) * half
    elif obj.meshPath and Path(obj.meshPath).exists():
        import open3d as o3d

        mesh = o3d.io.read_triangle_mesh(obj.meshPath)
        vertices = np.asarray(mesh.vertices, dtype=float) * np.asarray(obj.meshScale)
    else:
        return None
    hull = ConvexHull(vertices)
    vertices = vertices[hull.vertices]
    centre = vertices.mean(axis=0)
    reach = float(np.linalg.norm(vertices - centre, axis=1).max())
    return _Body(
        obj.name, index, finger, vertices, hull.equations[:, :3], hull.equations[:, 3], None, centre, reach
    )


_MODELS: dict[str, ClosingModel] = {}


def closing_model(spec: GripperSpec) -> ClosingModel:
    """The gripper's closing model, built once per description and process."""
    key = str(spec)
    if key not in _MODELS:
        _MODELS[key] = ClosingModel(spec)
    return _MODELS[key]
