"""Magnetic grasps for thin metallic objects (section III-C, Fig. 8).

The material mask is checked against the depth image: each metallic region keeps only the pixels
whose height agrees with the region's own surface, must stand above its surroundings, and its outline
is filled (metal seen head-on often has no depth). The magnet goes to the region's centroid, moved onto
the metal when the centroid falls in a hole (a washer) or outside a bent shape (scissors).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from graspctl.core.camera import CameraIntrinsics

MIN_REGION_PX = 30
RING_INNER_PX = 3
RING_OUTER_PX = 10
SURFACE_BAND_M = 0.01


@dataclass
class MetalRegion:
    """One refined metallic region: its pixels, thickness above the surroundings, 3-D size, and the
    magnet point (pixel and camera-frame point) with the in-plane principal direction."""

    mask: np.ndarray
    thickness_m: float
    size_m: float
    pixel: tuple[int, int]  # (column, row)
    point: np.ndarray
    direction: np.ndarray


def metal_regions(
    metallic_mask: np.ndarray,
    points: np.ndarray,
    intrinsics: CameraIntrinsics,
    up: np.ndarray,
    min_margin_m: float,
) -> list[MetalRegion]:
    mask = cv2.morphologyEx(metallic_mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    count, labels = cv2.connectedComponents(mask)
    heights = points @ up
    valid = np.isfinite(heights)
    regions = []
    for label in range(1, count):
        region = labels == label
        if region.sum() < MIN_REGION_PX:
            continue
        found = _refine(region, metallic_mask, heights, valid, points, intrinsics, up, min_margin_m)
        if found is not None:
            regions.append(found)
    return regions


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    return cv2.dilate(mask.astype(np.uint8), kernel) > 0


def _refine(
    region: np.ndarray,
    metallic_mask: np.ndarray,
    heights: np.ndarray,
    valid: np.ndarray,
    points: np.ndarray,
    intrinsics: CameraIntrinsics,
    up: np.ndarray,
    min_margin_m: float,
) -> MetalRegion | None:
    ring = _dilate(region, RING_OUTER_PX) & ~_dilate(region, RING_INNER_PX) & valid & ~metallic_mask
    surface = region & valid
    if ring.sum() < 10 or surface.sum() < 5:
        return None
    ground = float(np.median(heights[ring]))
    level = float(np.median(heights[surface]))
    keep = region & (~valid | (np.abs(heights - level) < SURFACE_BAND_M))  # depth agrees with the region
    contours, _ = cv2.findContours(keep.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return None
    outline = max(contours, key=cv2.contourArea)
    filled = np.zeros(region.shape, np.uint8)
    cv2.drawContours(filled, [outline], -1, 1, thickness=-1)
    metal = (filled > 0) & keep
    rows, cols = np.nonzero(metal)
    if len(rows) < MIN_REGION_PX:
        return None
    depth = float(np.median(points[..., 2][metal & valid])) if np.any(metal & valid) else None
    if depth is None:
        return None
    margin_px = max(1.0, min_margin_m * intrinsics.fx / depth)
    interior = cv2.distanceTransform(np.pad(metal.astype(np.uint8), 1), cv2.DIST_L2, 5)[1:-1, 1:-1]
    centre = np.array([cols.mean(), rows.mean()])
    candidates = np.argwhere(interior >= margin_px)  # (row, column)
    if len(candidates) == 0:
        candidates = np.argwhere(interior >= interior.max())
    nearest = candidates[np.argmin(np.sum((candidates[:, ::-1] - centre) ** 2, axis=1))]
    row, col = int(nearest[0]), int(nearest[1])
    ray = np.array([(col - intrinsics.cx) / intrinsics.fx, (row - intrinsics.cy) / intrinsics.fy, 1.0])
    point = ray * (level / float(ray @ up))  # on the region's surface level, even without depth there
    rays = np.stack(
        [(cols - intrinsics.cx) / intrinsics.fx, (rows - intrinsics.cy) / intrinsics.fy, np.ones(len(cols))],
        1,
    )
    spread = rays * (level / (rays @ up))[:, None]
    flat = spread - np.outer(spread @ up, up)
    flat -= flat.mean(axis=0)
    _, _, vt = np.linalg.svd(flat, full_matrices=False)
    direction = vt[0] - (vt[0] @ up) * up
    along = flat @ vt[0]
    across = flat @ vt[1]
    size = float(max(np.ptp(along), np.ptp(across)))
    return MetalRegion(
        mask=metal,
        thickness_m=max(0.0, level - ground),
        size_m=size,
        pixel=(col, row),
        point=point,
        direction=direction / np.linalg.norm(direction),
    )
