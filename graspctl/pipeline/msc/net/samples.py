"""Training samples for MultipleCupSuctionNet, labelled as the paper labels them: surfaces from plane
fits inside each object's mask, and for each surface the grasp of the geometric planner (`msc`), turned
into a rotated box (u, v, w, h, theta) in that surface's image coordinates."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.pipeline.gt_detections import detections_from_labels
from graspctl.pipeline.msc.geometric import MscPlanner
from graspctl.pipeline.msc.homography import SurfaceView
from graspctl.pipeline.msc.net.model import NetConfig
from graspctl.pipeline.msc.net.targets import MASK_STRIDE, RegionTargets
from graspctl.pipeline.msc.surfaces import pixel_normals, strided_points

DEPTH_SPAN_M = 0.1  # the depth channel is metres from the image's median depth over this


@dataclass
class SurfaceLabel:
    """One surface: its frame (the homography needs it), its box in the network input (x0, y0, x1, y1)
    and the planner's grasp as a rotated box in its surface image (full-resolution pixels relative to
    the principal point), None when the planner found no grasp on it."""

    rotation: np.ndarray
    centre: np.ndarray
    box: np.ndarray
    grasp: np.ndarray | None


@dataclass
class Sample:
    capture: str
    image: torch.Tensor  # (channels, H, W) float16: the network input
    surface_map: np.ndarray  # (H / 4, W / 4) int16: 0 none, i + 1 surface i
    surfaces: list[SurfaceLabel]
    K: np.ndarray
    image_shape: tuple[int, int]

    def regions(self) -> RegionTargets:
        """The surfaces as the mask head's targets."""
        boxes = np.array([s.box for s in self.surfaces], dtype=float).reshape(-1, 4)
        return RegionTargets(self.surface_map, boxes)

    def view(self, index: int, d_off: float) -> SurfaceView:
        label = self.surfaces[index]
        return SurfaceView(label.rotation, label.centre, self.K, d_off)

    def to_plain(self) -> dict:
        """Tensors, strings and numbers only, so that the cache loads with `weights_only=True`."""
        return {
            "capture": self.capture,
            "image": self.image,
            "surface_map": torch.from_numpy(np.ascontiguousarray(self.surface_map)),
            "surfaces": [
                {
                    "rotation": torch.from_numpy(np.asarray(s.rotation, dtype=np.float64)),
                    "centre": torch.from_numpy(np.asarray(s.centre, dtype=np.float64)),
                    "box": torch.from_numpy(np.asarray(s.box)),
                    "grasp": None if s.grasp is None else torch.from_numpy(np.asarray(s.grasp)),
                }
                for s in self.surfaces
            ],
            "K": torch.from_numpy(np.asarray(self.K, dtype=np.float64)),
            "image_shape": tuple(int(v) for v in self.image_shape),
        }

    @classmethod
    def from_plain(cls, data: dict) -> Sample:
        surfaces = [
            SurfaceLabel(
                s["rotation"].numpy(),
                s["centre"].numpy(),
                s["box"].numpy(),
                None if s["grasp"] is None else s["grasp"].numpy(),
            )
            for s in data["surfaces"]
        ]
        return cls(
            str(data["capture"]),
            data["image"],
            data["surface_map"].numpy(),
            surfaces,
            data["K"].numpy(),
            (int(data["image_shape"][0]), int(data["image_shape"][1])),
        )


def network_input(capture: Capture, config: NetConfig) -> torch.Tensor:
    """The network's input (channels, H, W) at its size: RGB in [0, 1], depth relative to its median,
    and the depth's surface normals (smoothed), which make the creases between surfaces explicit."""
    height, width = config.input_size
    color = cv2.resize(capture.color, (width, height), interpolation=cv2.INTER_AREA).astype(np.float32) / 255
    depth = cv2.resize(capture.depth, (width, height), interpolation=cv2.INTER_NEAREST)
    valid = np.isfinite(depth)
    median = float(np.median(depth[valid])) if valid.any() else 0.0
    relative = np.clip(np.where(valid, (depth - median) / DEPTH_SPAN_M, 0.0), -3, 3).astype(np.float32)
    channels: list[np.ndarray] = [color.transpose(2, 0, 1), relative[None]]
    if config.normals:
        scale = capture.depth.shape[1] / width
        small = CameraIntrinsics.from_focal(
            width,
            height,
            capture.intrinsics.fx / scale,
            capture.intrinsics.fy / scale,
            capture.intrinsics.cx / scale,
            capture.intrinsics.cy / scale,
        )
        normals = np.nan_to_num(pixel_normals(strided_points(depth, small, 1)), nan=0.0).astype(np.float32)
        channels.append(cv2.blur(normals, (5, 5)).transpose(2, 0, 1))
    return torch.from_numpy(np.concatenate(channels, 0))


def label_capture(capture: Capture, planner: MscPlanner, config: NetConfig) -> Sample:
    if capture.labels is None:
        raise ValueError(f"capture {capture.id} has no labels to train on")
    detections = detections_from_labels(capture.labels, capture.instance_mask)
    grid = strided_points(capture.depth, capture.intrinsics, planner.options.stride)
    surfaces = planner.surfaces(capture, detections, grid)
    by_id = {d.object_id: d for d in detections}
    height, width = config.input_size
    image_h, image_w = capture.depth.shape
    surface_map = np.zeros((height // MASK_STRIDE, width // MASK_STRIDE), dtype=np.int16)
    labels: list[SurfaceLabel] = []
    for surface in surfaces:
        small = cv2.resize(
            surface.mask.astype(np.uint8), surface_map.shape[::-1], interpolation=cv2.INTER_NEAREST
        )
        if small.sum() < 4:
            continue
        rows, cols = np.nonzero(surface.mask)
        box = np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], dtype=float)
        box *= [width / image_w, height / image_h, width / image_w, height / image_h]
        pose = planner.best_pose(surface, by_id[surface.object_id], grid, capture)
        grasp = None
        if pose is not None:
            view = surface.view
            u, v = view.surface_pixels(pose.centre[None])[0] - view.K[:2, 2]
            fx, fy = view.K[0, 0], view.K[1, 1]
            outline = planner.layout.outline
            grasp = np.array([u, v, outline[0] * fx / view.d_off, outline[1] * fy / view.d_off, pose.theta])
        surface_map[(small > 0) & (surface_map == 0)] = len(labels) + 1
        labels.append(SurfaceLabel(surface.view.rotation, surface.view.centre, box, grasp))
    return Sample(
        capture.id,
        network_input(capture, config).half(),
        surface_map,
        labels,
        np.asarray(capture.intrinsics.K),
        (image_h, image_w),
    )


def label_source(
    captures: Iterator[Capture],
    planner: MscPlanner,
    config: NetConfig,
    on_capture: Callable[[str], None] | None = None,
) -> list[Sample]:
    samples = []
    for capture in captures:
        samples.append(label_capture(capture, planner, config))
        if on_capture:
            on_capture(capture.id)
    return samples
