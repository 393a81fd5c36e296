"""The geometric vision module for tabletop scenes (the multimodal paper's "custom vision module").

Table plane by RANSAC; object pixels are those standing above it; instances are the connected regions
left once depth discontinuities (and the mixed pixels a sensor leaves across them), creases and chroma
edges are cut, joined again where they meet convexly (judged at their junction); each instance gets a
gravity-aligned cuboid (turned as the minimum-area rectangle of its upper half's footprint on the
table, spanning its whole footprint, from the table, or from the object it rests on
(`resting_heights`), up to its top), a flat/curved top, and a metallic flag from the capture's
metallic mask checked against the instance's depth contour.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy import ndimage

from graspctl.core.camera import facing_normals
from graspctl.core.capture import Capture
from graspctl.core.cuboid import Cuboid
from graspctl.core.depth_grid import depth_grid, on_depth_grid, on_image_grid
from graspctl.core.detection import Detection
from graspctl.core.option_checks import all_non_negative, at_least, finite, positive, within
from graspctl.core.transforms import plane_basis, table_frame
from graspctl.pipeline.timing import StageClock

MIN_TOP_POINTS = 20  # fewer measured points on a top cannot tell flat from curved
YAW_SHARE = 0.5  # the cuboid turns with the object's upper part, above this share of its height
FOOTPRINT_CELL_M = 0.005  # the table's extent is drawn in cells this size, in the table's plane,
TABLE_PART_SHARE = 0.1  # the table is every seen part of its plane at least this share of the largest
DEPTH_EDGE_GROWTH = 0.01  # per metre of depth (stereo depth error grows with distance)
EDGE_HOLE_PX = 4  # a depth step across a hole of missing readings up to this long cuts there too
MAIN_PART_EDGE_PX = 2  # a mask's small part meets its larger parts along its pixels this near them
MIN_JUNCTION_SAMPLES = 5  # fewer samples along a junction: judged on the regions' centroids
RESTING_SHARE = 0.5  # an object rests on another when this share of the seen ground around it is that other
RESTING_GAP_M = 0.005  # whose points there lie this far below the object's lowest points
RESTING_STRIDE = 2  # resting is judged on every second pixel in each direction
RESTING_RING_CELLS = 2  # an object's ring: the footprint cells this near its own, outside it
RESTING_TOP_M = 0.01  # an object below reaches no higher than this over the lowest points of one on it
MIN_EDGE_POINTS = 5  # fewer of its points beside the seen table tell nothing
RESTING_EDGE_M = 0.03  # or when its points beside the seen table all stand this high above it
TABLE_RING_PX = (5, 20)  # the table around an object: this many pixels from its mask (near, far)
FOOTPRINT_MARGIN_M = 0.01  # less this margin: the side wall of a structure stands on the table's edge


@dataclass(frozen=True)
class SegmentOptions:
    plane_threshold_m: float = 0.008
    plane_iterations: int = 200
    plane_max_tilt_deg: float = 25.0  # from "up", when the capture knows its world pose
    min_height_m: float = 0.0022  # washers and plates are 3-4 mm thick
    max_height_m: float = 0.5
    depth_edge_m: float = 0.012  # a depth step (regions are cut where it grows by DEPTH_EDGE_GROWTH)
    chroma_edge: float = 14.0
    min_pixels: int = 150
    min_region_pixels: int = 40
    crease_deg: float = 35.0
    merge_gap_px: int = 3
    merge_distance_m: float = 0.015
    convex_margin_m: float = 0.002
    convex_inner_px: int = 4  # junction convexity sampled this far inside each region
    max_extent_m: float = 0.32  # larger regions are structure (bin walls), not objects
    border_px: int = 2  # a region this close to the image border is cut off by it (0: never)
    support_share: float = 0.5  # of a region on the table's support region, unless on another (0: off)
    top_band_m: float = 0.015
    flat_rms_m: float = 0.0025
    # or this many times the table's own RMS from its plane around the object: a farther camera sees
    # even a flat top as rough as the table there (a stereo sensor's noise grows with the distance)
    flat_noise_factor: float = 1.25
    flat_tilt_deg: float = 15.0  # a top seen from the side is flat when its plane is this level
    flat_max_curvature: float = 10.0  # 1/m: and this little curved (a 15 mm cup's rim lifts 1.1 mm)
    metallic_fraction: float = 0.5
    seed: int = 0
    # x0, y0, z0, x1, y1, z1 (m): an object must have at least half its measured points inside this box,
    # given in the capture's world frame when it has a world pose, else in its table frame
    # (`workspace_frame`); None: no box
    workspace: tuple[float, float, float, float, float, float] | None = None

    def __post_init__(self) -> None:
        all_non_negative(self, ("plane_threshold_m", "min_height_m", "depth_edge_m", "chroma_edge"))
        all_non_negative(
            self, ("merge_distance_m", "convex_margin_m", "top_band_m", "flat_rms_m", "flat_noise_factor")
        )
        all_non_negative(
            self, ("border_px", "merge_gap_px", "convex_inner_px", "min_region_pixels", "flat_max_curvature")
        )
        positive("max_height_m", self.max_height_m)
        positive("max_extent_m", self.max_extent_m)
        at_least("plane_iterations", self.plane_iterations, 1)
        at_least("min_pixels", self.min_pixels, 1)
        for name in ("plane_max_tilt_deg", "crease_deg", "flat_tilt_deg"):
            within(name, getattr(self, name), 0.0, 90.0)
        for name in ("support_share", "metallic_fraction"):
            within(name, getattr(self, name), 0.0, 1.0)
        if self.workspace is not None:
            box = tuple(self.workspace)
            if len(box) != 6:
                raise ValueError(f"workspace must be six numbers x0,y0,z0,x1,y1,z1, not {len(box)}")
            for axis, low, high in zip("xyz", box[:3], box[3:], strict=True):
                if not finite(f"workspace {axis}0", low) < finite(f"workspace {axis}1", high):
                    raise ValueError(f"workspace {axis}0 must be below {axis}1, not {low} >= {high}")


@dataclass
class Segmentation:
    detections: list[Detection]
    table_plane: np.ndarray  # (a, b, c, d), normal towards the camera side
    timing_s: dict[str, float]


@dataclass
class SceneGeometry:
    """What the depth says about a tabletop or bin capture before instances are cut. points : (H, W, 3)
    float camera frame, NaN unknown; valid : (H, W) bool measured; plane : (a, b, c, d) the table, normal
    towards the camera; height : (H, W) float above it; threshold : the height that counts as object;
    above : (H, W) bool object pixels (standing over the table, inside the workspace); beyond : (H, W)
    bool above the plane but not over the table, None without a table region; normals : (H, W, 3);
    steady : (H, W) bool away from depth steps; support : (H, W) bool the table's support region or None;
    inside : (H, W) bool the pixels whose points lie inside the options' workspace box, None without one."""

    points: np.ndarray
    valid: np.ndarray
    plane: np.ndarray
    height: np.ndarray
    threshold: float
    above: np.ndarray
    beyond: np.ndarray | None
    normals: np.ndarray
    steady: np.ndarray
    support: np.ndarray | None
    inside: np.ndarray | None = None


