"""Gripper kinematics through pinocchio: forward kinematics of named frames in the gripper's base frame,
damped-least-squares inverse kinematics for fingertip positions within joint limits, and the opening."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspctl.errors import InputError
from graspctl.grippers.registry import robot_data_root
from graspctl.grippers.spec import GripperSpec


@dataclass
class IkResult:
    q: np.ndarray
    feasible: bool
    error_m: float  # largest remaining fingertip distance to its target
    iterations: int
    approach_offset_m: float = 0.0  # how far the base moved along its z axis (with free_approach)


class GripperKinematics:
    def __init__(self, spec: GripperSpec) -> None:
        import pinocchio as pin

        if spec.urdf is None or spec.base_frame is None:
            raise InputError(Path(spec.source or spec.name), "gripper has no URDF kinematics")
        self.spec = spec
        self._pin = pin
        try:
            full = pin.buildModelFromUrdf(str(spec.urdf))
        except (RuntimeError, ValueError) as err:
            raise InputError(Path(spec.urdf), f"pinocchio cannot load the URDF ({err})") from None
        keep = set(spec.joints) if spec.joints is not None else None
        locked = [j for j in range(1, full.njoints) if keep is not None and full.names[j] not in keep]
        self.model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        self.data = self.model.createData()
        for frame in [spec.base_frame, *spec.fingertip_frames]:
            if not self.model.existFrame(frame):
                raise InputError(Path(spec.urdf), f"frame {frame!r} is not in the URDF")
        self._base = self.model.getFrameId(spec.base_frame)
        self._tips = [self.model.getFrameId(f) for f in spec.fingertip_frames]
        self.lower = np.asarray(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.asarray(self.model.upperPositionLimit, dtype=float)

    @property
    def joint_names(self) -> list[str]:
        return [self.model.names[j] for j in range(1, self.model.njoints)]

    @property
    def neutral(self) -> np.ndarray:
        return np.clip(np.zeros(self.model.nq), self.lower, self.upper)

    @property
    def open_configuration(self) -> np.ndarray:
        """The fingers open: a jaw gripper's joints at their upper limits, a hand's at neutral."""
        return self.upper.copy() if self.spec.kind == "parallel" else self.neutral

    def forward(self, q: np.ndarray, frames: list[str] | None = None) -> dict[str, np.ndarray]:
        """4x4 poses of `frames` (default: the fingertips) in the gripper's base frame."""
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        base_inv = self.data.oMf[self._base].inverse()
        names = frames if frames is not None else self.spec.fingertip_frames
        out = {}
        for name in names:
            if not self.model.existFrame(name):
                raise KeyError(name)
            out[name] = (base_inv * self.data.oMf[self.model.getFrameId(name)]).homogeneous
        return out

    def opening(self, q: np.ndarray) -> float:
        """Distance between the first two fingertip frames."""
        tips = self.forward(q)
        a, b = (tips[f][:3, 3] for f in self.spec.fingertip_frames[:2])
        return float(np.linalg.norm(a - b))

    def inverse(
        self,
        targets: dict[str, np.ndarray],
        q0: np.ndarray | None = None,
        tolerance_m: float = 5e-4,
        iterations: int = 200,
        damping: float = 1e-3,
        free_approach: bool = False,
    ) -> IkResult:
        """Joint values that put each named frame at its target position (base frame), within the limits.

        Damped least squares on the stacked position Jacobians, clamping to the limits after every
        step; `feasible` is false when the targets cannot be reached to `tolerance_m`. With
        `free_approach` the base may also slide along its own z axis (the arm moves the hand along the
        approach), so only the targets' relative heights are imposed.
        """
        pin = self._pin
        q = self.neutral if q0 is None else np.clip(np.asarray(q0, dtype=float), self.lower, self.upper)
        ids = [self.model.getFrameId(name) for name in targets]
        goals = [np.asarray(t, dtype=float) for t in targets.values()]
        offset = 0.0
        error = np.inf
        for step in range(1, iterations + 1):
            pin.computeJointJacobians(self.model, self.data, q)
            pin.updateFramePlacements(self.model, self.data)
            base = self.data.oMf[self._base]
            residuals, jacobians = [], []
            for frame, goal in zip(ids, goals, strict=True):
                placement = base.inverse() * self.data.oMf[frame]
                residuals.append(goal - placement.translation - [0.0, 0.0, offset])
                world = pin.getFrameJacobian(self.model, self.data, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
                base_frame = pin.getFrameJacobian(self.model, self.data, self._base, pin.LOCAL_WORLD_ALIGNED)[
                    :3
                ]
                jacobians.append(base.rotation.T @ (world - base_frame))
            residual = np.concatenate(residuals)
            error = float(max(np.linalg.norm(r) for r in residuals))
            if error < tolerance_m:
                return IkResult(q, True, error, step, offset)
            J = np.vstack(jacobians)
            if free_approach:
                J = np.hstack([J, np.tile([[0.0], [0.0], [1.0]], (len(goals), 1))])
            dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(len(residual)), residual)
            q = np.clip(q + dq[: len(q)], self.lower, self.upper)
            if free_approach:
                offset += float(dq[-1])
        return IkResult(q, False, error, iterations, offset)


def finger_frames(kinematics: GripperKinematics, tips: list[str]) -> list[set[str]]:
    """For each fingertip, the frames from it up to (not including) the frames every finger shares."""
    model = kinematics.model
    chains = []
    for tip in tips:
        frame, chain = model.getFrameId(tip), []
        while True:
            chain.append(model.frames[frame].name)
            parent = model.frames[frame].parentFrame
            if parent == frame:
                break
            frame = parent
        chains.append(chain)
    shared = set.intersection(*(set(c) for c in chains)) if len(chains) > 1 else set()
    return [set(c) - shared for c in chains]


def frames_below(model: Any, base: int) -> set[int]:
    """Frames at or below `base` in the kinematic tree (the hand, not the arm it is mounted on)."""
    keep = set()
    for frame in range(len(model.frames)):
        current, seen = frame, 0
        while seen < len(model.frames):
            if current == base:
                keep.add(frame)
                break
            parent = model.frames[current].parentFrame
            if parent == current:
                break
            current, seen = parent, seen + 1
    return keep


def package_dirs() -> list[str]:
    """Where `package://example-robot-data/...` mesh URIs resolve (for geometry loading)."""
    return [str(robot_data_root().parent)]
