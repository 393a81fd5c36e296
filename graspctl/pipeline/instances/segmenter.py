"""`segment --method net`: InstanceNet's regions made full-resolution instance masks on the depth's
object pixels, then the geometric module's cuboids, flat tops and metallic flags on them; an object
resting on another gets a cuboid down to that object's top, not to the table."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch
from scipy import ndimage

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.errors import InputError
from graspctl.pipeline.instances.model import SCHEMA, InstanceNet, instance_regions
from graspctl.pipeline.instances.options import NetSegmentOptions
from graspctl.pipeline.instances.train import COLOUR_CHANNELS
from graspctl.pipeline.msc.net.checkpoint import inference_threads, read_checkpoint, resolve_device
from graspctl.pipeline.msc.net.model import NetConfig
from graspctl.pipeline.msc.net.regions import Regions
from graspctl.pipeline.msc.net.samples import network_input
from graspctl.pipeline.segmentation import (
    SceneGeometry,
    Segmentation,
    SegmentOptions,
    detections_from_labels,
    instance_labels,
    on_sensor_grid,
    resting_heights,
    scene_geometry,
)
from graspctl.pipeline.timing import StageClock

PACKAGED = Path(__file__).resolve().parents[2] / "data" / "segment_net.pt"
SPLIT_SHARE = 0.2  # a geometric instance is split when two network instances each hold this share
OWN_SHARE = 0.6  # or when this share of the network instance lies inside it
JOIN_SHARE = 0.7  # touching geometric instances one network instance covers this much of are joined
PART_SHARE = 0.3  # an instance keeps its connected parts at least this share of its largest part


def read_segmenter_checkpoint(options: NetSegmentOptions) -> dict:
    """The checkpoint `options` names (the shipped one by default), read weights-only; an input error
    names it when it is missing or not a segmenter checkpoint."""
    path = None if options.checkpoint is None else Path(options.checkpoint)
    data = read_checkpoint(path, SCHEMA, PACKAGED, "segment")
    if not isinstance(data.get("config"), dict) or not isinstance(data.get("state"), dict):
        raise InputError(path or PACKAGED, "the checkpoint holds no network configuration and weights")
    return data


class NetSegmenter:
    """Loads the checkpoint once; `segment` then runs per capture."""

    def __init__(self, options: NetSegmentOptions | None = None) -> None:
        self.options = options = options or NetSegmentOptions()
        self.device = device = resolve_device(options.device)
        data = read_segmenter_checkpoint(options)
        self.model = InstanceNet(NetConfig.from_dict(data["config"]))
        self.model.load_state_dict(data["state"])
        self.model.to(device).eval()

    @torch.no_grad()
    def regions(self, capture: Capture) -> Regions:
        """The network's object regions on the capture. An image of another aspect than the network's
        input is padded to it (the network learned objects undistorted), and the regions cut back."""
        padded, kept = padded_to_aspect(capture, self.model.config.input_size)
        image = network_input(padded, self.model.config)[None]
        if self.options.input == "depth":
            image[:, :COLOUR_CHANNELS] = 0.0
        with inference_threads(self.device):
            prototypes, outputs = self.model(image.to(self.device))
            found = instance_regions(prototypes[0], [out[0] for out in outputs], self.options)
        rows = round(found.probabilities.shape[1] * kept[0])
        cols = round(found.probabilities.shape[2] * kept[1])
        return Regions(found.probabilities[:, :rows, :cols], found.boxes, found.scores)

    def segment(self, capture: Capture, options: SegmentOptions | None = None) -> Segmentation:
        """Instances from the network's regions, cuboids as the geometric module's, on the depth
        sensor's own grid (`segmentation.on_sensor_grid`)."""
        chosen = options or SegmentOptions()
        return on_sensor_grid(capture, lambda sampled: self._segment(sampled, chosen))

    def _segment(self, capture: Capture, options: SegmentOptions) -> Segmentation:
        clock = StageClock()
        geometry = scene_geometry(capture, options)
        clock.lap("table_plane")
        regions = self.regions(capture)
        clock.lap("network")
        labels = instance_map(regions, geometry, self.options, options.min_region_pixels)
        if self.options.combine:
            grown = instance_labels(geometry.points, capture.color, geometry.above, options, geometry.normals)
            labels = combined_instances(grown, labels, options.min_pixels)
        clock.lap("instances")
        bottoms = resting_heights(labels, geometry)
        detections = detections_from_labels(
            capture, geometry, labels, options, bottoms, self.options.main_part_share
        )
        clock.lap("cuboids")
        return Segmentation(detections, geometry.plane, clock.laps)


