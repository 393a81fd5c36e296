"""`msc-net`: MultipleCupSuctionNet from the RGB-D image to cup patterns (Fig. 3 of the multi-cup
paper): surface masks from the network, each surface's normal and centre from the depth inside its
mask, the feature maps F3-F5 warped into the surface's image coordinates by G, the best rotated box of
the grasp head turned back into a hand pose on the surface, and the cups activated on the mask."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from graspctl.core.capture import Capture
from graspctl.core.detection import Detection
from graspctl.core.grasp import Grasp, GraspPlan
from graspctl.grippers.spec import GripperSpec
from graspctl.pipeline.msc.cups import (
    CupLayout,
    activation,
    disk_samples,
    multi_cup_grasp,
    on_mask_ratios,
)
from graspctl.pipeline.msc.homography import feature_scale
from graspctl.pipeline.msc.net.checkpoint import inference_threads, load_network, resolve_device
from graspctl.pipeline.msc.net.model import surface_grids, warp_features
from graspctl.pipeline.msc.net.options import NetOptions
from graspctl.pipeline.msc.net.regions import decode_regions
from graspctl.pipeline.msc.net.samples import network_input
from graspctl.pipeline.msc.net.targets import decode_grasps
from graspctl.pipeline.msc.scoring import hand_clear
from graspctl.pipeline.msc.surfaces import Surface, strided_points, surface_from_mask, up_in_camera
from graspctl.pipeline.segmentation import SegmentOptions, at_image_border, fit_table_plane
from graspctl.pipeline.timing import StageClock

PLANNER_NAME = "msc-net"
GRID_STRIDE = 2  # depth pixels used for surface planes and the hand's clearance


@dataclass
class DetectedSurface:
    mask: np.ndarray  # full-resolution
    score: float
    surface: Surface


class NetPlanner:
    def __init__(self, gripper: GripperSpec, options: NetOptions | None = None) -> None:
        self.gripper, self.options = gripper, options or NetOptions()
        self.layout = CupLayout.of(gripper)
        self.device = device = resolve_device(self.options.device)
        checkpoint = None if self.options.checkpoint is None else Path(self.options.checkpoint)
        self.model, meta = load_network(checkpoint, device)
        self.period = float(meta.get("theta_period", self.layout.symmetry_period()))
        self.samples = disk_samples(self.options.disk_samples)
        self._warm_up()

    @torch.no_grad()
    def _warm_up(self) -> None:
        """One pass on a blank image: the first passes of a process set up its kernels (about a second on
        a CPU), which is start-up, not planning; on the threads planning will use."""
        config = self.model.config
        with inference_threads(self.device):
            for _ in range(2):
                self.model(torch.zeros(1, config.in_channels, *config.input_size, device=self.device))

    @torch.no_grad()
    def plan(self, capture: Capture, detections: list[Detection] | None = None) -> GraspPlan:
        clock = StageClock()
        image = network_input(capture, self.model.config)[None].to(self.device)
        with inference_threads(self.device):  # the network, and the torch operations on its output
            (prototypes, outputs), features = self.model(image)
            clock.lap("network")
            grid = strided_points(capture.depth, capture.intrinsics, GRID_STRIDE)
            found = self.detect_surfaces(prototypes[0], [o[0] for o in outputs], capture, grid)
            clock.lap("surfaces")
            grasps = self.grasps_on(found, features, capture, grid)
            clock.lap("grasps")
        params = self.options.to_params() | {"detections": "none", "device": self.device}
        return GraspPlan.ranked(
            capture, PLANNER_NAME, self.gripper.name, grasps, params, clock.laps, self.options.max_grasps
        )

    def detect_surfaces(
        self, prototypes: torch.Tensor, outputs: list[torch.Tensor], capture: Capture, grid: np.ndarray
    ) -> list[DetectedSurface]:
        """Surface masks at the image's resolution, with their planes from depth (`grid`)."""
        found = []
        region = capture.workspace_mask
        if self.options.use_instance_mask and capture.instance_mask is not None:
            objects = capture.instance_mask > 0
            region = objects if region is None else region & objects
        support = self._support(capture, grid)
        for mask, score in detect_masks(prototypes, outputs, capture.depth.shape, self.options):
            if region is not None and region[mask].mean() < 0.5:
                continue
            if at_image_border(mask, self.options.border_px):
                continue
            surface = surface_from_mask("", mask, grid, capture.intrinsics, GRID_STRIDE)
            if surface is None or surface.normal @ -surface.view.centre <= 0:
                continue
            if (
                support is not None
                and surface.view.centre @ support[:3] + support[3] < self.options.above_support_m
            ):
                continue  # the table or bin floor itself, or what lies beneath it
            found.append(DetectedSurface(mask, score, surface))
        return found

    def _support(self, capture: Capture, grid: np.ndarray) -> np.ndarray | None:
        """The supporting plane (a, b, c, d), normal towards the camera, fitted to the strided depth
        `grid` as `segment` fits the table; None when not asked for or no plane is found."""
        if self.options.above_support_m is None:
            return None
        try:
            return fit_table_plane(grid, np.isfinite(grid[..., 2]), capture.T_world_camera, SegmentOptions())
        except ValueError:
            return None

    def grasps_on(
        self,
        found: list[DetectedSurface],
        features: Sequence[torch.Tensor],
        capture: Capture,
        grid: np.ndarray,
    ) -> list[Grasp]:
        """For each surface, the grasp head's boxes best first (`candidates` of them) turned into hand
        poses; the first whose cups activate on the mask and whose hand clears its surroundings is the
        surface's grasp (the paper's robot likewise checks the network's candidates for collisions)."""
        if not found:
            return []
        options, layout = self.options, self.layout
        scores, poses = self.candidate_poses(found, features, capture.depth.shape, _focal(capture))
        up = up_in_camera(capture.T_world_camera)
        heights = np.array([f.surface.view.centre @ up for f in found])
        span = max(float(np.ptp(heights)), 1e-9)
        grasps = []
        for i, detected in enumerate(found):
            view, mask = detected.surface.view, _shrunk(detected.mask, options.mask_margin_px)
            for score, (u, v, theta) in zip(scores[i], poses[i], strict=True):
                if score < options.grasp_threshold:
                    break
                centre = view.surface_offsets(np.array([[u, v]]) + view.K[:2, 2])[0]
                turn = np.array([theta])
                cups = layout.cup_offsets(centre[None], turn)
                active = activation(
                    on_mask_ratios(mask, view, cups, layout.radius, self.samples), options.threshold
                )[0]
                if not active.any():
                    continue
                if not hand_clear(
                    view,
                    centre[None],
                    turn,
                    layout,
                    grid,
                    capture.intrinsics,
                    GRID_STRIDE,
                    options.clearance_m,
                )[0]:
                    continue
                level = (heights[i] - heights.min()) / span
                total = detected.score * score * (1 - options.height_weight + options.height_weight * level)
                parts = {"surface": detected.score, "grasp": float(score), "height": float(level)}
                grasps.append(multi_cup_grasp(view, layout, centre, float(theta), active, "", total, parts))
                break
        return grasps

    def candidate_poses(
        self,
        found: list[DetectedSurface],
        features: Sequence[torch.Tensor],
        image_shape: tuple[int, int],
        focal: tuple[float, float],
    ) -> tuple[np.ndarray, np.ndarray]:
        """Per surface, the `candidates` best cells of all levels: scores (S, k) and poses (S, k, 3) as
        (u, v) in full-resolution surface pixels from the principal point and theta."""
        config, layout = self.model.config, self.layout
        grids = [
            torch.stack(
                [surface_grids(f.surface.view, image_shape, tuple(level.shape[-2:]), n) for f in found]
            )
            for level, n in zip(features, config.windows, strict=True)
        ]
        warped = warp_features(features, [g.to(self.device) for g in grids])
        all_scores, all_poses = [], []
        for level, source, n in zip(warped, features, config.windows, strict=True):
            scale = feature_scale(image_shape, tuple(source.shape[-2:]))
            prior = tuple(o * f * scale / config.d_off_m for o, f in zip(layout.outline, focal, strict=True))
            level_scores, level_boxes = decode_grasps(self.model.grasp_head(level), prior, self.period)
            boxes = level_boxes.flatten(1, 2).cpu().numpy()
            centre = (n - 1) / 2
            all_scores.append(torch.sigmoid(level_scores).flatten(1).cpu().numpy())
            all_poses.append(
                np.stack(
                    [(boxes[..., 0] - centre) / scale, (boxes[..., 1] - centre) / scale, boxes[..., 4]], -1
                )
            )
        scores, poses = np.concatenate(all_scores, axis=1), np.concatenate(all_poses, axis=1)
        order = np.argsort(-scores, axis=1)[:, : self.options.candidates]
        return np.take_along_axis(scores, order, axis=1), np.take_along_axis(poses, order[..., None], axis=1)


def _shrunk(mask: np.ndarray, margin_px: int) -> np.ndarray:
    if not margin_px:
        return mask
    size = 2 * margin_px + 1
    return cv2.erode(mask.astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool)


def detect_masks(
    prototypes: torch.Tensor,
    outputs: list[torch.Tensor],
    shape: tuple[int, int],
    options: NetOptions,
) -> list[tuple[np.ndarray, float]]:
    """The mask head's surfaces as (mask (shape), objectness) pairs: `decode_regions`' probabilities
    resized to `shape` and thresholded (YOLACT's assembly)."""
    regions = decode_regions(
        prototypes, outputs, options.surface_threshold, options.nms_iou, options.max_surfaces
    )
    height, width = shape
    masks = []
    for probability, score in zip(regions.probabilities, regions.scores, strict=True):
        if probability.shape != (height, width):
            probability = cv2.resize(probability, (width, height), interpolation=cv2.INTER_LINEAR)
        mask = probability > options.mask_threshold
        if mask.sum() >= 50 * (height * width) / (480 * 640):
            masks.append((mask, float(score)))
    return masks


def _focal(capture: Capture) -> tuple[float, float]:
    return capture.intrinsics.fx, capture.intrinsics.fy