def segment(capture: Capture, options: SegmentOptions = SegmentOptions()) -> Segmentation:
    """The geometric module: instances cut at depth steps, creases and chroma edges (`instance_labels`),
    on the depth sensor's own grid (`on_sensor_grid`)."""
    return on_sensor_grid(capture, lambda sampled: _segment(sampled, options))


def on_sensor_grid(capture: Capture, run: Callable[[Capture], Segmentation]) -> Segmentation:
    """`run` on the capture as its depth sensor measured it: when the depth repeats each reading over a
    block of pixels (registered to a finer colour image, `core.depth_grid`), on one pixel per reading,
    its detections' masks then taken back to the image's grid, so that every pixel-sized rule means
    what it says; else on the capture as it is."""
    grid = depth_grid(capture.depth)
    if grid is None:
        return run(capture)
    result = run(on_depth_grid(capture, grid))
    detections = [
        d if d.mask is None else replace(d, mask=on_image_grid(d.mask, grid)) for d in result.detections
    ]
    return replace(result, detections=detections)


def _segment(capture: Capture, options: SegmentOptions) -> Segmentation:
    clock = StageClock()
    geometry = scene_geometry(capture, options)
    clock.lap("table_plane")
    labels = instance_labels(geometry.points, capture.color, geometry.above, options, geometry.normals)
    clock.lap("instances")
    detections = detections_from_labels(capture, geometry, labels, options, resting_heights(labels, geometry))
    clock.lap("cuboids")
    return Segmentation(detections, geometry.plane, clock.laps)


def scene_geometry(capture: Capture, options: SegmentOptions) -> SceneGeometry:
    """The table plane, heights above it and the pixels that stand on it as objects."""
    points = capture.intrinsics.backproject(capture.depth)
    valid = np.isfinite(capture.depth)
    plane = fit_table_plane(points, valid, capture.T_world_camera, options)
    height = points @ plane[:3] + plane[3]
    smooth = _smoothed(height, valid)
    threshold = max(options.min_height_m, 4.0 * _table_noise(smooth, valid, options))
    above = valid & (smooth > threshold) & (height < options.max_height_m)
    table = valid & (np.abs(smooth) < options.plane_threshold_m)
    # structure beside the table (a robot's base, a shelf) that touches an object must not absorb it:
    # only what stands over the table, or inside the workspace the recording declares, can be an object
    region = table_region(table) if options.support_share else None
    beyond = None  # standing above the table's plane, but not over the table
    if region is not None:
        standing = over_table(points, plane, region)
        # measured above the plane itself, not only in the smoothing's fringe beside a tall object,
        # where the table's own pixels at its seen extent's edge would count as structure beyond it
        beyond = above & ~standing & (height > threshold)
        above &= standing
    if capture.workspace_mask is not None:
        above &= capture.workspace_mask
    inside = None
    if options.workspace is not None:
        box = workspace_box(workspace_frame(plane, capture.T_world_camera), options.workspace)
        inside = box.contains(points.reshape(-1, 3)).reshape(valid.shape)
    return SceneGeometry(
        points,
        valid,
        plane,
        height,
        threshold,
        above,
        beyond,
        _normals(points),
        ~depth_edges(capture.depth, options.depth_edge_m),
        table_support(region),
        inside,
    )


def workspace_frame(plane: np.ndarray, T_world_camera: np.ndarray | None) -> np.ndarray:
    """(4, 4) from the camera frame to the frame a workspace box is given in: the world frame when the
    capture has a world pose `T_world_camera`; else the table frame of the table `plane` (a, b, c, d):
    z up along its normal (towards the camera), the origin on the table straight below the camera, x
    the camera's x (towards the image's right) laid on the table, y = z x x (away from the camera)."""
    if T_world_camera is not None:
        return np.asarray(T_world_camera, dtype=float)
    return table_frame(plane, x_towards=np.array([1.0, 0.0, 0.0]))


def workspace_box(frame: np.ndarray, box: tuple[float, ...]) -> Cuboid:
    """The axis-aligned `box` (x0, y0, z0, x1, y1, z1) of the frame `frame` (4, 4) maps camera-frame
    points into, as a cuboid in the camera frame."""
    low, high = np.asarray(box[:3], dtype=float), np.asarray(box[3:], dtype=float)
    rotation, translation = frame[:3, :3], frame[:3, 3]
    return Cuboid.from_pose_extents(rotation.T, rotation.T @ ((low + high) / 2 - translation), high - low)


