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
from graspctl.core.transforms import plane_basis
from graspctl.errors import InputError
from graspctl.pipeline.instances.model import SCHEMA, InstanceNet, instance_regions
from graspctl.pipeline.instances.options import NetSegmentOptions
from graspctl.pipeline.instances.train import COLOUR_CHANNELS
from graspctl.pipeline.msc.net.checkpoint import read_checkpoint, resolve_device
from graspctl.pipeline.msc.net.model import NetConfig
from graspctl.pipeline.msc.net.regions import Regions
from graspctl.pipeline.msc.net.samples import network_input
from graspctl.pipeline.segmentation import (
    FOOTPRINT_CELL_M,
    SceneGeometry,
    Segmentation,
    SegmentOptions,
    detections_from_labels,
    instance_labels,
    scene_geometry,
)
from graspctl.pipeline.timing import StageClock

PACKAGED = Path(__file__).resolve().parents[2] / "data" / "segment_net.pt"
SPLIT_SHARE = 0.2  # a geometric instance is split when two network instances each hold this share
OWN_SHARE = 0.6  # or when this share of the network instance lies inside it
JOIN_SHARE = 0.7  # touching geometric instances one network instance covers this much of are joined
PART_SHARE = 0.3  # an instance keeps its connected parts at least this share of its largest part
RESTING_SHARE = 0.5  # an object rests on another when this share of the seen ground around it is that other
RESTING_GAP_M = 0.005  # whose points there lie this far below the object's lowest points
RESTING_STRIDE = 2  # resting is judged on every second pixel in each direction
MIN_EDGE_POINTS = 5  # fewer of its points beside the seen table tell nothing
RESTING_EDGE_M = 0.03  # or when its points beside the seen table all stand this high above it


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
        prototypes, outputs = self.model(image.to(self.device))
        found = instance_regions(prototypes[0], [out[0] for out in outputs], self.options)
        rows = round(found.probabilities.shape[1] * kept[0])
        cols = round(found.probabilities.shape[2] * kept[1])
        return Regions(found.probabilities[:, :rows, :cols], found.boxes, found.scores)

    def segment(self, capture: Capture, options: SegmentOptions | None = None) -> Segmentation:
        options = options or SegmentOptions()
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


def resting_heights(labels: np.ndarray, geometry: SceneGeometry) -> dict[int, float]:
    """For instances lying on another object, the height above the table of their lower face.

    The table's plane is cut into cells of FOOTPRINT_CELL_M; an instance's footprint is the cells of its
    points, its ring the cells within two of it outside it. Of the ring's cells where the depth measures
    anything (the rest is hidden behind the instance), an instance resting on another sees more than
    RESTING_SHARE covered by other instances' points at least RESTING_GAP_M below its own lowest points
    (an object on the table sees the table there, or neighbours); its lower face is then at their median
    height. An instance resting on a smaller object sees the table around it instead: it rests too when
    other instances' points lie in its ring that low and its own points within two cells of the seen
    table all stand more than RESTING_EDGE_M above it (5th percentile; an object on the table reaches
    down to it there, where its side is seen), when its side is seen at all (its points span more than
    RESTING_EDGE_M in height: seen from straight above, only its top is); its lower face is then at
    the lower of their median height and its own lowest points. labels : (H, W) int as
    `instance_map`."""
    g = geometry
    u, v = plane_basis(g.plane[:3])
    # every other pixel each way: still several to a footprint cell at the working distances
    step = (slice(None, None, RESTING_STRIDE), slice(None, None, RESTING_STRIDE))
    valid = g.valid[step]
    points, heights, owners = g.points[step][valid], g.height[step][valid], labels[step][valid]
    if not (owners > 0).any():
        return {}
    cells = np.floor(np.column_stack([points @ u, points @ v]) / FOOTPRINT_CELL_M).astype(np.int64)
    cells -= cells[owners > 0].min(axis=0) - 3
    inside = (cells >= 0).all(axis=1)
    shape = tuple(int(s) for s in cells[owners > 0].max(axis=0) + 4)
    inside &= (cells[:, 0] < shape[0]) & (cells[:, 1] < shape[1])
    cells, heights, owners = cells[inside], heights[inside], owners[inside]
    observed = np.zeros(shape, bool)
    observed[cells[:, 0], cells[:, 1]] = True
    objects = (owners > 0) & (heights > g.threshold)
    table = np.zeros(shape, np.uint8)
    seen_table = (owners == 0) & (heights < g.threshold)
    table[cells[seen_table, 0], cells[seen_table, 1]] = 1
    beside_table = cv2.dilate(table, np.ones((5, 5), np.uint8)).astype(bool)[cells[:, 0], cells[:, 1]]
    bottoms: dict[int, float] = {}
    for index in np.unique(owners[objects]):
        mine = objects & (owners == index)
        footprint = np.zeros(shape, np.uint8)
        footprint[cells[mine, 0], cells[mine, 1]] = 1
        ring = cv2.dilate(footprint, np.ones((5, 5), np.uint8)).astype(bool) & ~footprint.astype(bool)
        lowest = float(np.percentile(heights[mine], 5))
        below = (
            objects & (owners != index) & ring[cells[:, 0], cells[:, 1]] & (heights < lowest - RESTING_GAP_M)
        )
        if not below.any():
            continue
        carried = np.zeros(shape, bool)
        carried[cells[below, 0], cells[below, 1]] = True
        if carried.sum() > RESTING_SHARE * (ring & observed).sum():
            bottoms[int(index)] = float(np.median(heights[below]))
            continue
        edge = mine & beside_table
        side_seen = np.percentile(heights[mine], 98) - lowest > RESTING_EDGE_M
        if side_seen and edge.sum() >= MIN_EDGE_POINTS and np.percentile(heights[edge], 5) > RESTING_EDGE_M:
            bottoms[int(index)] = min(float(np.median(heights[below])), lowest)
    return bottoms
