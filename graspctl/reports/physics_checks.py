"""Whether a planned grasp succeeds when executed in simulation (`grippers.simulation`) on the capture's
labelled objects (`physical_scene`): the measurement the papers' robot success rates are, beside the
geometric verdict of `grasp_checks`.

How each modality becomes a tool and a pose:

- hand grasps (spheres): the URDF gripper at the planned pose of its base frame, in the planned open
  configuration, coming in along the direction from its base to its fingers' workspace;
- two-finger grasps: the URDF gripper (Panda, HCG) with its base frame's axes on the grasp's (x the
  grasp axis, y the closing direction, z the approach) and its pads' middle on the grasp centre; opened
  `open_margin_m` wider on each side than the planned opening (the finger inverse kinematics), closed
  along its closing joints;
- suction, double suction and double-object suction: a cup of the gripper's diameter and rated force
  (`cup_force_n`) at each planned contact, a 2 x 2 x 10 cm link behind each (the fingertip that carries
  it), or the description's own collision shapes for a suction tool;
- magnetic: a 16 mm magnet face at the contact, holding metallic objects only, up to `magnet_force_n`;
- multi-cup: the active cups at their planned contacts on a plate of the hand's outline.

Each rank-0 grasp (with `every_grasp`, every grasp) is executed `trials` times: the first at its
planned pose, the others at the pose moved by seeded noise (`position_noise_m`, `rotation_noise_deg`;
the same for the same capture and grasp), as a real arm's errors move it. It succeeds when more than
half of the trials hold; `success_share` gives the share. Its failure phase and cause are those of its
first failed trial.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from graspctl.core.grasp import Grasp
from graspctl.core.option_checks import non_negative, positive
from graspctl.core.transforms import make_transform
from graspctl.grippers.closing import ClosingModel, closing_model
from graspctl.grippers.simulation import Cup, Execution, ExecutionOptions, SuctionTool, Tool, execute
from graspctl.grippers.spec import CollisionPrimitive, GripperSpec
from graspctl.pipeline.multimodal.finger_ik import FingerPlacement
from graspctl.reports.physical_scene import PhysicalScene

FINGER_LINK = (0.02, 0.02, 0.1)  # the link behind a fingertip cup (m)
MAGNET_RADIUS_M = 0.008
PLATE_THICKNESS_M = 0.02
CUP_LENGTH_M = 0.02  # how far a cup stands out in front of its tool (a multi-cup hand's plate)
SQUEEZE_M = 0.02  # a jointed finger's pinch closes towards an opening this much narrower than planned
PAD_FACE_M = 0.001  # a finger's vertices this close to its innermost extent make its pad
NO_TARGET = "no labelled target"
NOT_SIMULATED = "not simulated"


@dataclass(frozen=True)
class PhysicsOptions:
    trials: int = 1
    every_grasp: bool = False  # every grasp of a file, not only its rank-0 one
    position_noise_m: float = 0.002
    rotation_noise_deg: float = 2.0
    open_margin_m: float = 0.005  # a jaw opens this much wider on each side than the planned opening
    execution: ExecutionOptions = field(default_factory=ExecutionOptions)

    def __post_init__(self) -> None:
        positive("trials", self.trials)
        for name in ("position_noise_m", "rotation_noise_deg", "open_margin_m"):
            non_negative(name, getattr(self, name))


@dataclass
class Setup:
    """How a grasp is executed: the tool, its base frame's pose (4, 4) in the world frame, the
    approach direction in that frame, and (URDF grippers) the open and closed configurations."""

    tool: Tool
    pose: np.ndarray
    approach_axis: tuple[float, ...]
    q_open: np.ndarray | None = None
    q_closed: np.ndarray | None = None  # where a jointed finger's pinch closes to (else its description)


@dataclass
class PhysicsVerdict:
    success: bool
    success_share: float  # of the trials
    trials: int
    phase: str | None  # of the first failed trial
    cause: str | None
    slip_m: float  # the first trial's
    moved: list[str] = field(default_factory=list)  # other objects the first failed trial moved

    def fields(self) -> dict:
        """The verdict as the columns of the report's tables."""
        return {
            "physics_valid": None if self.cause == NOT_SIMULATED else self.success,
            "physics_share": self.success_share,
            "physics_trials": self.trials,
            "physics_phase": self.phase,
            "physics_cause": self.cause,
            "physics_slip_m": self.slip_m,
            "physics_moved": "+".join(self.moved) or None,
        }


