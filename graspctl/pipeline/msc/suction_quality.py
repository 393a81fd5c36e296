"""An analytic single-cup suction quality from depth alone, in the role Dex-Net's suction model plays
in the multi-cup paper's comparison: for a cup centred at a pixel, the seal (how flat the ring the cup's
lip would touch is), the approach (how close the ring's normal is to straight down) and the distance
to the nearest depth edge (where the region the cup sits on ends). Depth cannot tell two touching
objects of one height apart, which is the weakness the paper shows.

The sensor's own noise is measured on the table (or bin floor) of each capture and discounted: a ring
on a flat surface seen from 1 m by a stereo sensor is millimetres from its plane and neighbouring
pixels differ by several millimetres, which would otherwise read as an uneven seal and as edges
everywhere (`TableNoise`)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.pipeline.msc.surfaces import up_in_camera


@dataclass(frozen=True)
class QualityOptions:
    stride: int = 4  # quality is computed on every stride-th pixel
    ring_points: int = 16
    seal_scale_m: float = 0.0015  # a ring this far (RMS) from its plane scores exp(-1)
    edge_jump_m: float = 0.008  # neighbouring depths further apart than this are an edge
    edge_margin: float = 2.0  # full marks from this many cup radii away from an edge
    floor_margin_m: float = 0.01  # the bin floor or table (the deepest dominant plane) and this much above it
    noise_jump_quantile: float = 0.999  # an edge steps beyond this quantile of the table's own steps
    use_instance_mask: bool = False  # cups only where the capture's instance mask has an object
    objects_only: bool = True  # cups only on the objects standing on the table (`object_region`)


@dataclass
class QualityMap:
    """Quality (h, w) on every stride-th pixel, with the approach normal (h, w, 3: the mean ring-plane
    normal of the cell and its neighbours; NaN where the cell's ring has no full depth) and centre
    points (h, w, 3) there."""

    quality: np.ndarray
    normals: np.ndarray
    points: np.ndarray
    stride: int


@dataclass(frozen=True)
class TableNoise:
    """The sensor's noise where the scene is known to be flat, the table or bin floor, per metre of
    depth squared (stereo error grows with z squared): the RMS of a cup's ring from its own plane
    (`ring_rms_per_m2`) and the `noise_jump_quantile` of neighbouring pixels' depth differences
    (`jump_per_m2`). Zero for a capture without a table: no noise is discounted."""

    ring_rms_per_m2: float = 0.0
    jump_per_m2: float = 0.0


def suction_quality(
    depth: np.ndarray,
    intrinsics: CameraIntrinsics,
    radius_m: float,
    T_world_camera: np.ndarray | None,
    options: QualityOptions,
    region: np.ndarray | None = None,
) -> QualityMap:
    """The quality map for cups of `radius_m`; "down" is the world's when the capture knows its pose;
    outside `region` (H, W bool, a workspace or foreground mask) the quality is zero."""
    stride = options.stride
    up = up_in_camera(T_world_camera)
    rows, cols = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride]
    z = depth[rows, cols].astype(float)
    valid = np.isfinite(z)
    # the cup's ring, drawn in the image at the centre's depth
    angles = np.arange(options.ring_points) * 2 * np.pi / options.ring_points
    reach_x = intrinsics.fx * radius_m / np.where(valid, z, 1.0)
    reach_y = intrinsics.fy * radius_m / np.where(valid, z, 1.0)
    ring_c = np.round(cols[..., None] + reach_x[..., None] * np.cos(angles)).astype(np.int64)
    ring_r = np.round(rows[..., None] + reach_y[..., None] * np.sin(angles)).astype(np.int64)
    inside = (ring_c >= 0) & (ring_c < depth.shape[1]) & (ring_r >= 0) & (ring_r < depth.shape[0])
    ring_z = np.full(ring_c.shape, np.nan)
    ring_z[inside] = depth[ring_r[inside], ring_c[inside]]
    ring = np.stack(
        [
            (ring_c - intrinsics.cx) / intrinsics.fx * ring_z,
            (ring_r - intrinsics.cy) / intrinsics.fy * ring_z,
            ring_z,
        ],
        axis=-1,
    )
    complete = valid & np.isfinite(ring_z).all(axis=-1)
    filled = np.where(complete[..., None, None], ring, 0.0)
    centred = filled - filled.mean(axis=-2, keepdims=True)
    # the ring's plane: smallest eigenvector of its scatter, batched
    scatter = np.einsum("...ki,...kj->...ij", centred, centred)
    _, vectors = np.linalg.eigh(scatter + np.eye(3) * 1e-12)
    normal = vectors[..., :, 0]
    centre = np.stack(
        [(cols - intrinsics.cx) / intrinsics.fx * z, (rows - intrinsics.cy) / intrinsics.fy * z, z], -1
    )
    normal = np.where((np.einsum("...i,...i->...", normal, centre) > 0)[..., None], -normal, normal)
    spread_sq = np.mean(np.einsum("...ki,...i->...k", centred, normal) ** 2, axis=-1)
    floor = floor_mask(depth, intrinsics, T_world_camera, options.floor_margin_m)
    noise = TableNoise()
    if floor is not None:
        on_floor = np.zeros(ring_c.shape, bool)
        on_floor[inside] = floor[ring_r[inside], ring_c[inside]]
        ring_on_floor = complete & on_floor.all(axis=-1)
        noise = table_noise(depth, floor, spread_sq[ring_on_floor], z[ring_on_floor], options)
    # the surface's own unevenness: what the ring's spread has beyond the sensor's noise at its depth
    uneven_sq = np.maximum(spread_sq - (noise.ring_rms_per_m2 * np.where(valid, z, 0.0) ** 2) ** 2, 0.0)
    seal = np.exp(-uneven_sq / options.seal_scale_m**2)
    # the approach: the mean of the ring normals of the cell and its 8 neighbours (one ring's normal
    # tilts with the noise on its 16 points; on a flat patch the neighbours' tilts average out)
    summed = cv2.blur(np.where(complete[..., None], normal, 0.0).astype(np.float32), (3, 3))
    length = np.linalg.norm(summed, axis=-1, keepdims=True)
    normal = np.where(length > 1e-9, summed / np.maximum(length, 1e-9), normal).astype(float)
    alignment = np.clip(normal @ up, 0.0, 1.0)
    edge = edge_distance_m(depth, intrinsics, options.edge_jump_m, noise.jump_per_m2)[rows, cols]
    margin = np.clip(edge / (options.edge_margin * radius_m), 0.0, 1.0)
    quality = np.where(complete, seal * alignment * margin, 0.0)
    if floor is not None:
        quality[floor[rows, cols]] = 0.0
    if region is not None:
        quality[~region[rows, cols]] = 0.0
    return QualityMap(quality, np.where(complete[..., None], normal, np.nan), centre, stride)


def floor_mask(
    depth: np.ndarray, intrinsics: CameraIntrinsics, T_world_camera: np.ndarray | None, margin_m: float
) -> np.ndarray | None:
    """Pixels on the supporting plane (bin floor or table) or within `margin_m` above it, when the
    dominant plane is one that nearly everything stands in front of; None otherwise. Depth-only
    planners would otherwise pick the floor, the flattest surface in view."""
    from graspctl.pipeline.segmentation import SegmentOptions, fit_table_plane

    points = intrinsics.backproject(depth)
    valid = np.isfinite(depth)
    try:
        plane = fit_table_plane(points, valid, T_world_camera, SegmentOptions())
    except ValueError:
        return None
    height = np.where(valid, points @ plane[:3] + plane[3], np.inf)
    if np.mean(height[valid] < -margin_m) > 0.05:
        return None
    return height < margin_m


def table_noise(
    depth: np.ndarray,
    floor: np.ndarray,
    ring_spread_sq: np.ndarray,
    ring_z: np.ndarray,
    options: QualityOptions,
) -> TableNoise:
    """The sensor's noise on the floor: the median of the squared ring spreads (n,) of rings lying
    wholly on it at depths (n,), and the quantile of its neighbouring pixels' depth differences, each
    per z squared. `depth` (H, W), `floor` (H, W) bool."""
    if len(ring_z) == 0:
        return TableNoise()
    ring_rms = float(np.sqrt(np.median(ring_spread_sq / ring_z**4)))
    jumps: list[np.ndarray] = []
    for first, second in ((np.s_[1:, :], np.s_[:-1, :]), (np.s_[:, 1:], np.s_[:, :-1])):  # rows, columns
        both = floor[first] & floor[second]  # floor pixels have depth
        a, b = depth[first][both], depth[second][both]
        jumps.append(np.abs(a - b) / np.minimum(a, b) ** 2)
    steps = np.concatenate(jumps)
    jump = float(np.quantile(steps, options.noise_jump_quantile)) if steps.size else 0.0
    return TableNoise(ring_rms, jump)


def edge_distance_m(
    depth: np.ndarray, intrinsics: CameraIntrinsics, jump_m: float, noise_jump_per_m2: float = 0.0
) -> np.ndarray:
    """Distance (metres, at each pixel's depth) to the nearest depth discontinuity or missing depth: a
    step between neighbours larger than `jump_m` and than the sensor's own jumps at that depth
    (`noise_jump_per_m2` z^2)."""
    filled = np.nan_to_num(depth, nan=0.0)
    limit = np.maximum(jump_m, noise_jump_per_m2 * filled**2)
    jump = np.zeros(depth.shape, dtype=bool)
    jump[:, 1:] |= np.abs(np.diff(filled, axis=1)) > np.fmin(limit[:, 1:], limit[:, :-1])
    jump[1:, :] |= np.abs(np.diff(filled, axis=0)) > np.fmin(limit[1:, :], limit[:-1, :])
    jump |= ~np.isfinite(depth)
    pixels = cv2.distanceTransform((~jump).astype(np.uint8), cv2.DIST_L2, 3)
    return pixels * filled / intrinsics.fx


def workspace(capture: Capture, options: QualityOptions) -> np.ndarray | None:
    """The region cups may go, within the capture's declared workspace when it has one: the objects
    of the capture's instance mask when asked for (Dex-Net's segmask input), else with `objects_only`
    the objects standing on the table (`object_region`), else everywhere."""
    region = capture.workspace_mask
    objects = None
    if options.use_instance_mask and capture.instance_mask is not None:
        objects = capture.instance_mask > 0
    elif options.objects_only:
        objects = object_region(capture)
    if objects is None:
        return region
    return objects if region is None else region & objects


def object_region(capture: Capture) -> np.ndarray | None:
    """(H, W) bool: the masks of the objects `segment` finds standing on the table, less those the
    image border cuts (the camera sees only part of them: the robot's own hardware coming into view,
    a shelf beside the table), or None when it finds no table. Depth alone cannot tell an object from
    a monitor or a robot's base behind the table, which are often the flattest things in view."""
    from graspctl.pipeline.segmentation import segment

    try:
        found = segment(capture)
    except ValueError:
        return None
    region = np.zeros(capture.depth.shape, bool)
    for detection in found.detections:
        if detection.mask is not None and not detection.truncated:
            region |= detection.mask
    return region
