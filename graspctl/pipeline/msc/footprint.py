"""`msc-footprint`: the model-free multi-cup baseline of the multi-cup paper (its reference [5]). A
grasp-quality map from depth (here the analytic suction quality, where [5] infers one with a U-net),
convolved with the cup layout's footprint at sampled rotations and scales; a cup is activated when the
quality under its cell is high enough. Without segmentation nothing keeps a cup off a neighbour."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from graspctl.core.capture import Capture
from graspctl.core.detection import Detection
from graspctl.core.grasp import Grasp, GraspPlan
from graspctl.grippers.spec import GripperSpec
from graspctl.pipeline.msc.cups import CupLayout, multi_cup_grasp
from graspctl.pipeline.msc.single_cup import SingleCupOptions
from graspctl.pipeline.msc.suction_quality import QualityMap, suction_quality, workspace
from graspctl.pipeline.msc.surfaces import SurfaceView, view_at
from graspctl.pipeline.timing import StageClock

PLANNER_NAME = "msc-footprint"


@dataclass(frozen=True)
class FootprintOptions(SingleCupOptions):
    stride: int = 2
    angle_step_deg: float = 15.0
    scales: int = 3  # footprint sizes, for the depths at the quartiles of the image's depth range
    cup_quality: float = 0.3  # a cup whose cell's mean quality exceeds this is activated
    reach_m: float = 0.005  # and stays active when the placed hand's cup is this near its surface
    alike_deg: float = 20.0  # and that surface faces within this of the hand's best cup's


@dataclass(frozen=True)
class PlacedHand:
    """The footprint's hand at rest on its cups: its surface viewpoint and the cups that reach."""

    view: SurfaceView
    active: np.ndarray  # (count,) int, 1 for an active cup