def simulate_grasp(
    grasp: Grasp,
    gripper: GripperSpec,
    scene: PhysicalScene,
    targets: list[str],
    options: PhysicsOptions = PhysicsOptions(),
    seed_text: str = "",
) -> PhysicsVerdict:
    """Execute the grasp (in the capture's camera frame) on the scene; `targets` are the labelled
    objects it must hold. `seed_text` (the capture and rank) seeds the trials' noise."""
    if not targets:
        return PhysicsVerdict(False, 0.0, 0, "approach", NO_TARGET, 0.0)
    setup = grasp_setup(grasp, gripper, scene)
    if setup is None:
        return PhysicsVerdict(False, 0.0, 0, None, NOT_SIMULATED, 0.0)
    seed = int.from_bytes(hashlib.sha256(seed_text.encode()).digest()[:8], "little")
    rng = np.random.default_rng(seed)
    ends: list[Execution] = []
    for trial in range(options.trials):
        pose = setup.pose if trial == 0 else _moved(setup.pose, rng, options)
        ends.append(execute_setup(setup, scene, targets, options, pose))
    held = [end.held for end in ends]
    failed = next((end for end in ends if not end.held), None)
    return PhysicsVerdict(
        sum(held) * 2 > len(held),
        float(np.mean(held)),
        len(ends),
        failed.phase if failed else None,
        failed.cause if failed else None,
        ends[0].slip_m,
        failed.moved if failed else [],
    )


def execute_setup(
    setup: Setup,
    scene: PhysicalScene,
    targets: list[str],
    options: PhysicsOptions,
    pose: np.ndarray | None = None,
    observer: Callable[[str, Any, Any], None] | None = None,
) -> Execution:
    """One execution of the setup on the scene (at `pose`, by default the setup's own)."""
    return execute(
        setup.tool,
        setup.pose if pose is None else pose,
        scene.objects,
        targets,
        options.execution,
        setup.approach_axis,
        setup.q_open,
        tuple(scene.statics),
        observer=observer,
        q_closed=setup.q_closed,
    )


def _moved(pose: np.ndarray, rng: np.random.Generator, options: PhysicsOptions) -> np.ndarray:
    """The pose moved by a random translation and rotation of the set sizes (normal, per axis)."""
    turn = Rotation.from_rotvec(np.radians(options.rotation_noise_deg) * rng.standard_normal(3))
    moved = pose.copy()
    moved[:3, :3] = turn.as_matrix() @ pose[:3, :3]
    moved[:3, 3] = pose[:3, 3] + options.position_noise_m * rng.standard_normal(3)
    return moved


def grasp_setup(grasp: Grasp, gripper: GripperSpec, scene: PhysicalScene) -> Setup | None:
    """The tool and pose that execute the grasp (see the module's description); None when this
    gripper and modality have no simulated tool (a two-finger grasp of a gripper without a URDF)."""
    world = scene.world
    if grasp.modality == "hand":
        from graspctl.pipeline.spheres.hand_model import hand_model_for

        model = closing_model(gripper)
        centroid = hand_model_for(gripper).workspace_centroid
        return Setup(
            model,
            world @ make_transform(grasp.rotation, grasp.position),
            tuple(float(v) for v in centroid),
            _configuration(model, grasp.joints),
        )
    if grasp.modality == "two_finger":
        if gripper.urdf is None or not gripper.closed_joints:
            return None
        model = closing_model(gripper)
        q = _pre_grasp(model, gripper, grasp.opening_m, PhysicsOptions().open_margin_m)
        depth = pad_depth(model, q)
        base = make_transform(grasp.rotation, grasp.position - depth * grasp.approach)
        return Setup(model, world @ base, (0.0, 0.0, 1.0), q, _pinch_closed(model, gripper, grasp.opening_m))
    frame = make_transform(grasp.rotation, grasp.position)
    local = _cup_centres(grasp)
    if grasp.modality == "magnetic":
        if not gripper.magnet or gripper.magnet_force_n <= 0:
            return None
        metallic = frozenset(n for n, m in scene.materials.items() if m == "metal")
        cups: tuple[Cup, ...] = (Cup(tuple(local[0]), MAGNET_RADIUS_M, gripper.magnet_force_n),)
        return Setup(SuctionTool(cups, _links(cups), holds=metallic), world @ frame, (0.0, 0.0, 1.0))
    if not gripper.cup_diameters_m or gripper.cup_force_n <= 0:
        return None
    radius = max(gripper.cup_diameters_m) / 2
    cups = tuple(Cup(tuple(c), radius, gripper.cup_force_n) for c in local)
    if grasp.modality == "multi_cup":
        shapes: tuple[CollisionPrimitive, ...] = (_plate(gripper),)
    elif gripper.collision:  # the tool's shapes stand behind its cup, which stands out in front
        shapes = tuple(_behind(shape, CUP_LENGTH_M) for shape in gripper.collision)
    else:
        shapes = _links(cups)
    return Setup(SuctionTool(cups, shapes), world @ frame, (0.0, 0.0, 1.0))


