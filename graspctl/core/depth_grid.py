"""The depth sensor's own pixel grid inside a capture's image grid.

Depth registered to a finer colour image (a RealSense's aligned depth at 1280x720 from 848x480, an
Azure Kinect's transformed depth, ARC 2017's frames) repeats each reading over the colour pixels it
covers: 1.4-2 pixels each way. Every pixel-sized rule of a stage (a 3x3 window, a region's pixel count)
then means less than it says. `depth_grid` recognises the repetition from the readings alone, and
`on_depth_grid` gives the capture on the sensor's grid, one pixel per reading, so that a stage runs as
on the sensor's own resolution; `on_image_grid` takes its masks back to the image's.

Recognising repetition, along each image axis: where the surface is steep, a sensor's consecutive
readings differ, while readings repeated over blocks stay equal within a block. Of the pixel pairs
(x, x + 1) whose outer neighbours each differ from them by more than `STEEP_M` (x - 1 from x, x + 2
from x + 1), the share with equal readings is 0.03-0.28 on the real captures of `shared/data` at
their own grid (6-DoF GraspNet, YCB-Video, GraspNet-1Billion, Dex-Net), 0.20-0.30 on synthetic ones
(independent noise, disparity steps), 0.50-0.64 on ARC 2017 (registered to its colour camera) and 1.00
on readings repeated over regular blocks. Above `REPEAT_SHARE` the readings repeat, and
with E(k) the share of all pairs k apart that are equal, block-mates add (1 - 1/p) of the pairs to
E(1) alone: the pitch is p = (1 - E(2)) / (1 - E(1)), both counted over pairs inside runs of four
known pixels. It is exact for blocks of 2 and up to about 10 % high for blocks of 1.5 where
the sensor's own readings repeat often (smooth real depth, an oblique view's columns): a reading in ten
then falls between two sampled centres.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture

MIN_PITCH = 1.2  # readings repeated over fewer pixels on average are taken as one per pixel
MAX_PITCH = 4.0
STEEP_M = 0.001  # a pair's outer neighbours differ from it by more than this: the surface is steep there
REPEAT_SHARE = 0.45  # of such pairs, at least this share equal: the readings repeat over blocks
MIN_STEEP_PAIRS = 100  # fewer steep pairs tell nothing
PITCH_STEP = 0.25  # a pitch this near a multiple of this step is that multiple (registration's factors
SNAP_TOLERANCE = 0.05  # are ratios of image sizes, 1280/640 or 720/480; the estimate's error is a few %)


class CoarseGrid(NamedTuple):
    """A depth sensor's grid along one image axis, coarser than the image's and registered to it."""

    centres: np.ndarray  # (m,) int: the image pixel at each coarse pixel's centre
    owners: np.ndarray  # (count,) int: the coarse pixel each image pixel lies in


def coarse_grid(count: int, pitch_px: float) -> CoarseGrid:
    """Along one image axis of `count` pixels, the grid `pitch_px` times coarser: registration splats
    each reading over the image pixels it covers (nearest neighbour)."""
    owners = np.floor((np.arange(count) + 0.5) / pitch_px).astype(int)
    coarse = np.arange(owners[-1] + 1)
    centres = np.clip(np.round((coarse + 0.5) * pitch_px - 0.5), 0, count - 1).astype(int)
    return CoarseGrid(centres, owners)


class DepthGrid(NamedTuple):
    """The depth sensor's grid in the image: its pitch (image pixels per reading) along the image's
    columns (x) and rows (y), and the coarse grid along each."""

    pitch_x: float
    pitch_y: float
    cols: CoarseGrid
    rows: CoarseGrid


def repetition_pitch(depth: np.ndarray, axis: int) -> float:
    """How many pixels along `axis` (1: along rows, x; 0: along columns, y) each reading of the depth
    (H, W) float, NaN missing, covers: 1 when the readings are the sensor's own (see the module's
    description)."""
    lines = depth if axis == 1 else depth.T
    before, first, second, after = lines[:, :-3], lines[:, 1:-2], lines[:, 2:-1], lines[:, 3:]
    finite = np.isfinite(lines)
    known = finite[:, :-3] & finite[:, 1:-2] & finite[:, 2:-1] & finite[:, 3:]
    with np.errstate(invalid="ignore"):
        steep = known & (np.abs(first - before) > STEEP_M) & (np.abs(after - second) > STEEP_M)
    if steep.sum() < MIN_STEEP_PAIRS or (first[steep] == second[steep]).mean() < REPEAT_SHARE:
        return 1.0
    lag_1 = (first[known] == second[known]).mean()
    lag_2 = (before[known] == second[known]).mean()
    if lag_1 >= 1.0:
        return MAX_PITCH
    pitch = float((1 - lag_2) / (1 - lag_1))
    snapped = round(pitch / PITCH_STEP) * PITCH_STEP
    if abs(pitch - snapped) <= SNAP_TOLERANCE:
        pitch = snapped
    return 1.0 if pitch < MIN_PITCH else min(pitch, MAX_PITCH)


def depth_grid(depth: np.ndarray) -> DepthGrid | None:
    """The sensor's grid of a depth image (H, W) float, NaN missing, whose readings repeat over blocks
    of pixels; None when they are one per pixel."""
    pitch_x, pitch_y = repetition_pitch(depth, 1), repetition_pitch(depth, 0)
    if pitch_x == 1.0 and pitch_y == 1.0:
        return None
    height, width = depth.shape
    return DepthGrid(pitch_x, pitch_y, coarse_grid(width, pitch_x), coarse_grid(height, pitch_y))


def on_depth_grid(capture: Capture, grid: DepthGrid) -> Capture:
    """The capture at the pixels at the centres of the sensor's readings: every image and mask sampled
    there, the intrinsics scaled to match (the labels are 3-D and stay)."""
    i = capture.intrinsics
    intrinsics = CameraIntrinsics.from_focal(
        len(grid.cols.centres),
        len(grid.rows.centres),
        i.fx / grid.pitch_x,
        i.fy / grid.pitch_y,
        (i.cx + 0.5) / grid.pitch_x - 0.5,
        (i.cy + 0.5) / grid.pitch_y - 0.5,
    )

    def sampled(image: np.ndarray | None) -> np.ndarray | None:
        return None if image is None else at_reading_centres(image, grid)

    return replace(
        capture,
        color=at_reading_centres(capture.color, grid),
        depth=at_reading_centres(capture.depth, grid),
        intrinsics=intrinsics,
        metallic_mask=sampled(capture.metallic_mask),
        instance_mask=sampled(capture.instance_mask),
        workspace_mask=sampled(capture.workspace_mask),
    )


def at_reading_centres(image: np.ndarray, grid: DepthGrid) -> np.ndarray:
    """An image or mask (H, W, ...) on the image's grid at the centres of the sensor's readings (h, w,
    ...)."""
    return np.ascontiguousarray(image[np.ix_(grid.rows.centres, grid.cols.centres)])


def on_image_grid(mask: np.ndarray, grid: DepthGrid) -> np.ndarray:
    """A mask (h, w) on the sensor's grid back on the image's: each pixel takes its reading's value."""
    return mask[np.ix_(grid.rows.owners, grid.cols.owners)]
