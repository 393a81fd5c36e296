"""Grasps and the per-capture planning result (the `graspctl.grasps/1` contract of DESIGN.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from graspctl.core.capture import Capture

MODALITIES = (
    "two_finger",
    "suction",
    "double_suction",
    "double_object_suction",
    "magnetic",
    "multi_cup",
    "hand",
)
STATUSES = ("ok", "no_feasible_grasp")


@dataclass
class Grasp:
    """One grasp in the capture's frame.

    `rotation` has columns [axis, binormal, approach]: approach points from the gripper into the object,
    binormal is the finger closing direction, det = +1. `position` is the grasp centre (see DESIGN.md).
    """

    object_id: str
    modality: str
    position: np.ndarray
    rotation: np.ndarray
    score: float
    object_class: str = ""
    pose_frame: str = "grasp_centre"
    opening_m: float | None = None
    contacts: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    cup_pattern: list[int] | None = None
    joints: dict[str, float] | None = None
    closed_joints: dict[str, float] | None = None  # where the fingers stopped when closed on the object
    contact_fingers: list[str] | None = None  # with closed_joints: the finger that made each contact
    scores: dict[str, float] = field(default_factory=dict)
    rank: int = 0

    @property
    def approach(self) -> np.ndarray:
        return self.rotation[:, 2]

    @property
    def binormal(self) -> np.ndarray:
        return self.rotation[:, 1]


@dataclass
class GraspPlan:
    """Everything a planner produced for one capture, grasps sorted best first."""

    capture: str
    planner: str
    gripper: str
    grasps: list[Grasp]
    status: str = "ok"
    planner_params: dict = field(default_factory=dict)
    source_path: str | None = None
    source_index: int = 0
    stamp_ns: int | None = None
    frame_id: str = "camera"
    T_world_camera: np.ndarray | None = None
    timing_s: dict[str, float] = field(default_factory=dict)
    objects: list[dict] = field(default_factory=list)
    request: dict | None = None  # what produced the plan (`io.request`), recorded for --resume

    @property
    def best(self) -> Grasp | None:
        return self.grasps[0] if self.grasps else None

    @classmethod
    def ranked(
        cls,
        capture: Capture,
        planner: str,
        gripper: str,
        grasps: list[Grasp],
        params: dict,
        timing: dict,
        limit: int = 0,
    ) -> GraspPlan:
        """A capture's plan with its grasps sorted best first by score, ranked, and cut to `limit`
        (0: all)."""
        grasps = sorted(grasps, key=lambda g: -g.score)
        return cls.ordered(capture, planner, gripper, grasps[:limit] if limit else grasps, params, timing)

    @classmethod
    def ordered(
        cls,
        capture: Capture,
        planner: str,
        gripper: str,
        grasps: list[Grasp],
        params: dict,
        timing: dict,
        objects: list[dict] | None = None,
    ) -> GraspPlan:
        """A capture's plan with its grasps ranked in the order given (the planner's own preference)."""
        for rank, grasp in enumerate(grasps):
            grasp.rank = rank
        return cls(
            capture=capture.id,
            planner=planner,
            gripper=gripper,
            grasps=grasps,
            status="ok" if grasps else "no_feasible_grasp",
            planner_params=params,
            source_path=capture.source_path,
            source_index=capture.source_index,
            stamp_ns=capture.stamp_ns,
            T_world_camera=capture.T_world_camera,
            timing_s=dict(timing),
            objects=list(objects or []),
        )