def _cup_centres(grasp: Grasp) -> np.ndarray:
    """(k, 3) the grasp's cup (or magnet) contacts in its own frame; its position when it lists none."""
    contacts = np.asarray(grasp.contacts, dtype=float).reshape(-1, 3)
    if grasp.modality in ("suction", "magnetic") or not len(contacts):
        contacts = np.asarray(grasp.position, dtype=float)[None]
    local = (contacts - grasp.position) @ grasp.rotation
    local[:, 2] = 0.0  # the cups share the tool's face
    return local


def _links(cups: tuple[Cup, ...]) -> tuple[CollisionPrimitive, ...]:
    """A fingertip link behind each cup."""
    shapes = []
    for cup in cups:
        pose = np.eye(4)
        pose[:3, 3] = np.asarray(cup.centre) - [0.0, 0.0, FINGER_LINK[2] / 2 + 0.004]
        shapes.append(CollisionPrimitive("box", list(FINGER_LINK), pose))
    return tuple(shapes)


def _behind(shape: CollisionPrimitive, distance_m: float) -> CollisionPrimitive:
    pose = np.asarray(shape.pose, dtype=float).copy()
    pose[2, 3] -= distance_m
    return CollisionPrimitive(shape.shape, shape.size, pose)


def _plate(gripper: GripperSpec) -> CollisionPrimitive:
    """The multi-cup hand's plate, its cups standing out `CUP_LENGTH_M` in front of it."""
    width, height = gripper.hand_outline_m or (0.08, 0.08)
    pose = np.eye(4)
    pose[2, 3] = -CUP_LENGTH_M - PLATE_THICKNESS_M / 2
    return CollisionPrimitive("box", [width, height, PLATE_THICKNESS_M], pose)


def _configuration(model: ClosingModel, joints: dict[str, float] | None) -> np.ndarray | None:
    """The named joint values as a configuration (the open one for joints not named); None for none."""
    if not joints:
        return None
    q = model.q_open.copy()
    for k, name in enumerate(model.kinematics.joint_names):
        if name in joints:
            q[k] = joints[name]
    return q


_PLACEMENTS: dict[str, FingerPlacement] = {}


def _pinch(gripper: GripperSpec, opening_m: float) -> dict[str, float] | None:
    """The finger inverse kinematics' joint values for a pinch to `opening_m` (solvers kept per gripper)."""
    key = str(gripper)
    if key not in _PLACEMENTS:
        _PLACEMENTS[key] = FingerPlacement(gripper)
    return _PLACEMENTS[key].pinch(opening_m)


def _pre_grasp(
    model: ClosingModel, gripper: GripperSpec, opening_m: float | None, margin_m: float
) -> np.ndarray:
    """The configuration whose pads stand `margin_m` wider apart on each side than the planned opening
    (the finger inverse kinematics); the open configuration when it is unreachable or none is planned."""
    if opening_m is None:
        return model.q_open
    configuration = _configuration(model, _pinch(gripper, opening_m + 2 * margin_m))
    return model.q_open if configuration is None else configuration


def _pinch_closed(model: ClosingModel, gripper: GripperSpec, opening_m: float | None) -> np.ndarray | None:
    """For fingers with joints the description does not close (the HCG's tilts and middle joints): the
    pinch `SQUEEZE_M` narrower than planned, so that the fingertips close straight in, as the planner's
    inverse kinematics put them; None for jaws and hands, which close along their closed joints."""
    closing = {int(j) for finger in model.fingers for j in finger.joints}
    if opening_m is None or len(closing) == len(model.kinematics.joint_names):
        return None
    return _configuration(model, _pinch(gripper, max(opening_m - SQUEEZE_M, 0.002)))


def pad_depth(model: ClosingModel, q: np.ndarray) -> float:
    """How far along the approach (the base frame's z) the middle of the fingers' pads lies at
    configuration q: for each finger, the vertices of its bodies within `PAD_FACE_M` of its innermost
    extent along the closing direction (y) make its pad; the mean of the pads' middles."""
    placements = model.placements(q)
    middles = []
    for finger in range(len(model.fingers)):
        points = [
            body.vertices @ pose[:3, :3].T + pose[:3, 3]
            for body, pose in zip(model.bodies, placements, strict=True)
            if body.finger == finger
        ]
        if not points:
            continue
        stacked = np.concatenate(points)
        inner = np.abs(stacked[:, 1])
        pad = stacked[inner <= inner.min() + PAD_FACE_M]
        middles.append((pad[:, 2].min() + pad[:, 2].max()) / 2)
    return float(np.mean(middles))
