"""A gripper and rigid objects in MuJoCo, for executing a grasp physically.

Two kinds of tool:

- a URDF gripper (`grippers.closing.ClosingModel`), built from the collision bodies the closing check
  uses (the URDF's boxes, spheres and meshes below its base frame, each as its convex hull) on the URDF's
  own kinematic tree: one MuJoCo body per joint, its placement and axis from pinocchio, mimic joints
  coupled. Every closing joint is position-controlled, its force or torque limited to the description's
  `closing_effort` (else the URDF's effort limit); the tool's bodies never collide with each other;
- a `SuctionTool`: collision boxes behind a face that carries cups (or a magnet). A cup seals when its
  rim lies on one object's surface within `seal_gap_m` all round; a sealed cup holds that object by a
  weld that lets go once the force it carries exceeds the cup's rated force.

Either tool's base floats and is held by a weld to a mocap body, which the execution moves. Objects are
free bodies (convex parts each, with a mass and a friction coefficient) standing on a table plane at
z = 0 in the world frame. MuJoCo takes the larger of two touching surfaces' friction coefficients; the
table and the tool are given `SURFACE_FRICTION`, below every object's, so that each object's own
coefficient rules its contacts.

`execute` runs one protocol for every tool: the scene settles until at rest; the tool stands
`approach_m` back along its approach, moves in at `speed_m_s`, closes its fingers or activates its cups,
lifts by `lift_m`, holds for `hold_s`, rises until what it carries clears every other object, then
carries it sideways (`transport_accel_m_s2` up to speed, the same down to rest). The execution fails, in
the first phase where it happens, when the scene does not stand (the target moves more than `slip_m`
while the scene settles, before the tool moves), the tool pushed the target more than `slip_m` before it
closed ("pushed on approach"), no finger touches the target once closed ("missed on closing"), no cup
seals on it ("seal lost"), it did not rise with the tool (it ends the lift more than `slip_m` short of
`lift_m`: "slipped on lift"), it moved more than `slip_m` relative to the tool after the lift ("slipped
in hold", "slipped in transport"), a cup's weld let go ("cup force exceeded"), or at the end another
object moved more than `collateral_m` ("collateral"). `shake` is the shake test of grasp datasets
labelled in simulation (ACRONYM's).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from graspctl.core.option_checks import positive
from graspctl.grippers.closing import ClosingModel
from graspctl.grippers.spec import CollisionPrimitive

GRIPPER = "gripper"
ANCHOR = "anchor"
TIMESTEP_S = 0.002  # fixed, so that the same inputs give the same verdicts
# position gains of the joints' drives (N/m, N m/rad); closing, their targets move at the closing speeds
# (m/s, rad/s) to the closed configuration, then past it by effort / gain, so that a finger stopped by
# what it holds presses with its full effort (`GripperSpec.closing_effort`)
SLIDE_GAIN = 2000.0
HINGE_GAIN = 5.0
SLIDE_SPEED_M_S = 0.1
HINGE_SPEED_RAD_S = 1.5
HOLD_ERROR_RAD = 0.02
HOLD_ERROR_M = 0.002
SETTLE_SPEED = 1e-3  # a closing is done when no closing joint moves faster than this (m/s or rad/s)
SURFACE_FRICTION = 0.1  # the table's and the tool's own coefficient (see the module's description)
# collision bits: the tool's geoms touch objects, the table and walls, never each other (a hand's links
# pressing on its own palm); objects touch everything
# (and their colours, for drawing)
TOOL_GEOM = 'contype="2" conaffinity="1" rgba="0.35 0.45 0.65 1"'
OBJECT_GEOM = 'contype="1" conaffinity="3" rgba="0.85 0.55 0.25 1"'
# MuJoCo's torsional and rolling friction (m): a pad's torsional friction is about (2/3) mu r N for a
# contact patch of radius r, 0.005 m for a 15 mm patch at mu 0.5
TORSIONAL_FRICTION_M = 0.005
ROLLING_FRICTION_M = 0.0001
RIM_POINTS = 16  # points on a cup's rim tested for its seal
FORCE_WINDOW_S = 0.05  # a cup lets go when its force, averaged over this long, exceeds its rating
VACUUM_S = 0.1  # a sealed cup's vacuum builds this long before it carries a load
START_DEPTH_M = 0.001  # the shake test refuses a start whose object overlaps the gripper deeper than this
CLEARANCE_M = 0.02  # a carried object passes this far above every other one
SETTLE_S = 0.3  # the scene settles this long on its own before the approach, and after the transport
SETTLE_MAX_S = 3.0  # and at most this long, until its objects are at rest
REST_SPEED = 0.005  # m/s: an object slower than this is at rest

# why an execution failed (Execution.cause)
UNSTABLE = "target moved as the scene settled"
INSIDE = "inside the open gripper"  # the shake test's start: the pose overlaps the object
PUSHED = "pushed on approach"
MISSED = "missed on closing"
SEAL_LOST = "seal lost"
SLIPPED = {"lift": "slipped on lift", "hold": "slipped in hold", "transport": "slipped in transport"}
FORCE_EXCEEDED = "cup force exceeded"
COLLATERAL = "collateral"


@dataclass(frozen=True)
class SimObject:
    """A rigid object: its convex parts, each (V, 3) vertices in its own frame, its pose (4, 4) in the
    world frame (the table's top is z = 0), mass (shared among the parts by volume) and friction."""

    name: str
    parts: tuple[np.ndarray, ...]
    pose: np.ndarray
    mass_kg: float
    friction: float = 0.5

    def __post_init__(self) -> None:
        positive("mass_kg", self.mass_kg)
        positive("friction", self.friction)
        if not self.parts:
            raise ValueError(f"object {self.name} has no convex part")

    def part_masses(self) -> list[float]:
        """Each part's share of the mass, by its hull's volume."""
        volumes = np.array([_hull_volume(part) for part in self.parts])
        if volumes.sum() <= 0:
            volumes = np.ones(len(self.parts))
        return list(self.mass_kg * volumes / volumes.sum())


def _hull_volume(points: np.ndarray) -> float:
    try:
        return float(ConvexHull(points).volume)
    except Exception:  # a flat or degenerate part holds no volume
        return 0.0


@dataclass(frozen=True)
class StaticBox:
    """A fixed box (a bin wall): its pose (4, 4) in the world frame and full extents (m)."""

    pose: np.ndarray
    size: tuple[float, ...]


@dataclass(frozen=True)
class Cup:
    """A suction cup (or a magnet's face) on a `SuctionTool`: its face centre (3,) in the tool frame, its
    radius and the largest force it holds (N)."""

    centre: tuple[float, ...]
    radius_m: float
    force_n: float

    def __post_init__(self) -> None:
        positive("radius_m", self.radius_m)
        positive("force_n", self.force_n)


@dataclass(frozen=True)
class SuctionTool:
    """A suction (or magnetic) tool: cups on its face, which faces the tool frame's +z, and collision
    boxes behind it. `holds`, when given, names the only objects its cups hold (a magnet's: the metallic
    ones)."""

    cups: tuple[Cup, ...]
    shapes: tuple[CollisionPrimitive, ...] = ()
    seal_gap_m: float = 0.002  # a rim whose points on the surface lie within this band seals
    holds: frozenset[str] | None = None


Tool = ClosingModel | SuctionTool


@dataclass(frozen=True)
class ExecutionOptions:
    approach_m: float = 0.2  # start this far back along the approach
    speed_m_s: float = 0.1  # approach and lift speed
    close_s: float = 1.5  # longest the fingers close for
    lift_m: float = 0.15
    hold_s: float = 1.0
    transport_accel_m_s2: float = 2.0  # the sideways carry's acceleration, up to speed and back to rest
    transport_s: float = 0.5  # how long the carry takes (half accelerating, half braking)
    slip_m: float = 0.01  # the target moving more than this relative to the gripper is lost
    collateral_m: float = 0.02  # another object moving more than this fails the grasp
    press_m: float = 0.01  # how far past the planned contact a cup may move in until it touches
    finger_friction: float = SURFACE_FRICTION  # the pads' coefficient (see the module's description)

    def __post_init__(self) -> None:
        for name in (
            "approach_m",
            "speed_m_s",
            "close_s",
            "lift_m",
            "hold_s",
            "transport_accel_m_s2",
            "transport_s",
            "slip_m",
            "collateral_m",
            "press_m",
            "finger_friction",
        ):
            positive(name, getattr(self, name))


@dataclass
class Execution:
    """How an executed grasp ended: whether it succeeded, the phase and cause of its failure (None when
    it held), how far the target's centre of mass moved relative to the gripper from the end of the lift
    (m; on the approach, how far the tool pushed it; on the lift, how far short of the tool's rise it
    ended), and the other objects that moved more than `collateral_m`."""

    held: bool
    phase: str | None
    cause: str | None
    slip_m: float
    target_lift_m: float  # how far the target's centre of mass rose over the whole execution
    moved: list[str] = field(default_factory=list)
    timeline: list[tuple[str, float]] = field(default_factory=list)  # (phase, simulated seconds at its end)


def _wxyz(rotation: np.ndarray) -> np.ndarray:
    """(4,) the rotation (3, 3) as MuJoCo's quaternion, w first."""
    return np.roll(Rotation.from_matrix(rotation).as_quat(), 1)


def _quat(rotation: np.ndarray) -> str:
    return " ".join(f"{v:.12g}" for v in _wxyz(rotation))


def _friction(sliding: float) -> str:
    """A geom's MuJoCo friction: sliding coefficient, torsional and rolling friction."""
    return f"{sliding:.9g} {TORSIONAL_FRICTION_M} {ROLLING_FRICTION_M}"


def _vec(values: np.ndarray) -> str:
    return " ".join(f"{v:.9g}" for v in np.ravel(values))


def gripper_bodies_xml(model: ClosingModel) -> tuple[str, str, list[str]]:
    """The gripper as MJCF: (mesh assets, the body tree rooted at its base frame, the closing joints'
    names). Body k of the tree is pinocchio joint k; its geoms are the closing check's bodies on it."""
    pin_model = model.kinematics.model
    base = pin_model.frames[pin_model.getFrameId(model.spec.base_frame)]
    base_inverse = base.placement.inverse()
    assets: list[str] = []
    geoms_of: dict[int, list[str]] = {}
    for body in model.bodies:
        obj = model.geometry.geometryObjects[body.geometry]
        placement = obj.placement if obj.parentJoint else base_inverse * obj.placement
        where = f'pos="{_vec(placement.translation)}" quat="{_quat(placement.rotation)}"'
        if body.sphere_radius is not None:
            geom = f'<geom type="sphere" size="{body.sphere_radius:.9g}" {where} {TOOL_GEOM}/>'
        else:
            assets.append(f'<mesh name="{body.name}" vertex="{_vec(body.vertices)}"/>')
            geom = f'<geom type="mesh" mesh="{body.name}" {where} {TOOL_GEOM}/>'
        geoms_of.setdefault(obj.parentJoint, []).append(geom)
    closing = {int(j) for finger in model.fingers for j in finger.joints}
    names = model.kinematics.joint_names

    def subtree(joint: int) -> str:
        parts = geoms_of.get(joint, [])
        for child in range(1, pin_model.njoints):
            if pin_model.parents[child] != joint:
                continue
            placement = pin_model.jointPlacements[child]
            if joint == 0:
                placement = base_inverse * placement
            kind = pin_model.joints[child].shortname()
            axis = _joint_axis(pin_model.joints[child], kind)
            q_index = pin_model.joints[child].idx_q
            lower, upper = pin_model.lowerPositionLimit[q_index], pin_model.upperPositionLimit[q_index]
            slide = not model.revolute(q_index)
            joint_xml = (
                f'<joint name="{names[q_index]}" type="{"slide" if slide else "hinge"}" axis="{_vec(axis)}" '
                f'range="{lower:.9g} {upper:.9g}" limited="true" solreflimit="0.004 1" '
                f'damping="{0.5 if slide else 0.05}" '
                f'armature="{0.01 if slide else 0.001}"/>'
            )
            parts.append(
                f'<body name="j{child}" pos="{_vec(placement.translation)}" '
                f'quat="{_quat(placement.rotation)}">'
                f'<inertial pos="0 0 0" mass="0.02" diaginertia="1e-5 1e-5 1e-5"/>'
                f"{joint_xml}{subtree(child)}</body>"
            )
        return "".join(parts)

    return "".join(assets), subtree(0), [names[j] for j in sorted(closing)]


def mimic_joints(urdf: str | None, joints: list[str]) -> list[tuple[str, str, float, float]]:
    """The URDF's mimic couplings among `joints`: (joint, the joint it follows, multiplier, offset),
    e.g. the Panda's second finger, which follows the first (one motor drives both)."""
    if urdf is None:
        return []
    import xml.etree.ElementTree as ET

    couplings = []
    for joint in ET.parse(urdf).getroot().iter("joint"):
        mimic = joint.find("mimic")
        name, leader = joint.get("name"), None if mimic is None else mimic.get("joint")
        if mimic is not None and name in joints and leader in joints:
            multiplier = float(mimic.get("multiplier", "1"))
            couplings.append((str(name), str(leader), multiplier, float(mimic.get("offset", "0"))))
    return couplings


def _joint_axis(joint: object, kind: str) -> np.ndarray:
    """(3,) a 1-DoF joint's axis in its own frame."""
    for letter, axis in zip("XYZ", np.eye(3), strict=True):
        if kind.endswith(letter) and not kind.endswith("Unaligned"):
            return axis
    return np.asarray(joint.extract().axis, dtype=float)  # type: ignore[attr-defined]


def suction_bodies_xml(tool: SuctionTool) -> str:
    """The suction tool's geoms: its boxes (or spheres) and one thin disc per cup, its face at z = 0."""
    geoms = []
    for shape in tool.shapes:
        pose = np.asarray(shape.pose, dtype=float)
        where = f'pos="{_vec(pose[:3, 3])}" quat="{_quat(pose[:3, :3])}"'
        if shape.shape == "sphere":
            geoms.append(f'<geom type="sphere" size="{shape.size[0]:.9g}" {where} {TOOL_GEOM}/>')
        else:
            geoms.append(f'<geom type="box" size="{_vec(np.asarray(shape.size) / 2)}" {where} {TOOL_GEOM}/>')
    for k, cup in enumerate(tool.cups):
        centre = np.asarray(cup.centre, dtype=float) - [0.0, 0.0, 0.002]  # the disc's face on the cup's
        geoms.append(
            f'<geom name="cup{k}" type="cylinder" size="{cup.radius_m:.9g} 0.002" pos="{_vec(centre)}" '
            f"{TOOL_GEOM}/>"
        )
    return "".join(geoms)


def scene_xml(
    tool: Tool,
    objects: list[SimObject],
    options: ExecutionOptions,
    statics: tuple[StaticBox, ...] = (),
    table: bool = True,
) -> tuple[str, list[str]]:
    """The whole scene as MJCF (the tool, its anchor, the objects, the table unless told not to, and the
    fixed boxes) and    the closing joints."""
    actuators = ""
    welds = ""
    closing: list[str] = []
    if isinstance(tool, SuctionTool):
        assets, tree = "", suction_bodies_xml(tool)
        for k in range(len(tool.cups)):
            for obj in objects:  # one weld per cup and object, active once that cup seals on it
                welds += (
                    f'<weld name="cup{k}_{obj.name}" body1="{GRIPPER}" body2="{obj.name}" '
                    f'active="false" solref="0.004 1"/>'
                )
    else:
        assets, tree, closing = gripper_bodies_xml(tool)
        for joint, leader, multiplier, offset in mimic_joints(tool.spec.urdf, tool.kinematics.joint_names):
            welds += (
                f'<joint joint1="{joint}" joint2="{leader}" polycoef="{offset:.9g} {multiplier:.9g} 0 0 0"/>'
            )
        pin_model = tool.kinematics.model
        followers = {joint for joint, *_ in mimic_joints(tool.spec.urdf, tool.kinematics.joint_names)}
        for name in tool.kinematics.joint_names:
            if name in followers and name not in closing:
                continue  # moved by the joint it follows
            q_index = pin_model.joints[pin_model.getJointId(name)].idx_q
            slide = not tool.revolute(q_index)
            effort = float(pin_model.effortLimit[q_index])
            if name in closing:  # closing joints press with the description's effort
                effort = tool.spec.closing_effort or effort
            # the other joints (a hand's spreads, the HCG's tilts) hold their planned values, stiffly: at
            # full effort within HOLD_ERROR of them
            prefix = "a" if name in closing else "h"
            gain = SLIDE_GAIN if slide else HINGE_GAIN
            if prefix == "h":
                gain = max(gain, effort / (HOLD_ERROR_M if slide else HOLD_ERROR_RAD))
            actuators += (
                f'<position name="{prefix}_{name}" joint="{name}" kp="{gain:.9g}" '
                f'forcerange="{-effort:.9g} {effort:.9g}" forcelimited="true" ctrllimited="false"/>'
            )
    bodies = []
    for obj in objects:
        geoms = ""
        for k, (part, mass) in enumerate(zip(obj.parts, obj.part_masses(), strict=True)):
            assets += f'<mesh name="mesh_{obj.name}_{k}" vertex="{_vec(part)}"/>'
            geoms += (
                f'<geom type="mesh" mesh="mesh_{obj.name}_{k}" mass="{max(mass, 1e-6):.9g}" '
                f'friction="{_friction(obj.friction)}" condim="4" {OBJECT_GEOM}/>'
            )
        bodies.append(
            f'<body name="{obj.name}" pos="{_vec(obj.pose[:3, 3])}" quat="{_quat(obj.pose[:3, :3])}">'
            f"<freejoint/>{geoms}</body>"
        )
    walls = "".join(
        f'<geom type="box" size="{_vec(np.asarray(box.size) / 2)}" pos="{_vec(box.pose[:3, 3])}" '
        f'quat="{_quat(box.pose[:3, :3])}" friction="{_friction(SURFACE_FRICTION)}" rgba="0.55 0.5 0.45 1"/>'
        for box in statics
    )
    plane = (
        f'<geom name="table" type="plane" size="2 2 0.1" friction="{_friction(SURFACE_FRICTION)}" '
        f'rgba="0.8 0.8 0.78 1"/>'
    )
    xml = f"""<mujoco model="grasp">
  <compiler angle="radian"/>
  <option timestep="{TIMESTEP_S}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <default><geom friction="{_friction(options.finger_friction)}" condim="4" solref="0.004 1"/></default>
  <visual><headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/></visual>
  <asset>{assets}</asset>
  <worldbody>
    <light directional="true" pos="0 0 3" dir="0.3 0.3 -1" diffuse="0.6 0.6 0.6"/>
    {plane if table else ""}{walls}
    <body name="{ANCHOR}" mocap="true"/>
    <body name="{GRIPPER}"><freejoint/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="1e-3 1e-3 1e-3"/>{tree}</body>
    {"".join(bodies)}
  </worldbody>
  <equality><weld name="{ANCHOR}" body1="{ANCHOR}" body2="{GRIPPER}" solref="0.004 1"/>{welds}</equality>
  <actuator>{actuators}</actuator>
</mujoco>"""
    return xml, closing


def load_mujoco() -> Any:
    """The `mujoco` module, its offscreen rendering on EGL unless `MUJOCO_GL` names another backend
    (the backend is fixed when the module is first imported)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    return mujoco


class _Run:
    """One execution's MuJoCo model and data, and the moves every protocol shares."""

    def __init__(
        self,
        tool: Tool,
        objects: list[SimObject],
        options: ExecutionOptions,
        statics: tuple[StaticBox, ...] = (),
        table: bool = True,
    ) -> None:
        self.mujoco = load_mujoco()
        xml, self.closing = scene_xml(tool, objects, options, statics, table)
        self.sim = self.mujoco.MjModel.from_xml_string(xml)
        self.data = self.mujoco.MjData(self.sim)
        self.options = options
        self.anchor = self.sim.body(ANCHOR).mocapid[0]
        self.gripper = self.sim.body(GRIPPER).id
        self.objects = [o.name for o in objects]
        self.welds: list[tuple[int, int]] = []  # (equality id, the cup it belongs to), active ones
        self.released = False  # a cup's weld let go under too much force
        self.limits: list[float] = []  # (N) each cup's rated force
        self._recent: dict[int, list[float]] = {}  # each weld's latest forces

    def open_at(self, tool: ClosingModel, q: np.ndarray) -> None:
        """Set the gripper to configuration q, every drive holding it."""
        for name, value in zip(tool.kinematics.joint_names, q, strict=True):
            self.data.joint(name).qpos[0] = value
            for prefix in ("a", "h"):
                drive = self.mujoco.mj_name2id(
                    self.sim, self.mujoco.mjtObj.mjOBJ_ACTUATOR, f"{prefix}_{name}"
                )
                if drive >= 0:
                    self.data.ctrl[drive] = value

    def place(self, start: np.ndarray, rotation: np.ndarray) -> None:
        joint = self.sim.body(GRIPPER).jntadr[0]
        address = self.sim.jnt_qposadr[joint]
        quat = _wxyz(rotation)
        self.data.qpos[address : address + 3] = start
        self.data.qpos[address + 3 : address + 7] = quat
        self.data.mocap_pos[self.anchor], self.data.mocap_quat[self.anchor] = start, quat
        self.mujoco.mj_forward(self.sim, self.data)

    def step(self) -> None:
        self.mujoco.mj_step(self.sim, self.data)
        if self.welds:
            self._release_overloaded()

    def settle(self) -> None:
        """Step for at least `SETTLE_S` and until every object is at rest (at most `SETTLE_MAX_S`)."""
        self.wait(SETTLE_S)
        free = [self.sim.jnt_dofadr[self.sim.body(n).jntadr[0]] for n in self.objects]
        speeds = np.concatenate([np.arange(d, d + 3) for d in free]) if free else np.zeros(0, dtype=int)
        while (
            self.data.time < SETTLE_MAX_S
            and speeds.size
            and np.abs(self.data.qvel[speeds]).max() > REST_SPEED
        ):
            self.step()

    def wait(self, seconds: float) -> None:
        for _ in range(round(seconds / TIMESTEP_S)):
            self.step()

    def move(self, to: np.ndarray, stop_on_touch: list[int] | None = None) -> bool:
        """Move the anchor in a straight line to `to`, at the approach speed on average, starting and
        stopping smoothly (a cosine profile: no jolt a real arm would not make); with `stop_on_touch`
        (geom ids), stop as soon as one of them touches anything. Whether it stopped early."""
        origin = self.data.mocap_pos[self.anchor].copy()
        steps = max(1, int(np.ceil(np.linalg.norm(to - origin) / self.options.speed_m_s / TIMESTEP_S)))
        for k in range(1, steps + 1):
            share = (1.0 - np.cos(np.pi * k / steps)) / 2
            self.data.mocap_pos[self.anchor] = origin + (to - origin) * share
            self.step()
            if stop_on_touch and self.touching(stop_on_touch):
                return True
        return False

    def transport(self, carried: list[str]) -> None:
        """A sideways carry along world x: first up until the carried objects clear every other one
        (as an arm carries over the scene, not through it), then accelerate at the set rate, brake at
        it, and settle."""
        clear = self.height(carried, lowest=True) - max(
            (self.height([n], lowest=False) for n in self.objects if n not in carried), default=-np.inf
        )
        if clear < CLEARANCE_M:
            self.move(self.data.mocap_pos[self.anchor] + [0.0, 0.0, CLEARANCE_M - clear])
        half = self.options.transport_s / 2
        origin = self.data.mocap_pos[self.anchor].copy()
        accel = self.options.transport_accel_m_s2
        for k in range(1, round(self.options.transport_s / TIMESTEP_S) + 1):
            t = k * TIMESTEP_S
            if t <= half:
                travel = 0.5 * accel * t * t
            else:
                late = min(t, 2 * half) - half
                travel = 0.5 * accel * half * half + accel * half * late - 0.5 * accel * late * late
            self.data.mocap_pos[self.anchor] = origin + np.array([travel, 0.0, 0.0])
            self.step()
        self.wait(SETTLE_S)

    def deepest(self) -> float:
        """(m) the deepest penetration among the present contacts; 0 when none."""
        return max((-float(self.data.contact[k].dist) for k in range(self.data.ncon)), default=0.0)

    def height(self, names: list[str], lowest: bool) -> float:
        """The lowest (or highest) point of the named objects' geoms' bounding spheres (m)."""
        ids = {self.sim.body(n).id for n in names}
        geoms = [g for g in range(self.sim.ngeom) if self.sim.geom_bodyid[g] in ids]
        z = self.data.geom_xpos[geoms, 2]
        radii = self.sim.geom_rbound[geoms]
        return float((z - radii).min() if lowest else (z + radii).max())

    def touching(self, geoms: list[int], body: int | None = None) -> bool:
        """Whether any of `geoms` is in contact (with the body `body`'s geoms, when given)."""
        chosen = set(geoms)
        for k in range(self.data.ncon):
            contact = self.data.contact[k]
            pair = (int(contact.geom1), int(contact.geom2))
            for mine, other in (pair, pair[::-1]):
                if mine in chosen and (body is None or self.sim.geom_bodyid[other] == body):
                    return True
        return False

    def tool_geoms(self) -> list[int]:
        root = self.gripper
        return [g for g in range(self.sim.ngeom) if self._below(int(self.sim.geom_bodyid[g]), root)]

    def _below(self, body: int, root: int) -> bool:
        while body != 0:
            if body == root:
                return True
            body = int(self.sim.body_parentid[body])
        return False

    def weld(self, cup: int, obj: str) -> None:
        """Activate cup `cup`'s weld to `obj`, holding their present relative pose."""
        eq = self.sim.equality(f"cup{cup}_{obj}").id
        target = self.sim.body(obj).id
        r1 = self.data.xmat[self.gripper].reshape(3, 3)
        r2 = self.data.xmat[target].reshape(3, 3)
        relative = r1.T @ (self.data.xpos[target] - self.data.xpos[self.gripper])
        self.sim.eq_data[eq, 0:3] = 0.0  # anchor at body2's origin
        self.sim.eq_data[eq, 3:6] = relative
        self.sim.eq_data[eq, 6:10] = _wxyz(r1.T @ r2)
        self.sim.eq_data[eq, 10] = 1.0
        self.data.eq_active[eq] = 1
        self.welds.append((eq, cup))
        # the weld is the cup now: its disc stops colliding, so that the weld carries the load alone,
        # not also the press of the disc against the surface
        disc = self.sim.geom(f"cup{cup}").id
        self.sim.geom_contype[disc] = self.sim.geom_conaffinity[disc] = 0

    def _release_overloaded(self) -> None:
        """Let go of every weld whose cup carried more than its rated force on average over the last
        `FORCE_WINDOW_S` (once the limits are set): a cup peels off under a sustained pull, not under
        one step's spike of the stiff weld."""
        if not self.limits:
            return
        window = max(1, round(FORCE_WINDOW_S / TIMESTEP_S))
        for (eq, cup), force in zip(list(self.welds), self.weld_forces(), strict=True):
            recent = self._recent.setdefault(eq, [])
            recent.append(force)
            del recent[:-window]
            if len(recent) == window and np.mean(recent) > self.limits[cup]:
                self.data.eq_active[eq] = 0
                self.welds.remove((eq, cup))
                self.released = True

    def weld_forces(self) -> list[float]:
        """(N) the translational force each active weld carries."""
        forces = []
        kinds = self.data.efc_type[: self.data.nefc]
        ids = self.data.efc_id[: self.data.nefc]
        equality = self.mujoco.mjtConstraint.mjCNSTR_EQUALITY
        for eq, _ in self.welds:
            rows = np.flatnonzero((kinds == equality) & (ids == eq))[:3]
            forces.append(float(np.linalg.norm(self.data.efc_force[rows])))
        return forces

    def centre(self, name: str) -> np.ndarray:
        return self.data.xipos[self.sim.body(name).id].copy()

    def relative(self, name: str) -> np.ndarray:
        """(3,) the object's centre of mass in the gripper's frame."""
        rotation = self.data.xmat[self.gripper].reshape(3, 3)
        return (self.centre(name) - self.data.xpos[self.gripper]) @ rotation


def execute(
    tool: Tool,
    pose: np.ndarray,
    objects: list[SimObject],
    target: str | list[str],
    options: ExecutionOptions = ExecutionOptions(),
    approach_axis: tuple[float, ...] = (0.0, 0.0, 1.0),
    q_open: np.ndarray | None = None,
    statics: tuple[StaticBox, ...] = (),
    observer: Callable[[str, Any, Any], None] | None = None,
    q_closed: np.ndarray | None = None,
) -> Execution:
    """Execute a grasp at `pose` (4, 4, the tool's base frame in the world frame) on the objects, the
    tool coming in along `approach_axis` (its base frame's, by default z) and lifting along world z;
    whether `target` (or, for a grasp of two objects, every object named) ends in the tool (see the
    module's description). A URDF gripper closes from `q_open` (default its open configuration) to
    its description's closed joints, or to `q_closed` when given. `observer`, when given, is called
    with each phase's name and MuJoCo's model and data as the phase ends (to draw the execution)."""
    targets = [target] if isinstance(target, str) else list(target)
    run = _Run(tool, objects, options, statics)
    if isinstance(tool, ClosingModel):
        q0 = tool.q_open if q_open is None else np.asarray(q_open, dtype=float)
        run.open_at(tool, q0)
    approach = pose[:3, :3] @ (np.asarray(approach_axis, dtype=float) / np.linalg.norm(approach_axis))
    run.place(pose[:3, 3] - options.approach_m * approach, pose[:3, :3])
    labelled = {name: run.centre(name) for name in targets}
    run.settle()  # objects come to rest on the table and on each other
    resting = {name: run.centre(name) for name in run.objects}
    start_height = {name: float(resting[name][2]) for name in targets}
    timeline: list[tuple[str, float]] = []

    def mark(phase: str) -> None:
        timeline.append((phase, float(run.data.time)))
        if observer is not None:
            observer(phase, run.sim, run.data)

    mark("settle")

    def ended(phase: str | None, cause: str | None, slip: float) -> Execution:
        lift = min(float(run.centre(name)[2]) - start_height[name] for name in targets)
        moved = [
            name
            for name in run.objects
            if name not in targets and np.linalg.norm(run.centre(name) - resting[name]) > options.collateral_m
        ]
        if phase is None and moved:
            phase, cause = "transport", COLLATERAL
        return Execution(phase is None, phase, cause, slip, lift, moved, timeline)

    shifted = max(float(np.linalg.norm(resting[name] - labelled[name])) for name in targets)
    if shifted > options.slip_m:  # the labelled scene does not stand: no grasp is to blame
        return ended("settle", UNSTABLE, shifted)
    geoms = run.tool_geoms()
    if isinstance(tool, SuctionTool):
        cup_geoms = [run.sim.geom(f"cup{k}").id for k in range(len(tool.cups))]
        run.move(pose[:3, 3] + options.press_m * approach, stop_on_touch=cup_geoms)
    else:
        run.move(pose[:3, 3])
    mark("approach")
    pushed = max(float(np.linalg.norm(run.centre(name) - resting[name])) for name in targets)
    if pushed > options.slip_m:
        return ended("approach", PUSHED, pushed)
    if isinstance(tool, SuctionTool):
        sealed = _seal(run, tool, targets)
        if not sealed:
            mark("activate")
            return ended("activate", SEAL_LOST, 0.0)
        for cup, obj in sealed:
            run.weld(cup, obj)
        # the anchor stops where the cups touched, and the vacuum builds before it is loaded
        run.data.mocap_pos[run.anchor] = run.data.xpos[run.gripper]
        run.wait(VACUUM_S)
        run.limits = [cup.force_n for cup in tool.cups]
        mark("activate")
    else:
        _close(run, tool, q0, options, q_closed)
        mark("close")
        if not all(run.touching(geoms, run.sim.body(name).id) for name in targets):
            return ended("close", MISSED, 0.0)
    lifted = run.data.mocap_pos[run.anchor] + np.array([0.0, 0.0, options.lift_m])
    run.move(lifted)
    mark("lift")
    behind = options.lift_m - min(float(run.centre(name)[2]) - start_height[name] for name in targets)
    if behind > options.slip_m:  # the target did not rise with the tool
        return ended("lift", FORCE_EXCEEDED if run.released else SLIPPED["lift"], behind)
    held_at = {name: run.relative(name) for name in targets}

    def slip() -> float:
        return max(float(np.linalg.norm(run.relative(name) - held_at[name])) for name in targets)

    for phase, act in (
        ("hold", lambda: run.wait(options.hold_s)),
        ("transport", lambda: run.transport(targets)),
    ):
        act()
        mark(phase)
        moved = slip()
        if moved > options.slip_m:
            return ended(phase, FORCE_EXCEEDED if run.released else SLIPPED[phase], moved)
    return ended(None, None, slip())


def _close(
    run: _Run,
    tool: ClosingModel,
    q0: np.ndarray,
    options: ExecutionOptions,
    q_closed: np.ndarray | None = None,
) -> None:
    """Close the fingers as a gripper's controller does: each moving joint's target goes from its open
    value to its closed one (the description's closed joints, or the configuration `q_closed`, e.g. a
    jointed finger's pinch to a narrower opening) at the closing speed (`SLIDE_SPEED_M_S`,
    `HINGE_SPEED_RAD_S`), all arriving together; then each closing drive's target jumps past it by what
    the drive's full effort takes, so that a finger stopped by what it holds presses with that effort
    (the other joints hold where they arrived); along a pinch every joint's target goes on as far again
    the same way. Step until the fingers stop (at most `close_s` after the targets arrived)."""
    names = tool.kinematics.joint_names
    goal = np.asarray(q0, dtype=float).copy()
    if q_closed is None:
        for finger in tool.fingers:
            goal[finger.joints] = finger.closed
    else:
        goal = np.asarray(q_closed, dtype=float)
    drives, beyond = {}, {}
    for k, name in enumerate(names):
        for prefix in ("a", "h"):
            drive = run.mujoco.mj_name2id(run.sim, run.mujoco.mjtObj.mjOBJ_ACTUATOR, f"{prefix}_{name}")
            if drive >= 0 and abs(goal[k] - q0[k]) > 1e-9:
                drives[k] = drive
                # a closing drive's target ends past the goal by what its full effort takes; along a
                # pinch (`q_closed`), every joint's goes on as far again along the pinch's way
                full = run.sim.actuator_forcerange[drive][1] / run.sim.actuator_gainprm[drive][0]
                if q_closed is not None:
                    beyond[k] = goal[k] - q0[k]
                else:
                    beyond[k] = np.sign(goal[k] - q0[k]) * full if prefix == "a" else 0.0
    speed = np.array([HINGE_SPEED_RAD_S if tool.revolute(k) else SLIDE_SPEED_M_S for k in range(len(names))])
    ramp_s = max((abs(goal[k] - q0[k]) / speed[k] for k in drives), default=0.0)
    joint_speeds = [run.sim.jnt_dofadr[run.sim.joint(names[k]).id] for k in drives]
    for step in range(int((ramp_s + options.close_s) / TIMESTEP_S)):
        elapsed = (step + 1) * TIMESTEP_S
        arrived = elapsed >= ramp_s
        for k, drive in drives.items():
            share = 1.0 if arrived else elapsed / ramp_s
            run.data.ctrl[drive] = q0[k] + (goal[k] - q0[k]) * share + (beyond[k] if arrived else 0.0)
        run.step()
        if elapsed > ramp_s + 0.1 and (
            not joint_speeds or np.abs(run.data.qvel[joint_speeds]).max() < SETTLE_SPEED
        ):
            break


def _seal(run: _Run, tool: SuctionTool, targets: list[str]) -> list[tuple[int, str]]:
    """The cups that seal, each with the object it seals on: every rim point's ray along the approach
    meets that one object's surface, the hits within the tool's seal band (and the object one the tool
    holds). Each sealed cup holds what it sealed on, a target or not; none when no target is sealed."""
    rotation = run.data.xmat[run.gripper].reshape(3, 3)
    origin = run.data.xpos[run.gripper]
    direction = rotation[:, 2].copy()
    angles = np.linspace(0.0, 2 * np.pi, RIM_POINTS, endpoint=False)
    sealed = []
    for k, cup in enumerate(tool.cups):
        centre = np.asarray(cup.centre, dtype=float)
        rim = centre + cup.radius_m * np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
        hits: list[tuple[str, float]] = []
        for point in rim:
            start = origin + rotation @ (point - [0.0, 0.0, 0.02])  # 2 cm behind the face
            geom = np.zeros(1, dtype=np.int32)
            distance = run.mujoco.mj_ray(run.sim, run.data, start, direction, None, 1, run.gripper, geom)
            if distance < 0 or geom[0] < 0:
                break
            hits.append((run.sim.body(int(run.sim.geom_bodyid[geom[0]])).name, distance))
        if len(hits) < RIM_POINTS:
            continue
        bodies = {name for name, _ in hits}
        depths = np.array([d for _, d in hits])
        held = bodies.pop() if len(bodies) == 1 else ""
        holdable = held in run.objects and (tool.holds is None or held in tool.holds)
        if holdable and depths.max() - depths.min() <= tool.seal_gap_m:
            sealed.append((k, held))
    return sealed if any(obj in targets for _, obj in sealed) else []


@dataclass(frozen=True)
class ShakeOptions:
    """The shake test's motion: after the closing, a hold, then `cycles` shakes along the approach
    (`amplitude_m`) and as many turns about the closing direction (`angle_rad`), each at `hz`."""

    hold_s: float = 0.5
    # ACRONYM's held objects moved about 5 cm and turned about 0.024 rad while shaken
    # (`object_motion_during_shaking_*` of its successes): a shake of +-3 cm and +-0.03 rad
    amplitude_m: float = 0.03
    angle_rad: float = 0.03
    hz: float = 2.0
    cycles: int = 2

    def __post_init__(self) -> None:
        for name in ("hold_s", "amplitude_m", "angle_rad", "hz", "cycles"):
            positive(name, getattr(self, name))


def shake(
    model: ClosingModel,
    pose: np.ndarray,
    obj: SimObject,
    options: ShakeOptions = ShakeOptions(),
    execution: ExecutionOptions = ExecutionOptions(),
) -> Execution:
    """The shake test of grasp datasets labelled in simulation (ACRONYM's, as its paper describes it):
    the object alone, no table; the gripper at `pose` (4, 4, its base frame) in the open configuration;
    the fingers close with gravity off; then gravity on, a hold and the shakes. The object stays when a
    finger still touches it at the end ("missed on closing" when none touched it once closed; "slipped
    in hold" or "slipped in transport", the shakes, when it fell out). A start whose object overlaps the
    open gripper deeper than `START_DEPTH_M` (its convex parts fill its mesh's hollows) is refused as
    "inside the open gripper"."""
    run = _Run(model, [obj], execution, table=False)
    gravity = run.sim.opt.gravity.copy()
    run.sim.opt.gravity[:] = 0.0
    run.open_at(model, model.q_open)
    run.place(pose[:3, 3], pose[:3, :3])
    timeline: list[tuple[str, float]] = []
    if run.deepest() > START_DEPTH_M:  # the object's collision parts overlap the open gripper
        return Execution(False, "close", INSIDE, 0.0, 0.0, [], timeline)
    _close(run, model, model.q_open, execution)
    timeline.append(("close", float(run.data.time)))
    geoms = run.tool_geoms()
    body = run.sim.body(obj.name).id
    held_at = run.relative(obj.name)
    start = run.centre(obj.name)

    def ended(phase: str | None, cause: str | None) -> Execution:
        slip = float(np.linalg.norm(run.relative(obj.name) - held_at))
        rise = float(run.centre(obj.name)[2] - start[2])
        return Execution(phase is None, phase, cause, slip, rise, [], timeline)

    if not run.touching(geoms, body):
        return ended("close", MISSED)
    run.sim.opt.gravity[:] = gravity
    run.wait(options.hold_s)
    timeline.append(("hold", float(run.data.time)))
    if not run.touching(geoms, body):
        return ended("hold", SLIPPED["hold"])
    origin, rotation = pose[:3, 3].copy(), pose[:3, :3].copy()
    steps = round(options.cycles / options.hz / TIMESTEP_S)
    for k in range(1, 2 * steps + 1):
        phase = 2 * np.pi * options.hz * k * TIMESTEP_S
        if k <= steps:  # along the approach
            run.data.mocap_pos[run.anchor] = origin + options.amplitude_m * np.sin(phase) * rotation[:, 2]
        else:  # about the closing direction
            turn = Rotation.from_rotvec(options.angle_rad * np.sin(phase) * rotation[:, 1]).as_matrix()
            run.data.mocap_quat[run.anchor] = _wxyz(turn @ rotation)
        run.step()
    timeline.append(("transport", float(run.data.time)))
    if not run.touching(geoms, body):
        return ended("transport", SLIPPED["transport"])
    return ended(None, None)