def padded_to_aspect(capture: Capture, input_size: tuple[int, int]) -> tuple[Capture, tuple[float, float]]:
    """The capture padded at its bottom or right (no colour, no depth) to the aspect of `input_size`
    (height, width), and the share of the padded image's rows and columns that are the capture's."""
    height, width = capture.depth.shape
    want = input_size[1] / input_size[0]
    if abs(width / height - want) < 0.01:
        return capture, (1.0, 1.0)
    new_h, new_w = (round(width / want), width) if width / height > want else (height, round(height * want))
    color = np.zeros((new_h, new_w, 3), np.uint8)
    depth = np.full((new_h, new_w), np.nan, np.float32)
    color[:height, :width], depth[:height, :width] = capture.color, capture.depth
    k = capture.intrinsics
    intrinsics = CameraIntrinsics.from_focal(new_w, new_h, k.fx, k.fy, k.cx, k.cy)
    return Capture(capture.id, capture.stamp_ns, color, depth, intrinsics), (height / new_h, width / new_w)


def instance_map(
    regions: Regions, geometry: SceneGeometry, options: NetSegmentOptions, min_pixels: int
) -> np.ndarray:
    """Instances (H, W) int32 (0 none, i + 1 the i-th kept region): each pixel goes to its strongest
    region, on object pixels above `foreground_probability`, on unmeasured ones above
    `mask_probability`; regions left with fewer than `min_pixels` are dropped, the rest renumbered."""
    height, width = geometry.valid.shape
    if not len(regions):
        return np.zeros((height, width), np.int32)
    full = np.stack(
        [cv2.resize(p, (width, height), interpolation=cv2.INTER_LINEAR) for p in regions.probabilities]
    )
    owner = np.argmax(full, axis=0)
    strength = np.take_along_axis(full, owner[None], axis=0)[0]
    kept = (geometry.above & (strength > options.foreground_probability)) | (
        ~geometry.valid & (strength > options.mask_probability)
    )
    labels = np.where(kept, owner + 1, 0)
    labels = _main_parts(labels, len(regions))
    sizes = np.bincount(labels.ravel(), minlength=len(regions) + 1)
    sizes[0] = 0
    renumber = np.zeros(len(sizes), np.int32)
    large = np.flatnonzero(sizes >= min_pixels)
    renumber[large] = np.arange(1, len(large) + 1)
    return renumber[labels]


def _main_parts(labels: np.ndarray, count: int) -> np.ndarray:
    """`labels` (H, W) int with each instance cut down to its connected parts of at least PART_SHARE
    of its largest: a region's weak fringe reaching another object or the robot across the image is
    no part of it, while an object split by an occluder in front keeps both halves."""
    out = labels.copy()
    for index, window in enumerate(ndimage.find_objects(labels, max_label=count), start=1):
        if window is None:
            continue
        mine = labels[window] == index
        pieces, parts = ndimage.label(mine)
        if parts <= 1:
            continue
        sizes = np.bincount(pieces.ravel())[1:]
        small = np.flatnonzero(sizes < PART_SHARE * sizes.max()) + 1
        out[window][np.isin(pieces, small)] = 0
    return out


