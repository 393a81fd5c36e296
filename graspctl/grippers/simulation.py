"""A URDF gripper and rigid objects in MuJoCo, for executing a grasp physically.

The gripper is built from the same collision bodies the closing check uses (`grippers.closing`: the
URDF's boxes, spheres and meshes below its base frame, each as its convex hull) on the URDF's own
kinematic tree: one MuJoCo body per joint, its placement and axis from pinocchio. Its base floats and is
held by a weld to a mocap body, which the execution moves; every closing joint is position-controlled,
its force or torque limited to the description's `closing_effort` (else the URDF's effort limit).
Objects are free bodies (a convex mesh each, with a mass and a friction coefficient), standing on a
table plane at z = 0 in the world frame. This is the simulation itself; `evaluate` does not call it yet.

`execute` runs the protocol: the gripper stands `approach_m` back along its approach at the open
configuration, moves in at `speed_m_s`, closes, lifts by `lift_m` and holds for `hold_s`. The target
is lost on the approach when the gripper pushed it more than `slip_m` before closing; the grasp holds
when the target's centre of mass moved less than `slip_m` relative to the gripper from the end
of the closing to the end of the hold.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from graspctl.core.option_checks import positive
from graspctl.grippers.closing import ClosingModel

GRIPPER = "gripper"
ANCHOR = "anchor"
TIMESTEP_S = 0.002  # fixed, so that the same inputs give the same verdicts
# position gains of the closing joints' drives (N/m, N m/rad); closing, each drive aims as far beyond
# the closed configuration as that is from the open one, so that a finger stopped by what it holds
# presses with its full effort (`GripperSpec.closing_effort`)
SLIDE_GAIN = 2000.0
HINGE_GAIN = 5.0
SETTLE_SPEED = 1e-3  # a closing is done when no closing joint moves faster than this (m/s or rad/s)


@dataclass(frozen=True)
class SimObject:
    """A rigid object: its convex mesh's vertices (V, 3) in its own frame, its pose (4, 4) in the world
    frame (the table's top is z = 0), mass and friction."""

    name: str
    vertices: np.ndarray
    pose: np.ndarray
    mass_kg: float
    friction: float = 0.5

    def __post_init__(self) -> None:
        positive("mass_kg", self.mass_kg)
        positive("friction", self.friction)


@dataclass(frozen=True)
class ExecutionOptions:
    approach_m: float = 0.2  # start this far back along the approach
    speed_m_s: float = 0.1  # approach and lift speed
    close_s: float = 1.5  # longest the fingers close for
    lift_m: float = 0.15
    hold_s: float = 1.0
    slip_m: float = 0.01  # the target moving more than this relative to the gripper is lost
    finger_friction: float = 1.0  # the pads' friction coefficient (MuJoCo combines pairs by their maximum)

    def __post_init__(self) -> None:
        for name in ("approach_m", "speed_m_s", "close_s", "lift_m", "hold_s", "slip_m", "finger_friction"):
            positive(name, getattr(self, name))


@dataclass
class Execution:
    """How an executed grasp ended: whether the target stayed in the gripper, the phase where it was
    lost ("approach", "lift" or "hold"; None when it held), and how far its centre of mass moved
    relative to the gripper (m; on the approach, how far the gripper pushed it)."""

    held: bool
    phase: str | None
    slip_m: float
    target_lift_m: float  # how far the target's centre of mass rose over the whole execution
    timeline: list[tuple[str, float]] = field(default_factory=list)  # (phase, simulated seconds at its end)


def _wxyz(rotation: np.ndarray) -> np.ndarray:
    """(4,) the rotation (3, 3) as MuJoCo's quaternion, w first."""
    return np.roll(Rotation.from_matrix(rotation).as_quat(), 1)


def _quat(rotation: np.ndarray) -> str:
    return " ".join(f"{v:.12g}" for v in _wxyz(rotation))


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
            geom = f'<geom type="sphere" size="{body.sphere_radius:.9g}" {where}/>'
        else:
            assets.append(f'<mesh name="{body.name}" vertex="{_vec(body.vertices)}"/>')
            geom = f'<geom type="mesh" mesh="{body.name}" {where}/>'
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
                f'range="{lower:.9g} {upper:.9g}" limited="true" damping="{0.5 if slide else 0.05}" '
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


def _joint_axis(joint: object, kind: str) -> np.ndarray:
    """(3,) a 1-DoF joint's axis in its own frame."""
    for letter, axis in zip("XYZ", np.eye(3), strict=True):
        if kind.endswith(letter) and not kind.endswith("Unaligned"):
            return axis
    return np.asarray(joint.extract().axis, dtype=float)  # type: ignore[attr-defined]


def scene_xml(
    model: ClosingModel, objects: list[SimObject], options: ExecutionOptions
) -> tuple[str, list[str]]:
    """The whole scene as MJCF (the gripper, its anchor, the objects, the table) and the closing joints."""
    assets, tree, closing = gripper_bodies_xml(model)
    pin_model = model.kinematics.model
    actuators = ""
    for name in closing:
        q_index = pin_model.joints[pin_model.getJointId(name)].idx_q
        slide = not model.revolute(q_index)
        effort = model.spec.closing_effort or float(pin_model.effortLimit[q_index])
        actuators += (
            f'<position name="a_{name}" joint="{name}" kp="{SLIDE_GAIN if slide else HINGE_GAIN}" '
            f'forcerange="{-effort:.9g} {effort:.9g}" forcelimited="true" ctrllimited="false"/>'
        )
    bodies = []
    for obj in objects:
        assets += f'<mesh name="mesh_{obj.name}" vertex="{_vec(obj.vertices)}"/>'
        bodies.append(
            f'<body name="{obj.name}" pos="{_vec(obj.pose[:3, 3])}" quat="{_quat(obj.pose[:3, :3])}">'
            f'<freejoint/><geom type="mesh" mesh="mesh_{obj.name}" mass="{obj.mass_kg:.9g}" '
            f'friction="{obj.friction:.9g} 0.005 0.0001" condim="4"/></body>'
        )
    xml = f"""<mujoco model="grasp">
  <compiler angle="radian"/>
  <option timestep="{TIMESTEP_S}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <default><geom friction="{options.finger_friction} 0.005 0.0001" condim="4" solref="0.004 1"/></default>
  <asset>{assets}</asset>
  <worldbody>
    <geom name="table" type="plane" size="2 2 0.1" friction="0.8 0.005 0.0001"/>
    <body name="{ANCHOR}" mocap="true"/>
    <body name="{GRIPPER}"><freejoint/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="1e-3 1e-3 1e-3"/>{tree}</body>
    {"".join(bodies)}
  </worldbody>
  <equality><weld body1="{ANCHOR}" body2="{GRIPPER}" solref="0.004 1"/></equality>
  <actuator>{actuators}</actuator>
</mujoco>"""
    return xml, closing


def execute(
    model: ClosingModel,
    pose: np.ndarray,
    objects: list[SimObject],
    target: str,
    options: ExecutionOptions = ExecutionOptions(),
    approach_axis: tuple[float, float, float] = (0.0, 0.0, 1.0),
    q_open: np.ndarray | None = None,
) -> Execution:
    """Execute a grasp at `pose` (4, 4, the gripper's base frame in the world frame) on the objects, the
    gripper coming in along `approach_axis` (its base frame's, by default z) and lifting along world z;
    whether `target` stays in the gripper (see the module's description)."""
    import mujoco

    xml, closing = scene_xml(model, objects, options)
    sim = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(sim)
    names = model.kinematics.joint_names
    q0 = model.q_open if q_open is None else np.asarray(q_open, dtype=float)
    for name, value in zip(names, q0, strict=True):
        data.joint(name).qpos[0] = value
    closed = dict.fromkeys(closing, 0.0)
    for finger in model.fingers:
        for joint, value in zip(finger.joints, finger.closed, strict=True):
            closed[names[joint]] = float(value)
    actuator = {name: sim.actuator(f"a_{name}").id for name in closing}
    for name in closing:
        data.ctrl[actuator[name]] = q0[names.index(name)]
    approach = pose[:3, :3] @ (np.asarray(approach_axis, dtype=float) / np.linalg.norm(approach_axis))
    start = pose[:3, 3] - options.approach_m * approach
    quat = _wxyz(pose[:3, :3])
    gripper_joint = sim.body(GRIPPER).jntadr[0]
    address = sim.jnt_qposadr[gripper_joint]
    data.qpos[address : address + 3] = start
    data.qpos[address + 3 : address + 7] = quat
    anchor = sim.body(ANCHOR).mocapid[0]
    data.mocap_pos[anchor], data.mocap_quat[anchor] = start, quat
    mujoco.mj_forward(sim, data)
    target_id = sim.body(target).id
    gripper_id = sim.body(GRIPPER).id
    start_height = float(data.xipos[target_id][2])
    timeline: list[tuple[str, float]] = []

    def move(to: np.ndarray) -> None:
        origin = data.mocap_pos[anchor].copy()
        steps = max(1, int(np.ceil(np.linalg.norm(to - origin) / options.speed_m_s / TIMESTEP_S)))
        for k in range(1, steps + 1):
            data.mocap_pos[anchor] = origin + (to - origin) * k / steps
            mujoco.mj_step(sim, data)

    def relative() -> np.ndarray:
        """(3,) the target's centre of mass in the gripper's frame."""
        rotation = data.xmat[gripper_id].reshape(3, 3)
        return (data.xipos[target_id] - data.xpos[gripper_id]) @ rotation

    resting = data.xipos[target_id].copy()
    move(pose[:3, 3])
    timeline.append(("approach", float(data.time)))
    pushed = float(np.linalg.norm(data.xipos[target_id] - resting))
    if pushed > options.slip_m:
        return Execution(False, "approach", pushed, float(data.xipos[target_id][2]) - start_height, timeline)
    for name in closing:
        opened = q0[names.index(name)]
        data.ctrl[actuator[name]] = 2 * closed[name] - opened  # beyond closed: full effort when stopped
    joint_speeds = [sim.jnt_dofadr[sim.joint(name).id] for name in closing]
    for step in range(int(options.close_s / TIMESTEP_S)):
        mujoco.mj_step(sim, data)
        if step > 50 and np.abs(data.qvel[joint_speeds]).max() < SETTLE_SPEED:
            break
    timeline.append(("close", float(data.time)))
    held_at = relative()
    phase: str | None = None
    slip = 0.0
    move(data.mocap_pos[anchor] + np.array([0.0, 0.0, options.lift_m]))
    timeline.append(("lift", float(data.time)))
    slip = float(np.linalg.norm(relative() - held_at))
    if slip > options.slip_m:
        phase = "lift"
    else:
        for _ in range(int(options.hold_s / TIMESTEP_S)):
            mujoco.mj_step(sim, data)
        timeline.append(("hold", float(data.time)))
        slip = float(np.linalg.norm(relative() - held_at))
        if slip > options.slip_m:
            phase = "hold"
    lift = float(data.xipos[target_id][2]) - start_height
    return Execution(phase is None, phase, slip, lift, timeline)
