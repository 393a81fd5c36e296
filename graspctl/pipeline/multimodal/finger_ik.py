"""Kinematic feasibility for grippers with jointed fingers (section III-C): inverse kinematics puts
the fingertips at the grasp's contacts, and the joint values travel with the grasp.

The gripper base frame closes along y and approaches along z (see GripperSpec); the arm may slide the
hand along the approach, so only the fingertips' relative heights are imposed. Solutions are cached
by millimetre, so a scene's many candidates with equal openings cost one solve.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from graspctl.grippers.spec import GripperSpec

if TYPE_CHECKING:
    from graspctl.grippers.kinematics import GripperKinematics


class FingerPlacement:
    def __init__(self, spec: GripperSpec) -> None:
        self.spec = spec
        self.kinematics = None
        if spec.urdf is not None and len(spec.fingertip_frames) >= 2:
            from graspctl.grippers.kinematics import GripperKinematics

            self.kinematics = GripperKinematics(spec)
        self._cache: dict[tuple, dict[str, float] | None] = {}

    @property
    def has_fingers(self) -> bool:
        return self.kinematics is not None

    def neutral_joints(self) -> dict[str, float] | None:
        if self.kinematics is None:
            return None
        return dict(zip(self.kinematics.joint_names, map(float, self.kinematics.neutral), strict=True))

    def pinch(self, opening_m: float) -> dict[str, float] | None:
        """Joint values closing the fingers' inner surfaces to `opening_m` apart; None if unreachable."""
        separation = opening_m + 2 * self.spec.tip_frame_inset_m
        return self._solve((separation, 0.0))

    def cups(self, separation_m: float, height_difference_m: float) -> dict[str, float] | None:
        """Joint values putting both fingertip cups `separation_m` apart along the closing direction, the
        first (+y) cup `height_difference_m` further along the approach than the second."""
        return self._solve((separation_m, height_difference_m))

    def _solve(self, key: tuple[float, float]) -> dict[str, float] | None:
        if self.kinematics is None:
            return None
        rounded = (round(key[0], 3), round(key[1], 3))
        if rounded not in self._cache:
            self._cache[rounded] = self._inverse(self.kinematics, *rounded)
        return self._cache[rounded]

    def _inverse(
        self, kinematics: GripperKinematics, separation: float, height_difference: float
    ) -> dict[str, float] | None:
        first, second = self.spec.fingertip_frames[:2]
        neutral = kinematics.forward(kinematics.neutral)
        z = float(np.mean([neutral[first][2, 3], neutral[second][2, 3]]))
        targets = {
            first: np.array([0.0, separation / 2, z + height_difference / 2]),
            second: np.array([0.0, -separation / 2, z - height_difference / 2]),
        }
        result = kinematics.inverse(targets, free_approach=True)
        if not result.feasible:
            return None
        return dict(zip(kinematics.joint_names, map(float, result.q), strict=True))
