"""`msc`: the geometric multi-cup planner. Planar surfaces per object (plane fits to depth inside the
instance masks), hand poses (u, v, theta) sampled on each surface, cups activated by their overlap with
the surface mask (eqs. 1-6, th = 0.9), and each pose scored for stability (active cups' force against the
object's weight, torque about its centre of mass) and safety (no active cup off the target, nothing under
the hand's outline higher than the surface). One grasp per surface, best first. It also labels the
training data of `msc-net`, as the paper's heuristic planner does."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from graspctl.core.capture import Capture
from graspctl.core.detection import Detection
from graspctl.core.grasp import Grasp, GraspPlan
from graspctl.errors import InputError
from graspctl.grippers.spec import GripperSpec
from graspctl.pipeline.msc.cups import (
    ACTIVATION_THRESHOLD,
    CupLayout,
    activation,
    disk_samples,
    multi_cup_grasp,
    on_mask_ratios,
)
from graspctl.pipeline.msc.scoring import hand_clear, stability
from graspctl.pipeline.msc.surfaces import (
    Surface,
    SurfaceOptions,
    object_surfaces,
    pixel_normals,
    strided_points,
    up_in_camera,
)
from graspctl.pipeline.timing import StageClock

PLANNER_NAME = "msc"


@dataclass(frozen=True)
class MscOptions(SurfaceOptions):
    """Choices of the geometric planner (the surface fitting ones are inherited).

    The object's mass is its cuboid's volume times `density_kg_m3` (RGB-D gives no mass); its centre of
    mass is the cuboid centre. Scores: stability x (1 - height_weight + height_weight x height) x the
    active cups' mean share on the surface, where height is 1 for the surface nearest the gripper's side
    (up) and 0 for the deepest, as a bin picker takes the top first."""

    position_step_m: float = 0.01
    angle_step_deg: float = 15.0
    threshold: float = ACTIVATION_THRESHOLD
    disk_samples: int = 32
    density_kg_m3: float = 400.0
    weight_margin: float = 2.0
    clearance_m: float = 0.005
    height_weight: float = 0.5
    max_grasps: int = 20
    seed: int = 0

    def to_params(self) -> dict:
        return asdict(self)


@dataclass
class SurfacePose:
    """The best hand pose found on one surface."""

    surface: Surface
    centre: np.ndarray  # (2,) in-plane offset of the hand centre from the surface centre
    theta: float
    active: np.ndarray  # (C,) 0/1
    scores: dict[str, float]


class MscPlanner:
    def __init__(self, gripper: GripperSpec, options: MscOptions = MscOptions()) -> None:
        self.gripper, self.options = gripper, options
        self.layout = CupLayout.of(gripper)
        self.samples = disk_samples(options.disk_samples)

    def surfaces(
        self, capture: Capture, detections: list[Detection], grid: np.ndarray | None = None
    ) -> list[Surface]:
        """Every object's planar surfaces (the detections must carry masks); `grid` is the capture's
        strided point grid when the caller has it already."""
        options = self.options
        if grid is None:
            grid = strided_points(capture.depth, capture.intrinsics, options.stride)
        normals = pixel_normals(grid)
        rng = np.random.default_rng(options.seed)
        found = []
        for detection in detections:
            if detection.mask is None:
                raise InputError(
                    capture.source_path or capture.id, f"object {detection.object_id} has no mask"
                )
            found += object_surfaces(
                detection.object_id, detection.mask, grid, normals, capture.intrinsics, options, rng
            )
        return found

    def plan(self, capture: Capture, detections: list[Detection]) -> GraspPlan:
        clock = StageClock()
        grid = strided_points(capture.depth, capture.intrinsics, self.options.stride)
        surfaces = self.surfaces(capture, detections, grid)
        clock.lap("surfaces")
        by_id = {d.object_id: d for d in detections}
        found = [self.best_pose(s, by_id[s.object_id], grid, capture) for s in surfaces]
        poses = [p for p in found if p is not None]
        clock.lap("poses")
        grasps = self._scored(poses, capture, by_id)
        clock.lap("ranking")
        options = self.options
        plan = GraspPlan.ranked(
            capture,
            PLANNER_NAME,
            self.gripper.name,
            grasps,
            options.to_params(),
            clock.laps,
            options.max_grasps,
        )
        plan.objects = [
            {"object_id": p.surface.object_id, "score": p.scores["total"], "scores": p.scores} for p in poses
        ]
        return plan

    def candidates(self, surface: Surface) -> tuple[np.ndarray, np.ndarray]:
        """Hand centres (N, 2) on a grid over the surface's extent grown by the cups' reach, and turns
        (N,) within the layout's symmetry, kept where some cup centre is on the surface mask (on a
        small surface the hand's centre lies beside it)."""
        options, layout = self.options, self.layout
        offsets = surface.offsets()
        reach = float(np.linalg.norm(layout.centres, axis=1).max())
        low, high = offsets.min(axis=0) - reach, offsets.max(axis=0) + reach
        axes = [np.arange(lo, hi + 1e-9, options.position_step_m) for lo, hi in zip(low, high, strict=True)]
        a, b = np.meshgrid(*axes)
        thetas = np.arange(0.0, layout.symmetry_period() - 1e-9, np.radians(options.angle_step_deg))
        centres = np.repeat(np.column_stack([a.ravel(), b.ravel()]), len(thetas), axis=0)
        turns = np.tile(thetas, len(centres) // len(thetas))
        cups = layout.cup_offsets(centres, turns)
        on = on_mask_ratios(surface.mask, surface.view, cups, 0.0, np.zeros((1, 2))) > 0
        keep = on.any(axis=1)
        return centres[keep], turns[keep]

    def best_pose(
        self, surface: Surface, detection: Detection, grid: np.ndarray, capture: Capture
    ) -> SurfacePose | None:
        """The most stable safe pose on a surface, or None when no cup can be activated safely."""
        options, layout = self.options, self.layout
        centres, thetas = self.candidates(surface)
        if not len(centres):
            return None
        cups = layout.cup_offsets(centres, thetas)
        ratios = on_mask_ratios(surface.mask, surface.view, cups, layout.radius, self.samples)
        active = activation(ratios, options.threshold)
        keep = np.asarray(active.any(axis=1))
        if keep.any():
            clear = hand_clear(
                surface.view,
                centres[keep],
                thetas[keep],
                layout,
                grid,
                capture.intrinsics,
                options.stride,
                options.clearance_m,
            )
            keep[np.flatnonzero(keep)[~clear]] = False
        if not keep.any():
            return None
        centres, thetas, cups, ratios, active = (
            centres[keep],
            thetas[keep],
            cups[keep],
            ratios[keep],
            active[keep],
        )
        cuboid = detection.cuboid
        mass = max(float(np.prod(cuboid.extents)) * options.density_kg_m3, 0.02)
        com = (cuboid.centroid - surface.view.centre) @ surface.view.rotation[:, :2]
        stable = stability(active, cups, layout, com, mass, options.weight_margin)
        share = (ratios * active).sum(axis=1) / active.sum(axis=1)
        quality = stable * share
        best = int(np.argmax(quality))
        scores = {
            "stability": float(stable[best]),
            "cups_active": float(active[best].sum()),
            "cup_share": float(share[best]),
            "mass_kg": mass,
            "plane_rms_m": surface.rms_m,
            "surface_area_m2": surface.area_m2,
        }
        return SurfacePose(surface, centres[best], float(thetas[best]), active[best], scores)

    def _scored(self, poses: list[SurfacePose], capture: Capture, by_id: dict[str, Detection]) -> list[Grasp]:
        up = up_in_camera(capture.T_world_camera)
        heights = np.array([p.surface.view.centre @ up for p in poses])
        span = np.ptp(heights) if len(heights) else 0.0
        weight = self.options.height_weight
        grasps = []
        for pose, height in zip(poses, heights, strict=True):
            level = 1.0 if span < 1e-9 else (height - heights.min()) / span
            pose.scores["height"] = float(level)
            pose.scores["total"] = (
                pose.scores["stability"] * (1 - weight + weight * level) * pose.scores["cup_share"]
            )
            detection = by_id[pose.surface.object_id]
            grasps.append(
                multi_cup_grasp(
                    pose.surface.view,
                    self.layout,
                    pose.centre,
                    pose.theta,
                    pose.active,
                    detection.object_id,
                    pose.scores["total"],
                    pose.scores,
                    detection.class_name,
                )
            )
        return grasps