class FootprintPlanner:
    def __init__(self, gripper: GripperSpec, options: FootprintOptions = FootprintOptions()) -> None:
        self.gripper, self.options = gripper, options
        self.layout = CupLayout.of(gripper)

    def plan(self, capture: Capture, detections: list[Detection] | None = None) -> GraspPlan:
        options, layout = self.options, self.layout
        clock = StageClock()
        region = workspace(capture, options)
        quality = suction_quality(
            capture.depth, capture.intrinsics, layout.radius, capture.T_world_camera, options, region
        )
        clock.lap("quality")
        best, best_theta, best_active = self.footprint_response(quality.quality, quality.points, capture)
        clock.lap("footprints")
        grasps = self.spread_hands(quality, capture, best, best_theta, best_active)
        clock.lap("selection")
        params = options.to_params() | {"detections": "none"}
        return GraspPlan.ranked(capture, PLANNER_NAME, self.gripper.name, grasps, params, clock.laps)

    def spread_hands(
        self,
        quality: QualityMap,
        capture: Capture,
        best: np.ndarray,
        best_theta: np.ndarray,
        best_active: np.ndarray,
    ) -> list[Grasp]:
        """Up to `max_grasps` hands, best footprint score first (`best` (h, w), with the rotation
        `best_theta` (h, w) and activation pattern `best_active` (h, w, count) that gave it): each at a
        cell whose hand can be placed (`hand_on_cups`), `separation_m` from those taken where it is
        placed (the footprint's centre may lie over a gap between its cups, with no depth). A cell
        within the separation of a hand taken, in the image at that hand's depth, is not tried."""
        options, layout = self.options, self.layout
        depth = quality.points[..., 2]
        known = np.isfinite(depth)
        pixels_per_m = capture.intrinsics.fx / depth[known].mean() if known.any() else 0.0
        grasps: list[Grasp] = []
        centres: list[np.ndarray] = []
        taken = np.zeros((0, 3))  # row, column and separation in cells of each hand taken
        for flat in np.argsort(best, axis=None)[::-1][: max(options.max_grasps, 1) * 400]:
            row, col = divmod(int(flat), best.shape[1])
            if best[row, col] <= 0 or len(grasps) == options.max_grasps:
                break
            if (np.hypot(taken[:, 0] - row, taken[:, 1] - col) < taken[:, 2]).any():
                continue
            theta = float(best_theta[row, col])
            placed = self.hand_on_cups(quality, capture, row, col, theta, best_active[row, col], pixels_per_m)
            if placed is None or self._near(placed.view.centre, centres):
                continue
            centre = placed.view.centre
            centres.append(centre)
            reach = options.separation_m * capture.intrinsics.fx / centre[2] / quality.stride
            taken = np.vstack([taken, [row, col, reach]])
            score = float(best[row, col])
            grasps.append(
                multi_cup_grasp(
                    placed.view, layout, np.zeros(2), theta, placed.active, "", score, {"footprint": score}
                )
            )
        return grasps

    def _near(self, point: np.ndarray, centres: list[np.ndarray]) -> bool:
        """Whether `point` (3,) is within `separation_m` of a hand already taken (False when NaN)."""
        if not centres:
            return False
        return bool(np.min(np.linalg.norm(np.asarray(centres) - point, axis=1)) < self.options.separation_m)

    def hand_on_cups(
        self,
        quality: QualityMap,
        capture: Capture,
        row: int,
        col: int,
        theta: float,
        active: np.ndarray,
        pixels_per_m: float,
    ) -> PlacedHand | None:
        """The hand on its active cups (the footprint's centre cell may lie over a gap): the surface
        viewpoint centred on the hand, and of the active cups (count,) those whose surface the placed
        hand reaches (facing within `alike_deg` of the best cup's surface, within `reach_m` of the hand's
        plane: a cup over another face, or a lower one, cannot seal); None without depth under the
        active cups or when the hand, stopped by a higher cup, reaches none."""
        offsets = (
            self.layout.cup_offsets(np.zeros((1, 2)), np.array([theta]))[0] * pixels_per_m / quality.stride
        )
        chosen = np.flatnonzero(active)
        cells = np.round(offsets[chosen] + [col, row]).astype(int)
        h, w = quality.quality.shape
        on_image = (cells[:, 0] >= 0) & (cells[:, 0] < w) & (cells[:, 1] >= 0) & (cells[:, 1] < h)
        chosen, cells = chosen[on_image], cells[on_image]
        points = quality.points[cells[:, 1], cells[:, 0]]
        normals = quality.normals[cells[:, 1], cells[:, 0]]
        usable = np.isfinite(points).all(axis=1) & np.isfinite(normals).all(axis=1)
        if not usable.any():
            return None
        # the hand lies on the surface of its best cup, with the cups whose surface faces the same way
        values = quality.quality[cells[:, 1], cells[:, 0]]
        best = int(np.argmax(np.where(usable, values, -np.inf)))
        alike = usable & (np.nan_to_num(normals) @ normals[best] > np.cos(np.radians(self.options.alike_deg)))
        normal = normals[alike].mean(axis=0)
        normal /= np.linalg.norm(normal)
        # the rigid hand stops where its first cup touches: the plane through the highest active cup
        anchor = points[usable][np.argmax(points[usable] @ normal)]
        reached = np.zeros_like(active)
        reached[chosen[alike & ((anchor - np.nan_to_num(points)) @ normal <= self.options.reach_m)]] = 1
        if not reached.any():
            return None
        K = capture.intrinsics.K
        ray = np.linalg.solve(K, [col * quality.stride, row * quality.stride, 1.0])
        centre = ray * (normal @ anchor) / (normal @ ray)
        axis = np.linalg.solve(K, [(col + 1) * quality.stride, row * quality.stride, 1.0]) - ray
        return PlacedHand(view_at(centre, normal, axis, K), reached)

    def footprint_response(
        self, quality: np.ndarray, points: np.ndarray, capture: Capture
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per cell: the best footprint score over rotations and scales (the summed quality of its
        active cups), with the rotation and activation pattern that gave it. The footprint's
        convolution is written as one disk convolution per scale read at each cup's offset, which is
        the same sum."""
        options, layout = self.options, self.layout
        depth = points[..., 2]
        valid = np.isfinite(depth)
        if not valid.any():
            empty = np.zeros(quality.shape)
            return empty, empty, np.zeros((*quality.shape, layout.count), dtype=np.int64)
        levels = (
            np.quantile(depth[valid], np.linspace(0.25, 0.75, options.scales))
            if options.scales > 1
            else [float(np.median(depth[valid]))]
        )
        band = np.argmin(np.abs(np.nan_to_num(depth, nan=1e9)[..., None] - np.asarray(levels)), axis=-1)
        thetas = np.arange(0.0, layout.symmetry_period() - 1e-9, np.radians(options.angle_step_deg))
        best = np.zeros(quality.shape)
        best_theta = np.zeros(quality.shape)
        best_active = np.zeros((*quality.shape, layout.count), dtype=np.int64)
        for level_index, level in enumerate(levels):
            cells_per_m = capture.intrinsics.fx / level / options.stride
            radius = max(layout.radius * cells_per_m, 0.5)
            size = int(np.ceil(radius)) * 2 + 1
            yy, xx = np.mgrid[:size, :size] - size // 2
            disk = (xx**2 + yy**2 <= radius**2).astype(np.float32)
            cup_mean = cv2.filter2D(
                quality.astype(np.float32), -1, disk / disk.sum(), borderType=cv2.BORDER_CONSTANT
            )
            in_band = band == level_index
            for theta in thetas:
                offsets = layout.cup_offsets(np.zeros((1, 2)), np.array([theta]))[0] * cells_per_m
                cups = np.stack([_shifted(cup_mean, dx, dy) for dx, dy in offsets], axis=-1)
                active = (cups > options.cup_quality).astype(np.int64)
                score = (cups * active).sum(axis=-1)
                better = in_band & (score > best)
                best[better] = score[better]
                best_theta[better] = theta
                best_active[better] = active[better]
        return best, best_theta, best_active


def _shifted(values: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """values[r + dy, c + dx] at every cell (rounded offsets), zero beyond the border."""
    dx, dy = round(float(dx)), round(float(dy))
    out = np.zeros_like(values)
    h, w = values.shape
    if abs(dx) >= w or abs(dy) >= h:
        return out
    out[max(0, -dy) : h - max(0, dy), max(0, -dx) : w - max(0, dx)] = values[
        max(0, dy) : h - max(0, -dy), max(0, dx) : w - max(0, -dx)
    ]
    return out
