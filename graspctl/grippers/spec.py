"""What a planner needs to know about a gripper, as plain data (loaded from YAML by later stages)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from graspctl.core.option_checks import all_non_negative, non_negative, positive

GRIPPER_KINDS = ("hybrid", "parallel", "suction", "multi_cup", "hand")
_SIZES = (
    "max_opening_m",
    "finger_width_m",
    "affordance_depth_m",
    "cup_force_n",
    "magnet_force_n",
    "payload_kg",
    "tip_frame_inset_m",
)


@dataclass
class CollisionPrimitive:
    """A box (size = full extents) or sphere (size = [radius]) fixed in the gripper frame."""

    shape: str
    size: list[float]
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))


@dataclass
class GripperSpec:
    """A gripper described by numbers, so that any planner can take any gripper that fits its modality.

    Lengths in metres. `cup_layout` holds cup centres (N, 2) in the hand plane for multi-cup hands.
    `fingertip_size_m` is (length along the grasp axis, thickness along the closing direction).
    Kinematic grippers close their fingertip frames along the base frame's y axis and approach along
    its z axis.
    """

    name: str
    kind: str
    max_opening_m: float = 0.0
    finger_width_m: float = 0.0
    fingertip_size_m: tuple[float, float] = (0.0, 0.0)
    affordance_depth_m: float = 0.0
    cup_diameters_m: list[float] = field(default_factory=list)
    cup_layout: np.ndarray | None = None
    cup_force_n: float = 0.0
    magnet: bool = False
    magnet_force_n: float = 0.0  # the magnet's holding force on steel, for simulating a grasp
    payload_kg: float = 0.0
    hand_outline_m: tuple[float, float] | None = None
    urdf: str | None = None
    base_frame: str | None = None
    fingertip_frames: list[str] = field(default_factory=list)
    tip_frame_inset_m: float = 0.0  # from a fingertip frame to the finger's inner (contact) surface
    joints: list[str] | None = None  # the gripper's joints in a larger URDF; the others are locked
    # where each closing joint goes when the fingers close: a value, or "upper"/"lower" for its limit;
    # joints not named (an Allegro finger's spread) keep their open value
    closed_joints: dict[str, float | str] | None = None
    # the force (N, prismatic) or torque (N m, revolute) each closing joint's drive exerts on what it
    # holds, for simulating a grasp; None: the URDF's effort limit
    closing_effort: float | None = None
    collision: list[CollisionPrimitive] = field(default_factory=list)
    source: str | None = None  # the YAML file it came from

    def __post_init__(self) -> None:
        if self.kind not in GRIPPER_KINDS:
            raise ValueError(f"gripper kind {self.kind!r} is not one of {', '.join(GRIPPER_KINDS)}")
        all_non_negative(self, _SIZES)
        for name in ("fingertip_size_m", "hand_outline_m"):
            pair = getattr(self, name)
            if pair is not None and (not isinstance(pair, tuple | list) or len(pair) != 2):
                raise ValueError(f"{name} must be a pair of lengths, not {pair!r}")
            for value in pair or ():
                non_negative(name, value)
        if not isinstance(self.cup_diameters_m, list):
            raise ValueError(f"cup_diameters_m must be a list of diameters, not {self.cup_diameters_m!r}")
        for diameter in self.cup_diameters_m:
            positive("cup_diameters_m", diameter)
        if self.cup_layout is not None and not np.isfinite(self.cup_layout).all():
            raise ValueError("cup_layout must hold finite cup centres")
        for joint, value in (self.closed_joints or {}).items():
            if value not in ("upper", "lower") and (
                isinstance(value, bool) or not isinstance(value, int | float)
            ):
                raise ValueError(
                    f"closed_joints[{joint!r}] must be a joint value or upper/lower, not {value!r}"
                )
        if self.closing_effort is not None:
            positive("closing_effort", self.closing_effort)
        if not isinstance(self.magnet, bool):
            raise ValueError(f"magnet must be true or false, not {self.magnet!r}")

    def tool_radius_m(self) -> float:
        """How far the collision shapes reach from the approach axis (the gripper frame's z): the room a
        tool needs around its axis when it moves in sideways. The largest cup's radius without shapes."""
        reach = max(self.cup_diameters_m, default=0.0) / 2
        for shape in self.collision:
            if shape.shape == "sphere":
                centre = np.asarray(shape.pose, float)[:2, 3]
                reach = max(reach, float(np.hypot(*centre)) + shape.size[0])
                continue
            half = np.asarray(shape.size, float) / 2
            signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)
            corners = (signs * half) @ np.asarray(shape.pose, float)[:3, :3].T + np.asarray(shape.pose)[:3, 3]
            reach = max(reach, float(np.hypot(corners[:, 0], corners[:, 1]).max()))
        return reach

    @classmethod
    def from_dict(cls, data: dict) -> GripperSpec:
        """Build from a mapping, naming any field this version does not know."""
        known = {f.name for f in fields(cls)}
        if unknown := sorted(set(data) - known):
            raise ValueError(f"unknown gripper field(s): {', '.join(unknown)}")
        values = dict(data)
        if values.get("cup_layout") is not None:
            values["cup_layout"] = np.asarray(values["cup_layout"], dtype=float).reshape(-1, 2)
        for pair in ("fingertip_size_m", "hand_outline_m"):
            if values.get(pair) is not None:
                if not isinstance(values[pair], list | tuple):
                    raise ValueError(f"{pair} must be a pair of lengths, not {values[pair]!r}")
                values[pair] = tuple(values[pair])
        try:
            values["collision"] = [
                CollisionPrimitive(
                    str(c["shape"]),
                    [float(v) for v in c["size"]],
                    np.asarray(c.get("pose", np.eye(4)), float),
                )
                for c in values.get("collision", [])
            ]
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"collision must list {{shape, size, pose}} entries ({err})") from None
        return cls(**values)