def detections_from_labels(
    capture: Capture,
    geometry: SceneGeometry,
    labels: np.ndarray,
    options: SegmentOptions,
    bottoms: dict[int, float] | None = None,
    main_part_share: float = 0.0,
) -> list[Detection]:
    """One detection per instance of `labels` (H, W) int (0 none, i the i-th instance) that stands on
    the table or lies on another object: its gravity-aligned cuboid, flat top and metallic flag.
    `bottoms` gives, for instances resting on another object, the height of their own lower face above
    the table (else the table).
    With `main_part_share`, the cuboid leaves out what an instance's mask brought across a depth step
    from below (`main_parts`); the geometric module's instances are cut at depth steps already."""
    g = geometry
    detections: list[Detection] = []
    for index, window in enumerate(ndimage.find_objects(labels), start=1):
        if window is None:
            continue
        mine = labels[window] == index
        height = g.height[window]
        # geometry from pixels measured above the table (the mask also covers bridged dropouts and the
        # smoothing's fringe); the lower quarter of the object's height is left to the side walls
        measured = mine & g.valid[window] & (height > g.threshold)
        # pixels at a depth step mix the two surfaces (flying pixels): they float behind the object,
        # and its footprint would reach back along the camera's rays
        steady = main_parts(measured & g.steady[window], height, main_part_share, options.depth_edge_m)
        if steady.sum() >= options.min_pixels:
            measured = steady
        if measured.sum() < options.min_pixels:
            continue
        area = mine.sum()
        # an object lying on another is held by it: high on a pile it can show beyond the table's image
        resting = index in (bottoms or {})
        if (
            not resting
            and g.support is not None
            and (mine & g.support[window]).sum() < options.support_share * area
        ):
            continue  # beside the table, not on it: the robot, shelves, the floor
        mask = np.zeros(labels.shape, bool)
        mask[window] = mine
        if (
            g.beyond is not None
            and at_image_border(mask, options.border_px)
            and _reaches(mask, g.beyond, options)
        ):
            continue  # comes into view from beyond the table's edge and over it: the robot's own arm
        workspace = capture.workspace_mask
        if workspace is not None and (mine & workspace[window]).sum() < 0.5 * area:
            continue  # outside the workspace the recording declares
        if g.inside is not None and (measured & g.inside[window]).sum() < 0.5 * measured.sum():
            continue  # outside the workspace box of the options: a bin's wall, a shelf
        top = np.percentile(height[measured], 98)
        measured &= height > 0.25 * top
        detection = _detection(
            str(len(detections)),
            g.points[window][measured],
            height[measured],
            g.normals[window][measured],
            mask,
            g.plane,
            capture,
            options,
            (bottoms or {}).get(index, 0.0),
            table_rms_around(mine, window, g, options),
        )
        if detection is not None:
            detections.append(detection)
    return detections


