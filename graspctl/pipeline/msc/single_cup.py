"""`msc-single`: the single-cup baseline in the role of Dex-Net in the multi-cup paper. Depth only: the
best pixels of the analytic suction quality map, one cup (the layout's first) on each."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from graspctl.core.capture import Capture
from graspctl.core.detection import Detection
from graspctl.core.grasp import Grasp, GraspPlan
from graspctl.grippers.spec import GripperSpec
from graspctl.pipeline.msc.cups import CupLayout, multi_cup_grasp
from graspctl.pipeline.msc.suction_quality import QualityOptions, suction_quality, workspace
from graspctl.pipeline.msc.surfaces import view_at
from graspctl.pipeline.timing import StageClock

PLANNER_NAME = "msc-single"


@dataclass(frozen=True)
class SingleCupOptions(QualityOptions):
    max_grasps: int = 20
    separation_m: float = 0.02  # grasps returned are at least this far apart

    def to_params(self) -> dict:
        return asdict(self)


class SingleCupPlanner:
    def __init__(self, gripper: GripperSpec, options: SingleCupOptions = SingleCupOptions()) -> None:
        self.gripper, self.options = gripper, options
        self.layout = CupLayout.of(gripper)

    def plan(self, capture: Capture, detections: list[Detection] | None = None) -> GraspPlan:
        clock = StageClock()
        quality = suction_quality(
            capture.depth,
            capture.intrinsics,
            self.layout.radius,
            capture.T_world_camera,
            self.options,
            workspace(capture, self.options),
        )
        clock.lap("quality")
        picks = spread_maxima(
            quality.quality, quality.points, self.options.max_grasps, self.options.separation_m
        )
        active = np.zeros(self.layout.count, dtype=np.int64)
        active[0] = 1
        grasps: list[Grasp] = []
        for row, col in picks:
            point, normal = quality.points[row, col], quality.normals[row, col]
            view = view_at(point, normal, np.array([1.0, 0.0, 0.0]), capture.intrinsics.K)
            score = float(quality.quality[row, col])
            grasp = multi_cup_grasp(
                view, self.layout, -self.layout.centres[0], 0.0, active, "", score, {"quality": score}
            )
            grasps.append(grasp)
        clock.lap("selection")
        params = self.options.to_params() | {"detections": "none"}
        return GraspPlan.ranked(capture, PLANNER_NAME, self.gripper.name, grasps, params, clock.laps)


def spread_maxima(
    score: np.ndarray, points: np.ndarray, count: int, separation_m: float
) -> list[tuple[int, int]]:
    """Up to `count` cells of highest positive score, each at least `separation_m` from those taken
    before it (points (h, w, 3) give the distances)."""
    order = np.argsort(score, axis=None)[::-1]
    taken: list[tuple[int, int]] = []
    chosen: list[np.ndarray] = []
    for flat in order[: max(count, 1) * 400]:
        row, col = divmod(int(flat), score.shape[1])
        if score[row, col] <= 0 or len(taken) == count:
            break
        point = points[row, col]
        if chosen and np.min(np.linalg.norm(np.asarray(chosen) - point, axis=1)) < separation_m:
            continue
        taken.append((row, col))
        chosen.append(point)
    return taken
