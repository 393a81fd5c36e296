"""Organised point clouds (a PCD file with HEIGHT > 1, as depth cameras' drivers save them) as RGB-D
captures: the image grid is the cloud's, depth is each point's z (NaN where the point is invalid), the
colour its packed rgb (grey without one), and the pinhole intrinsics are fitted to the points
themselves: column = fx x / z + cx and row = fy y / z + cy, by least squares over the valid points."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.pointcloud import PointCloud
from graspctl.errors import InputError
from graspctl.io.names import check_name
from graspctl.io.pointcloud_files import read_pcd, read_pcd_header
from graspctl.io.source_base import FileFrameSource

MIN_FIT_POINTS = 100  # fewer valid points cannot pin down four intrinsics
MAX_FIT_RESIDUAL_PX = 1.0  # a cloud whose points miss the fitted pinhole by more is not a camera's image
GREY = 128


def is_organized_pcd(path: Path) -> bool:
    if not (path.is_file() and path.suffix == ".pcd"):
        return False
    try:
        header = read_pcd_header(path)
    except InputError:
        return False
    return header.height > 1 and header.width * header.height == header.points


def fit_intrinsics(points: np.ndarray) -> tuple[CameraIntrinsics, float]:
    """The pinhole camera (and its RMS reprojection error in pixels) of an organised cloud.

    points : (H, W, 3) float camera-frame points, NaN (or z <= 0) where invalid.
    """
    height, width = points.shape[:2]
    rows, cols = np.indices((height, width), dtype=np.float64)
    x, y, z = (points[..., k].astype(np.float64) for k in range(3))
    valid = np.isfinite(x) & np.isfinite(y) & np.isfinite(z) & (z > 0)
    if valid.sum() < MIN_FIT_POINTS:
        raise ValueError(f"only {int(valid.sum())} valid points; the intrinsics need {MIN_FIT_POINTS}")
    u, v = x[valid] / z[valid], y[valid] / z[valid]
    (fx, cx), res_u, *_ = np.linalg.lstsq(np.column_stack([u, np.ones_like(u)]), cols[valid], rcond=None)
    (fy, cy), res_v, *_ = np.linalg.lstsq(np.column_stack([v, np.ones_like(v)]), rows[valid], rcond=None)
    if fx <= 0 or fy <= 0:
        raise ValueError("the points do not lie on a camera's rays (negative focal length)")
    rms = float(np.sqrt((np.sum(res_u) + np.sum(res_v)) / (2 * valid.sum()))) if len(res_u) else 0.0
    return CameraIntrinsics.from_focal(width, height, float(fx), float(fy), float(cx), float(cy)), rms


def capture_from_cloud(
    cloud: PointCloud, capture_id: str, stamp_ns: int, index: int, source: Path
) -> Capture:
    """The RGB-D capture an organised cloud (`cloud.grid` set) is: depth its z, colour its rgb (grey
    without one), the intrinsics fitted to its points. Raises InputError naming `source` for a cloud
    that is not organised or whose points are not one camera's rays."""
    if cloud.grid is None:
        raise InputError(source, f"not an organised cloud (one row of {len(cloud)} points)")
    width, height = cloud.grid
    points = cloud.points.reshape(height, width, 3)
    try:
        intrinsics, rms = fit_intrinsics(points)
    except ValueError as err:
        raise InputError(source, str(err)) from None
    if rms > MAX_FIT_RESIDUAL_PX:
        raise InputError(source, f"the points miss a pinhole camera by {rms:.1f} px RMS; not a depth image")
    depth = points[..., 2].astype(np.float32)
    depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
    if cloud.colors is not None:
        color = np.ascontiguousarray(cloud.colors.reshape(height, width, 3))
    else:
        color = np.full((height, width, 3), GREY, np.uint8)
    return Capture(
        id=capture_id,
        stamp_ns=stamp_ns,
        color=color,
        depth=depth,
        intrinsics=intrinsics,
        source_path=str(source),
        source_index=index,
    )


def capture_from_organized(path: str | Path, index: int = 0) -> Capture:
    path = Path(path)
    header = read_pcd_header(path)
    if header.height < 2 or header.width * header.height != header.points:
        raise InputError(
            path, f"not an organised cloud ({header.width}x{header.height}, {header.points} points)"
        )
    return capture_from_cloud(read_pcd(path), check_name(path.stem, path), index, index, path)


class OrganizedCloudSource(FileFrameSource):
    """One organised PCD file, or every organised PCD file of a folder, as captures."""

    format = "organised-pcd"

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.files = (
            [self.path]
            if self.path.is_file()
            else sorted(p for p in self.path.glob("*.pcd") if is_organized_pcd(p))
        )

    def frames(self) -> list[tuple[str, Callable[[], Capture]]]:
        return [
            (path.stem, partial(capture_from_organized, path, index)) for index, path in enumerate(self.files)
        ]
