"""Training samples for InstanceNet: the network input of a labelled capture and every visible object
of its instance mask as one region."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from graspctl.core.capture import Capture
from graspctl.pipeline.msc.net.model import NetConfig
from graspctl.pipeline.msc.net.samples import network_input
from graspctl.pipeline.msc.net.targets import MASK_STRIDE, RegionTargets

MIN_CELLS = 4  # an object showing fewer mask cells than this is too little seen to learn from
NORMAL_X = 4  # the channel of the normals' x component in `network_input` (after RGB and depth)


@dataclass
class InstanceSample:
    """image : (channels, H, W) float16 network input; region_map : (H / 4, W / 4) int16, 0 no object,
    k + 1 object k; boxes : (n, 4) float, object k's box (x0, y0, x1, y1) in input pixels."""

    capture: str
    image: torch.Tensor
    region_map: np.ndarray
    boxes: np.ndarray

    def regions(self) -> RegionTargets:
        return RegionTargets(self.region_map, self.boxes)

    def mirrored(self) -> InstanceSample:
        """The sample flipped left to right (the normals' x component changes sign)."""
        image = torch.flip(self.image, dims=[2]).clone()
        if image.shape[0] > NORMAL_X:
            image[NORMAL_X] = -image[NORMAL_X]
        width = self.image.shape[2]
        boxes = self.boxes.copy()
        boxes[:, [0, 2]] = width - self.boxes[:, [2, 0]]
        return InstanceSample(self.capture, image, np.ascontiguousarray(self.region_map[:, ::-1]), boxes)

    def zoomed(self, share: float, corner: tuple[float, float]) -> InstanceSample:
        """The window of `share` of the image's height and width whose top-left corner lies at
        `corner` (fractions of the room left), enlarged to the whole image: objects seen nearer. The
        objects left with fewer than MIN_CELLS mask cells are no longer regions."""
        _, height, width = self.image.shape
        h, w = round(height * share), round(width * share)
        top, left = round((height - h) * corner[0]), round((width - w) * corner[1])
        window = self.image[None, :, top : top + h, left : left + w].float()
        image = F.interpolate(window, size=(height, width), mode="bilinear", align_corners=False)[0].half()
        rows, cols = self.region_map.shape
        map_rows = ((np.arange(rows) + 0.5) * h / rows + top) * rows / height
        map_cols = ((np.arange(cols) + 0.5) * w / cols + left) * cols / width
        region_map = self.region_map[np.ix_(map_rows.astype(int), map_cols.astype(int))]
        scale = np.array([width / w, height / h, width / w, height / h])
        boxes = (self.boxes - np.array([left, top, left, top])) * scale
        boxes = np.clip(boxes, 0, [width, height, width, height])
        kept = [k for k in range(len(boxes)) if (region_map == k + 1).sum() >= MIN_CELLS]
        renumber = np.zeros(len(boxes) + 1, np.int16)
        renumber[[k + 1 for k in kept]] = np.arange(1, len(kept) + 1)
        return InstanceSample(self.capture, image, renumber[region_map], boxes[kept].reshape(-1, 4))

    def to_plain(self) -> dict:
        """Tensors, strings and numbers only, so that the cache loads with `weights_only=True`."""
        return {
            "capture": self.capture,
            "image": self.image,
            "region_map": torch.from_numpy(np.ascontiguousarray(self.region_map)),
            "boxes": torch.from_numpy(np.asarray(self.boxes, dtype=np.float64)),
        }

    @classmethod
    def from_plain(cls, data: dict) -> InstanceSample:
        return cls(str(data["capture"]), data["image"], data["region_map"].numpy(), data["boxes"].numpy())


def label_instances(capture: Capture, config: NetConfig) -> InstanceSample:
    """The sample of a capture whose instance mask labels its objects (a `graspctl synth` dataset)."""
    if capture.instance_mask is None or capture.labels is None:
        raise ValueError(f"capture {capture.id} has no instance mask to train on")
    height, width = config.input_size
    image_h, image_w = capture.depth.shape
    small = cv2.resize(
        capture.instance_mask.astype(np.int32),
        (width // MASK_STRIDE, height // MASK_STRIDE),
        interpolation=cv2.INTER_NEAREST,
    )
    region_map = np.zeros(small.shape, np.int16)
    boxes = []
    scale = np.array([width / image_w, height / image_h, width / image_w, height / image_h])
    for obj in capture.labels.objects:
        if obj.instance_id is None or obj.instance_id <= 0:
            continue
        cells = small == obj.instance_id
        if cells.sum() < MIN_CELLS:
            continue
        rows, cols = np.nonzero(capture.instance_mask == obj.instance_id)
        boxes.append(np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], float) * scale)
        region_map[cells] = len(boxes)
    return InstanceSample(
        capture.id,
        network_input(capture, config).half(),
        region_map,
        np.array(boxes, dtype=float).reshape(-1, 4),
    )


def label_source(
    captures: Iterator[Capture], config: NetConfig, on_capture: Callable[[str], None] | None = None
) -> list[InstanceSample]:
    samples = []
    for capture in captures:
        samples.append(label_instances(capture, config))
        if on_capture:
            on_capture(capture.id)
    return samples