def main_parts(mask: np.ndarray, height: np.ndarray, share: float, step_m: float) -> np.ndarray:
    """`mask` (H, W) bool less what bled down across a depth step: its connected parts (8-connected)
    under `share` of the largest part's pixels that lie a step below its larger parts where they meet.
    A part's edge facing the larger parts (its pixels within MAIN_PART_EDGE_PX of its nearest to
    them) is compared with the larger parts' pixels nearest to it: lower, in the median, by more than
    `step_m`, it is the object below or behind seen past the mask's edge. A top seen at a grazing
    angle goes on at the height of the face below its edge, and a mug's rim stands above its inside;
    both stay. height : (H, W) float above the table, measured wherever `mask` is; `share` 0 keeps
    all of `mask`."""
    if share <= 0.0 or not mask.any():
        return mask
    parts, _ = ndimage.label(mask, structure=np.ones((3, 3), bool))
    sizes = np.bincount(parts.ravel())[1:]
    is_minor = np.concatenate([[False], sizes < share * sizes.max()])  # per part label
    minor = np.flatnonzero(is_minor)
    if len(minor) == 0:
        return mask
    small = is_minor[parts]
    main = mask & ~small
    # each pixel's nearest main pixel (cv2 labels every zero pixel of its input and the pixels nearest it)
    distance, nearest = cv2.distanceTransformWithLabels(
        (~main).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    height_of = np.zeros(int(nearest.max()) + 1)
    height_of[nearest[main]] = height[main]
    owner, away = parts[small], distance[small]
    closest = np.full(int(minor.max()) + 1, np.inf)
    np.minimum.at(closest, owner, away)
    edge = away <= closest[owner] + MAIN_PART_EDGE_PX
    drop = _grouped_medians(owner[edge], (height_of[nearest[small]] - height[small])[edge], minor)
    is_minor[minor[drop <= step_m]] = False  # those left are the ones dropped
    return mask & ~is_minor[parts]


def _grouped_medians(groups: np.ndarray, values: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """The median of `values` (n,) float in each group of `groups` (n,) int, for `keys` (k,) int sorted
    (each present in `groups`): (k,) float."""
    order = np.lexsort((values, groups))
    groups, values = groups[order], values[order]
    first = np.searchsorted(groups, keys, side="left")
    last = np.searchsorted(groups, keys, side="right") - 1
    return (values[first + (last - first) // 2] + values[last - (last - first) // 2]) / 2


def fit_table_plane(
    points: np.ndarray, valid: np.ndarray, T_world_camera: np.ndarray | None, options: SegmentOptions
) -> np.ndarray:
    """The dominant plane, oriented towards the camera; with a world pose, only near-horizontal planes."""
    sample = points[::4, ::4][valid[::4, ::4]].astype(np.float64)
    if len(sample) < 3:
        raise ValueError("no valid depth to fit a table plane to")
    rng = np.random.default_rng(options.seed)
    triples = sample[rng.integers(0, len(sample), (options.plane_iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    length = np.linalg.norm(normals, axis=1)
    usable = length > 1e-9
    normals = normals[usable] / length[usable, None]
    offsets = -np.einsum("ij,ij->i", normals, triples[usable, 0])
    flip = offsets < 0  # the camera (origin) on the positive side
    normals[flip], offsets[flip] = -normals[flip], -offsets[flip]
    if T_world_camera is not None:
        up = np.asarray(T_world_camera)[2, :3]
        level = normals @ up > np.cos(np.radians(options.plane_max_tilt_deg))
        normals, offsets = normals[level], offsets[level]
    if len(normals) == 0:
        raise ValueError("no table plane found")
    # inliers counted in single precision for every hypothesis (it can only reorder hypotheses whose
    # counts differ by a point or two), the winner's found in double
    distance = sample.astype(np.float32) @ normals.T.astype(np.float32)
    distance += offsets.astype(np.float32)
    np.abs(distance, out=distance)
    best = int(np.argmax(np.count_nonzero(distance < options.plane_threshold_m, axis=0)))
    members = sample[np.abs(sample @ normals[best] + offsets[best]) < options.plane_threshold_m]
    center = members.mean(axis=0)
    normal = np.linalg.svd(members - center, full_matrices=False)[2][2]
    if normal @ normals[best] < 0:
        normal = -normal
    return np.append(normal, -normal @ center)


def depth_edges(depth: np.ndarray, step_m: float) -> np.ndarray:
    """Pixels (H, W) bool whose 3x3 neighbourhood of readings spans more than `step_m` of depth: where a
    sensor mixes a near and a far surface. depth : (H, W) float, NaN missing."""
    known = np.isfinite(depth)
    kernel = np.ones((3, 3), np.uint8)
    high = cv2.dilate(np.where(known, depth, -np.inf).astype(np.float32), kernel)
    low = cv2.erode(np.where(known, depth, np.inf).astype(np.float32), kernel)
    with np.errstate(invalid="ignore", over="ignore"):
        return known & ((high - low) > step_m)


def _smoothed(values: np.ndarray, valid: np.ndarray, size: int = 5) -> np.ndarray:
    """Mean over a size x size window of the valid pixels: depth noise shrinks enough for thin parts."""
    weights = cv2.blur(valid.astype(np.float32), (size, size))
    total = cv2.blur(np.where(valid, values, 0).astype(np.float32), (size, size))
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / weights


def _table_noise(smooth: np.ndarray, valid: np.ndarray, options: SegmentOptions) -> float:
    """Robust spread (1.4826 MAD) of the smoothed height over the table: how flat this sensor sees it."""
    table = smooth[valid & (np.abs(smooth) < options.plane_threshold_m)]
    if table.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(table - np.median(table))))


def instance_labels(
    points: np.ndarray,
    color: np.ndarray,
    above: np.ndarray,
    options: SegmentOptions,
    normals: np.ndarray | None = None,
) -> np.ndarray:
    """Object instances: `above` is cut into surface regions at depth steps, creases and chroma edges;
    regions that meet at a convex edge (the faces of one box) are merged again, regions that meet at a
    concave one (an object against another) are not; cut pixels then rejoin the nearest region, when
    `above` connects them to one.
    `normals` (H, W, 3) are the depth's, when the caller has them (`SceneGeometry.normals`)."""
    # bridge isolated dropouts (dark or shiny pixels) so that they do not break an object apart
    above = cv2.morphologyEx(above.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)
    normals = _normals(points) if normals is None else normals
    cut = _depth_steps(points[..., 2], options) | _creases(normals, options) | _chroma_edges(color, options)
    count, regions = cv2.connectedComponents((above & ~cut).astype(np.uint8), connectivity=4)
    sizes = np.bincount(regions.ravel(), minlength=count)
    regions[(sizes < options.min_region_pixels)[regions]] = 0
    labels = _merge_convex(regions, points, normals, options)
    # cut pixels and dropped small regions rejoin a region they are connected to through `above`;
    # specks with no such path (a sensor's outliers over the bare table) stay no object's
    parts = np.asarray(cv2.connectedComponents(above.astype(np.uint8), connectivity=8)[1], np.intp)
    reached = np.zeros(int(parts.max()) + 1, bool)
    reached[parts[labels > 0]] = True
    missing = above & (labels == 0) & reached[parts]
    if missing.any():
        window = ndimage.find_objects(above.astype(np.uint8))[0]  # holds every labelled pixel
        crop, gaps = labels[window], missing[window]
        _, (rows, cols) = ndimage.distance_transform_edt(crop == 0, return_indices=True)
        crop[gaps] = crop[rows[gaps], cols[gaps]]
    return labels


def _normals(points: np.ndarray) -> np.ndarray:
    """Unit surface normals from the depth image (smoothed), facing the camera; NaN where unknown."""
    valid = np.isfinite(points[..., 2])
    smooth = np.stack([_smoothed(points[..., k], valid, 7) for k in range(3)], axis=-1)
    du = np.zeros_like(smooth)
    dv = np.zeros_like(smooth)
    du[:, 1:-1] = smooth[:, 2:] - smooth[:, :-2]
    dv[1:-1] = smooth[2:] - smooth[:-2]
    return facing_normals(du, dv, smooth)


def _depth_steps(depth: np.ndarray, options: SegmentOptions) -> np.ndarray:
    """Pixels (H, W) bool where depth steps by more than the step size to the previous pixel along a row
    or column; mixed pixels: a reading between its two neighbours (a flying pixel, the sensor's blend of
    a near and a far surface) across which the depth steps by more than that, split in two steps too
    small to cut alone; and the missing readings of a hole up to `EDGE_HOLE_PX` long across which the
    depth steps by more than that (a stereo sensor leaves such holes along an object's edge in front of
    another; the closing that bridges dropouts would join the two sides through them). depth : (H, W)
    float, NaN missing."""
    cut = np.zeros(depth.shape, bool)
    step = _step_size(np.nan_to_num(depth), options)
    with np.errstate(invalid="ignore"):  # pairs with a missing reading are no step
        cut[:, 1:] |= np.abs(np.diff(depth, axis=1)) > step[:, 1:]
        cut[1:, :] |= np.abs(np.diff(depth, axis=0)) > step[1:, :]
        for before, middle, after in (
            (depth[:, :-2], (slice(None), slice(1, -1)), depth[:, 2:]),
            (depth[:-2], (slice(1, -1), slice(None)), depth[2:]),
        ):
            between = (depth[middle] - before) * (after - depth[middle]) > 0
            cut[middle] |= between & (np.abs(after - before) > step[middle])
    for axis in (0, 1):
        cut |= np.moveaxis(_stepped_holes(np.moveaxis(depth, axis, 1), options), 1, axis)
    return cut


def _step_size(depth: np.ndarray, options: SegmentOptions) -> np.ndarray:
    """The depth difference (same shape as `depth`, metres) beyond which two readings at `depth` are
    a step: `depth_edge_m`, grown by `DEPTH_EDGE_GROWTH` per metre."""
    return options.depth_edge_m + DEPTH_EDGE_GROWTH * depth


def _stepped_holes(depth: np.ndarray, options: SegmentOptions) -> np.ndarray:
    """The missing readings (H, W) bool of each run along a row, at most `EDGE_HOLE_PX` long, between
    two readings that differ by more than the step size at the nearer one. depth : (H, W) float, NaN
    missing."""
    valid = np.isfinite(depth)
    r, after = np.nonzero(valid[:, 1:] & ~valid[:, :-1])  # readings that end a run of missing ones
    after += 1
    before = np.full(len(r), -1)  # the reading that starts the run, when it is short enough
    for length in range(1, EDGE_HOLE_PX + 1):
        column = after - 1 - length
        starts = (before < 0) & (column >= 0) & valid[r, np.maximum(column, 0)]
        before[starts] = column[starts]
    found = before >= 0
    r, before, after = r[found], before[found], after[found]
    ends = depth[r, before], depth[r, after]
    stepped = np.abs(ends[1] - ends[0]) > _step_size(np.minimum(*ends), options)
    r, before, after = r[stepped], before[stepped], after[stepped]
    holes = np.zeros(depth.shape, bool)
    for offset in range(1, EDGE_HOLE_PX + 1):
        inside = before + offset < after
        holes[r[inside], before[inside] + offset] = True
    return holes


def _creases(normals: np.ndarray, options: SegmentOptions) -> np.ndarray:
    """Pixels whose normal turns by more than the crease angle over two pixels."""
    limit = np.cos(np.radians(options.crease_deg))
    cut = np.zeros(normals.shape[:2], bool)
    with np.errstate(invalid="ignore"):
        cut[:, 2:] |= np.einsum("hwk,hwk->hw", normals[:, 2:], normals[:, :-2]) < limit
        cut[2:] |= np.einsum("hwk,hwk->hw", normals[2:], normals[:-2]) < limit
    return cut


def _chroma_edges(color: np.ndarray, options: SegmentOptions) -> np.ndarray:
    """Edges of hue and saturation (Lab a, b), blind to shading and to stripes of one colour."""
    lab = cv2.cvtColor(color, cv2.COLOR_RGB2LAB).astype(np.float32)
    chroma = np.zeros(color.shape[:2], np.float32)
    for channel in (1, 2):
        gx = cv2.Sobel(lab[..., channel], cv2.CV_32F, 1, 0, ksize=3) / 8
        gy = cv2.Sobel(lab[..., channel], cv2.CV_32F, 0, 1, ksize=3) / 8
        chroma = np.maximum(chroma, np.hypot(gx, gy))
    return chroma > options.chroma_edge


def _merge_convex(
    regions: np.ndarray, points: np.ndarray, normals: np.ndarray, options: SegmentOptions
) -> np.ndarray:
    """Union of neighbouring regions whose junction is convex, when they touch in 3-D across the cut.

    LCCP's criterion, (n_a - n_b) . (x_a - x_b) > `convex_margin_m`, must hold twice: for the two
    regions' centroids and mean normals, and where they meet: for each pixel pair `merge_gap_px` apart
    across the junction, a point and normal `convex_inner_px` further inside each region (beyond the
    normals' smoothing and the mixed pixels at a depth step), the median over the junction. An object
    in front of another, or leaning on it, meets it in a concave or occluding junction, even where the
    regions as wholes look convex (a box before a lying can); on real depth the junction alone can look
    convex where the wholes do not. A pair with too few samples (a thin side face or edge band) is
    judged on its centroids alone, and its smaller region then joins one neighbour at most, its most
    convex, so that a sliver cannot bridge two objects. regions : (H, W) int, 0 none; points,
    normals : (H, W, 3)."""
    present = np.bincount(regions.ravel()) > 0
    regions = (np.cumsum(present) - 1)[regions]  # numbered 0, 1, ... without gaps, in the same order
    count = int(regions.max()) + 1
    if count <= 2:
        return regions.astype(np.int32)
    known = np.isfinite(points[..., 2]) & np.isfinite(normals[..., 0])
    height, width = regions.shape
    gap, inner = options.merge_gap_px, options.convex_inner_px
    pair_keys, local = [], []
    for dr, dc in ((0, gap), (gap, 0), (gap, gap), (gap, -gap)):
        # pixel pairs (r, c) in region a and (r + dr, c + dc) in another region b
        c_lo, c_hi = max(0, -dc), width - max(0, dc)
        a_grid = regions[: height - dr, c_lo:c_hi]
        b_grid = regions[dr:, c_lo + dc : c_hi + dc]
        rows, cols = np.nonzero((a_grid > 0) & (b_grid > 0) & (a_grid != b_grid))
        cols = cols + c_lo
        r_b, c_b = rows + dr, cols + dc
        with np.errstate(invalid="ignore"):
            close = np.linalg.norm(points[rows, cols] - points[r_b, c_b], axis=-1) < options.merge_distance_m
        rows, cols, r_b, c_b = rows[close], cols[close], r_b[close], c_b[close]
        a, b = regions[rows, cols], regions[r_b, c_b]
        step_r, step_c = np.sign(dr), np.sign(dc)
        r_ia, c_ia = rows - inner * step_r, cols - inner * step_c  # inside a, away from b
        r_ib, c_ib = r_b + inner * step_r, c_b + inner * step_c  # inside b, away from a
        in_image = (r_ia >= 0) & (c_ia >= 0) & (c_ia < width) & (r_ib < height) & (c_ib >= 0) & (c_ib < width)
        ia = (np.clip(r_ia, 0, height - 1), np.clip(c_ia, 0, width - 1))
        ib = (np.clip(r_ib, 0, height - 1), np.clip(c_ib, 0, width - 1))
        sampled = in_image & (regions[ia] == a) & (regions[ib] == b) & known[ia] & known[ib]
        with np.errstate(invalid="ignore"):
            junction = np.einsum("nk,nk->n", normals[ia] - normals[ib], points[ia] - points[ib])
        value = np.where(sampled, junction, np.nan)
        pair_keys.append(np.minimum(a, b) * count + np.maximum(a, b))
        local.append(value)
    keys, values = np.concatenate(pair_keys), np.concatenate(local)
    flat = regions.ravel()
    seen = known.ravel() & (flat > 0)
    owners = flat[seen]
    weights = np.maximum(np.bincount(owners, minlength=count).astype(float)[:, None], 1)
    seen_points, seen_normals = points.reshape(-1, 3)[seen], normals.reshape(-1, 3)[seen]
    centroid = np.stack([np.bincount(owners, seen_points[:, k], count) for k in range(3)], 1) / weights
    normal: np.ndarray = np.stack([np.bincount(owners, seen_normals[:, k], count) for k in range(3)], 1)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    parent = list(range(count))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    order = np.argsort(keys, kind="stable")
    keys, values = keys[order], values[order]
    unique, starts = np.unique(keys, return_index=True)
    attach: dict[int, tuple[float, int]] = {}  # a thin region's most convex neighbour
    for key, samples in zip(unique.tolist(), np.split(values, starts[1:]) if keys.size else [], strict=True):
        a, b = divmod(key, count)
        samples = samples[np.isfinite(samples)]
        convexity = float((normal[a] - normal[b]) @ (centroid[a] - centroid[b]))
        if convexity <= options.convex_margin_m:
            continue
        if samples.size >= MIN_JUNCTION_SAMPLES:
            if np.median(samples) > options.convex_margin_m:
                parent[root(a)] = root(b)
            continue
        # too thin to sample: the smaller region joins one neighbour at most, so that a sliver (a side
        # face, an edge band) cannot bridge two objects that do not meet convexly themselves
        small, large = (a, b) if weights[a, 0] <= weights[b, 0] else (b, a)
        if convexity > attach.get(small, (-np.inf, 0))[0]:
            attach[small] = (convexity, large)
    for small, (_, large) in attach.items():
        parent[root(small)] = root(large)
    roots = np.array([root(i) for i in range(count)])
    roots[0] = 0
    _, merged = np.unique(roots, return_inverse=True)
    return merged[regions].astype(np.int32)


def _detection(
    object_id: str,
    points: np.ndarray,
    heights: np.ndarray,
    normals: np.ndarray,
    mask: np.ndarray,
    plane: np.ndarray,
    capture: Capture,
    options: SegmentOptions,
    bottom: float = 0.0,
    table_rms_m: float = 0.0,
) -> Detection | None:
    """The detection of one instance from its measured points (n, 3), their heights (n,) above the
    table and normals (n, 3): a cuboid turned with its upper part's footprint, from `bottom` (the
    table, or the top of the object it rests on) up to its top. `table_rms_m`: how rough the sensor
    sees the table around it (`table_rms_around`)."""
    normal = plane[:3]
    u, v = plane_basis(normal)
    flat = np.column_stack([points @ u, points @ v]).astype(np.float32)
    keep = _without_strays(flat)
    flat = flat[keep]
    top = float(np.percentile(heights, 98))
    upper = flat[heights[keep] > YAW_SHARE * top]
    (_, _), (_, _), angle = cv2.minAreaRect(upper if len(upper) >= MIN_TOP_POINTS else flat)
    theta = np.radians(angle)
    along = flat @ np.array([np.cos(theta), np.sin(theta)])
    across = flat @ np.array([-np.sin(theta), np.cos(theta)])
    width, depth = float(np.ptp(along)), float(np.ptp(across))
    if max(width, depth) > options.max_extent_m or top < options.min_height_m:
        return None
    mid_a, mid_b = (along.max() + along.min()) / 2, (across.max() + across.min()) / 2
    cu = mid_a * np.cos(theta) - mid_b * np.sin(theta)
    cv_ = mid_a * np.sin(theta) + mid_b * np.cos(theta)
    axis_a = np.cos(theta) * u + np.sin(theta) * v
    axis_b = np.cross(normal, axis_a)
    origin = -plane[3] * normal  # the point of the table plane nearest the camera origin
    bottom = min(bottom, top - options.min_height_m)
    center = origin + cu * u + cv_ * v + normal * ((top + bottom) / 2)
    rotation = np.column_stack([axis_a, axis_b, normal])
    cuboid = Cuboid.from_pose_extents(rotation, center, np.array([width, depth, top - bottom]))
    metallic = False
    if capture.metallic_mask is not None:
        metallic = bool((capture.metallic_mask & mask).sum() >= options.metallic_fraction * mask.sum())
    return Detection(
        object_id=object_id,
        class_name="unknown",
        cuboid=cuboid,
        metallic=metallic,
        mask=mask,
        top_flat=_flat_top(points, heights, normals, top, normal, options, table_rms_m),
        truncated=at_image_border(mask, options.border_px),
    )


def table_region(table: np.ndarray, part_share: float = TABLE_PART_SHARE) -> np.ndarray | None:
    """The table's seen region (H, W) bool: the connected (8-neighbour) regions of table-plane pixels
    `table` (H, W) bool at least `part_share` of the largest one's size (the table seen between and
    beyond the objects on it, not specks of noise); None when there are none."""
    count, components, stats, _ = cv2.connectedComponentsWithStats(table.astype(np.uint8), connectivity=8)
    if count < 2:
        return None
    areas = stats[1:, cv2.CC_STAT_AREA]
    parts = np.flatnonzero(areas >= part_share * areas.max()) + 1
    return np.isin(components, parts)


def over_table(points: np.ndarray, plane: np.ndarray, region: np.ndarray | None) -> np.ndarray:
    """Pixels (H, W) bool whose point, dropped straight down onto the table `plane` (a, b, c, d), lands
    inside the table's extent: the convex hull, in the plane, of the table's pixels `region` (H, W)
    bool (`table_region`; None: everywhere). An object standing on the table does; a robot's base
    or a shelf beside it, however high, does not. points : (H, W, 3) float, NaN unknown."""
    if region is None:
        return np.ones(points.shape[:2], bool)
    u, v = plane_basis(plane[:3])
    # each pixel's cell along the table, in cells of FOOTPRINT_CELL_M: (H, W) each, NaN unknown
    col = np.floor((points @ u) / FOOTPRINT_CELL_M)
    row = np.floor((points @ v) / FOOTPRINT_CELL_M)
    known = np.isfinite(col) & np.isfinite(row)
    on_table = region & known
    table_cols, table_rows = col[on_table], row[on_table]
    low_col, low_row = table_cols.min(), table_rows.min()
    width = int(table_cols.max() - low_col) + 1
    height = int(table_rows.max() - low_row) + 1
    seen = np.zeros((height, width), bool)
    seen[(table_rows - low_row).astype(int), (table_cols - low_col).astype(int)] = True
    hull = np.zeros((height, width), np.uint8)
    cv2.fillConvexPoly(hull, cv2.convexHull(row_extremes(seen)), 1)
    margin = round(FOOTPRINT_MARGIN_M / FOOTPRINT_CELL_M)
    eroded = cv2.erode(hull, np.ones((2 * margin + 1, 2 * margin + 1), np.uint8), borderValue=0)
    extent = (eroded if eroded.any() else hull).astype(bool)  # a sliver of table keeps its whole extent
    with np.errstate(invalid="ignore"):
        cols, rows = col - low_col, row - low_row
        inside = known & (cols >= 0) & (rows >= 0) & (cols < width) & (rows < height)
    return inside & extent[np.where(inside, rows, 0).astype(int), np.where(inside, cols, 0).astype(int)]


def table_support(region: np.ndarray | None) -> np.ndarray | None:
    """The table's support region (H, W) bool: the convex hull, in the image, of the table's pixels
    `region` (H, W) bool (`table_region`; None: no table seen, no support region). Objects standing
    on the table lie inside it; the robot's own parts, shelves and the floor beside the table do not."""
    if region is None:
        return None
    support = np.zeros(region.shape, np.uint8)
    cv2.fillConvexPoly(support, cv2.convexHull(row_extremes(region)), 1)
    return support.astype(bool)


def row_extremes(mask: np.ndarray) -> np.ndarray:
    """The first and last true pixel of each row of `mask` (H, W) bool, as (n, 2) int32 (column, row):
    the points whose convex hull is the whole mask's (every vertex of the hull is one of them)."""
    rows = np.flatnonzero(mask.any(axis=1))
    first = mask[rows].argmax(axis=1)
    last = mask.shape[1] - 1 - mask[rows, ::-1].argmax(axis=1)
    return np.concatenate([np.column_stack([first, rows]), np.column_stack([last, rows])]).astype(np.int32)


def _reaches(mask: np.ndarray, beyond: np.ndarray, options: SegmentOptions) -> bool:
    """Whether the region (H, W) bool goes on, across a gap of at most `merge_gap_px`, into at least
    `min_region_pixels` of `beyond` (H, W) bool: what stands above the table's plane outside the
    table's extent. An object on the table lies within the table's extent however the frame cuts it."""
    size = 2 * options.merge_gap_px + 1
    grown = cv2.dilate(mask.astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool)
    return int((grown & beyond).sum()) >= options.min_region_pixels


def at_image_border(mask: np.ndarray, border_px: int) -> bool:
    """Whether the region reaches within `border_px` of the image border, so that the camera sees only
    part of it: structure running out of view (a monitor, a keyboard, the table's edge) or an object
    the frame cuts, whose cuboid is only the part seen."""
    if border_px <= 0:
        return False
    b = border_px
    return bool(mask[:b].any() or mask[-b:].any() or mask[:, :b].any() or mask[:, -b:].any())


def _without_strays(flat: np.ndarray) -> np.ndarray:
    """Which footprint points (n, 2) lie inside the bulk, (n,) bool (flying pixels at depth edges
    stretch the rectangle)."""
    distance = np.linalg.norm(flat - np.median(flat, axis=0), axis=1)
    spread = np.median(np.abs(distance - np.median(distance)))
    return distance <= np.median(distance) + 4.0 * 1.4826 * spread + 1e-3


def _flat_top(
    points: np.ndarray,
    heights: np.ndarray,
    normals: np.ndarray,
    top: float,
    normal: np.ndarray,
    options: SegmentOptions,
    table_rms_m: float = 0.0,
) -> bool:
    """The surface within `top_band_m` of the top fits a plane to `rms_m`, the larger of `flat_rms_m`
    and `flat_noise_factor` times `table_rms_m` (how rough the sensor sees the table around the
    object, `table_rms_around`); or, seen from the side, where that band also holds the upper strip of
    the side faces, the points facing up (surface normal within `flat_tilt_deg` of the table's) at the
    top's own height (within 3 `rms_m` of the band's commonest height) fit a level plane to `rms_m` and
    curve by at most `flat_max_curvature` (a can lying on its side has a level strip along its top,
    curved across).

    points : (n, 3) float, heights : (n,) float above the table, normals : (n, 3) float surface normals
    (NaN unknown), normal : (3,) the table's."""
    rms_m = max(options.flat_rms_m, options.flat_noise_factor * table_rms_m)
    in_band = heights > top - options.top_band_m
    band = points[in_band]
    if len(band) < MIN_TOP_POINTS:
        return False
    if _plane_rms(band)[0] < rms_m:
        return True
    counts, edges = np.histogram(
        heights[in_band], bins=np.arange(top - options.top_band_m, top + 0.0021, 0.002)
    )
    mode = (edges[np.argmax(counts)] + edges[np.argmax(counts) + 1]) / 2
    with np.errstate(invalid="ignore"):
        facing_up = normals[in_band] @ normal > np.cos(np.radians(options.flat_tilt_deg))
    near = facing_up & (np.abs(heights[in_band] - mode) < 3 * rms_m)
    level, level_heights = band[near], heights[in_band][near]
    if len(level) < MIN_TOP_POINTS:
        return False
    rms, fitted = _plane_rms(level)
    if rms >= rms_m or abs(fitted @ normal) < np.cos(np.radians(options.flat_tilt_deg)):
        return False
    return _top_curvature(level, level_heights, normal) <= options.flat_max_curvature


def table_rms_around(
    mask: np.ndarray, window: tuple[slice, slice], geometry: SceneGeometry, options: SegmentOptions
) -> float:
    """The RMS distance from their own plane of the table's points in a ring around an instance,
    TABLE_RING_PX[0] to TABLE_RING_PX[1] pixels from its `mask` (h, w) bool, which covers `window`
    (its rows and columns in the image): the sensor's noise on a flat surface at the object's range.
    0 when too few table points lie there."""
    near, far = TABLE_RING_PX
    height, width = geometry.valid.shape
    rows, cols = window
    r0, r1 = max(int(rows.start) - far, 0), min(int(rows.stop) + far, height)
    c0, c1 = max(int(cols.start) - far, 0), min(int(cols.stop) + far, width)
    crop = np.zeros((r1 - r0, c1 - c0), np.uint8)
    crop[rows.start - r0 : rows.stop - r0, cols.start - c0 : cols.stop - c0] = mask
    ring = cv2.dilate(crop, np.ones((2 * far + 1,) * 2, np.uint8)) > cv2.dilate(
        crop, np.ones((2 * near + 1,) * 2, np.uint8)
    )
    table = ring & geometry.valid[r0:r1, c0:c1]
    with np.errstate(invalid="ignore"):
        table &= np.abs(geometry.height[r0:r1, c0:c1]) < options.plane_threshold_m
    points = geometry.points[r0:r1, c0:c1][table]
    return _plane_rms(points)[0] if len(points) >= MIN_TOP_POINTS else 0.0


def _top_curvature(points: np.ndarray, heights: np.ndarray, normal: np.ndarray) -> float:
    """The largest principal curvature (1/m) of a quadratic height field fitted to a top's points
    (n, 3) with their heights (n,) above the table plane of unit `normal`: about 0 for a flat top, 1/r
    for a can of radius r lying on its side."""
    u, v = plane_basis(normal)
    x, y = (points - points.mean(axis=0)) @ u, (points - points.mean(axis=0)) @ v
    design = np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)])
    (a, b, c, *_), *_ = np.linalg.lstsq(design, heights - heights.mean(), rcond=None)
    hessian = np.array([[2 * a, b], [b, 2 * c]])
    return float(np.abs(np.linalg.eigvalsh(hessian)).max())


def _plane_rms(points: np.ndarray) -> tuple[float, np.ndarray]:
    """RMS distance of `points` (n, 3) to their least-squares plane, and its unit normal (3,)."""
    centered = points - points.mean(axis=0)
    _, singular, vt = np.linalg.svd(centered, full_matrices=False)
    return float(singular[2] / np.sqrt(len(points))), vt[2]


def resting_heights(labels: np.ndarray, geometry: SceneGeometry) -> dict[int, float]:
    """For instances lying on another object, the height above the table of their lower face.

    The table's plane is cut into cells of FOOTPRINT_CELL_M; an instance's footprint is the cells of its
    points, its ring the cells within RESTING_RING_CELLS of it outside it. Of the ring's cells where the
    depth measures anything (the rest is hidden behind the instance), an instance resting on another sees
    more than RESTING_SHARE covered by other instances' points at least RESTING_GAP_M below its own lowest
    points (an object on the table sees the table there, or neighbours); its lower face is then at their
    median height. Only instances whose tops reach no more than RESTING_TOP_M above those lowest points
    count as ground: a mug's walls stand higher than its inside all around it, and the inside rests on
    nothing. An instance resting on a smaller object sees the table around it instead: it rests too when
    other instances' points lie in its ring that low and its own points within RESTING_RING_CELLS of the
    seen table all stand more than RESTING_EDGE_M above it (5th percentile; an object on the table reaches
    down to it there, where its side is seen), when its side is seen at all (its points span more than
    RESTING_EDGE_M in height: seen from straight above, only its top is); its lower face is then at the
    lower of their median height and its own lowest points. labels : (H, W) int, 0 none, i the i-th
    instance."""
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
    ring_kernel = np.ones((2 * RESTING_RING_CELLS + 1,) * 2, np.uint8)
    beside_table = cv2.dilate(table, ring_kernel).astype(bool)[cells[:, 0], cells[:, 1]]
    bottoms: dict[int, float] = {}
    # each instance's points, and the other instances' points by footprint column, found once: every
    # instance then visits only the points within its ring's bounding box
    rows = np.flatnonzero(objects)
    by_owner = rows[np.argsort(owners[rows], kind="stable")]
    present, starts, counts = np.unique(owners[by_owner], return_index=True, return_counts=True)
    if len(present) == 0:
        return {}
    by_column = rows[np.argsort(cells[rows, 0], kind="stable")]
    columns = cells[by_column, 0]
    tops = np.zeros(int(present.max()) + 1)
    for index, start, count in zip(present, starts, counts, strict=True):
        tops[index] = np.percentile(heights[by_owner[start : start + count]], 98)
    for index, start, count in zip(present, starts, counts, strict=True):
        mine = by_owner[start : start + count]
        footprint = np.zeros(shape, np.uint8)
        footprint[cells[mine, 0], cells[mine, 1]] = 1
        ring = cv2.dilate(footprint, ring_kernel).astype(bool) & ~footprint.astype(bool)
        lowest = float(np.percentile(heights[mine], 5))
        low = cells[mine].min(axis=0) - RESTING_RING_CELLS
        high = cells[mine].max(axis=0) + RESTING_RING_CELLS
        near = by_column[np.searchsorted(columns, low[0]) : np.searchsorted(columns, high[0], side="right")]
        near = near[(cells[near, 1] >= low[1]) & (cells[near, 1] <= high[1])]
        in_ring = ring[cells[near, 0], cells[near, 1]]
        below = near[(owners[near] != index) & in_ring & (heights[near] < lowest - RESTING_GAP_M)]
        below = below[tops[owners[below]] < lowest + RESTING_TOP_M]  # not the walls around a cavity
        if len(below) == 0:
            continue
        carried = np.zeros(shape, bool)
        carried[cells[below, 0], cells[below, 1]] = True
        if carried.sum() > RESTING_SHARE * (ring & observed).sum():
            bottoms[int(index)] = float(np.median(heights[below]))
            continue
        edge = mine[beside_table[mine]]
        side_seen = tops[index] - lowest > RESTING_EDGE_M
        if side_seen and len(edge) >= MIN_EDGE_POINTS and np.percentile(heights[edge], 5) > RESTING_EDGE_M:
            bottoms[int(index)] = min(float(np.median(heights[below])), lowest)
    return bottoms