def combined_instances(geometric: np.ndarray, learned: np.ndarray, min_pixels: int) -> np.ndarray:
    """The geometric module's instances (H, W) int, split where the network sees several objects in
    one and joined where it sees one object in several that touch; `learned` (H, W) int is
    `instance_map`'s.

    A network instance is a part of a geometric one when it holds SPLIT_SHARE of its pixels, or lies
    in it for OWN_SHARE of its own (and `min_pixels` either way); what no part covers is one more part
    when its body (the rest opened by 5 x 5 pixels) is as large. A geometric instance of two or more
    parts is split between them (its other pixels go to the nearest part); touching geometric
    instances that one network instance covers for JOIN_SHARE of each are joined. What the network does
    not see stays as the geometric module cut it: depth steps, creases and colour edges hold on real
    frames, where a network trained on synthetic scenes may merge objects apart or miss them."""
    out = np.zeros_like(geometric, dtype=np.int32)
    count = 0
    owner_of: dict[int, int] = {}  # geometric instance -> the network instance covering it (joins)
    learned_sizes = np.bincount(learned.ravel())
    for index, window in enumerate(ndimage.find_objects(geometric), start=1):
        if window is None:
            continue
        mine = geometric[window] == index
        inside = learned[window][mine]
        area = int(mine.sum())
        labels, counts = np.unique(inside[inside > 0], return_counts=True)
        # a network instance is a part of this one when it holds a good share of it, or lies in it
        share = (counts >= SPLIT_SHARE * area) | (counts >= OWN_SHARE * learned_sizes[labels])
        parts = labels[share & (counts >= min_pixels)]
        rest = mine & ~np.isin(learned[window], parts)
        # what no part covers is one more object when it is a body, not the parts' thin fringe
        core = cv2.morphologyEx(
            rest.astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 5), np.uint8), borderValue=0
        ).astype(bool)
        pieces_of_rest, found = ndimage.label(core)
        largest = np.bincount(pieces_of_rest.ravel())[1:].max() if found else 0
        whole_rest = bool(largest >= max(SPLIT_SHARE * area, min_pixels))
        if len(parts) + whole_rest >= 2:
            pieces = np.where(mine & ~rest, learned[window], 0)
            if whole_rest:
                pieces[core] = -1
            _, (rows, cols) = ndimage.distance_transform_edt(pieces == 0, return_indices=True)
            nearest = pieces[rows, cols]
            for part in [*parts, -1][: len(parts) + whole_rest]:
                count += 1
                out[window][mine & (nearest == part)] = count
            continue
        count += 1
        out[window][mine] = count
        if len(labels) and counts.max() >= JOIN_SHARE * area:
            owner_of[count] = int(labels[np.argmax(counts)])
    return _joined(out, owner_of)


def _joined(labels: np.ndarray, owner_of: dict[int, int]) -> np.ndarray:
    """`labels` with touching instances (within 2 pixels) that share a covering network instance
    joined into the lower-numbered one, then renumbered 1..n."""
    parent = np.arange(int(labels.max()) + 1)
    by_owner: dict[int, list[int]] = {}
    for instance, owner in owner_of.items():
        by_owner.setdefault(owner, []).append(instance)
    kernel = np.ones((5, 5), np.uint8)
    for group in by_owner.values():
        for i, a in enumerate(group):
            grown = cv2.dilate((labels == a).astype(np.uint8), kernel).astype(bool)
            for b in group[i + 1 :]:
                if (grown & (labels == b)).any():
                    root_a, root_b = _root(parent, a), _root(parent, b)
                    parent[max(root_a, root_b)] = min(root_a, root_b)
    roots = np.array([_root(parent, i) for i in range(len(parent))])
    _, renumbered = np.unique(roots, return_inverse=True)
    return renumbered[labels].astype(np.int32)


def _root(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        i = int(parent[i])
    return i
