"""One entry point for every input: detect the format of a path and open it.

Capture sources (folders, bags, MCAP, dataset layouts) yield `Capture`s; point-cloud inputs (PCD, PLY,
three-view sets) yield clouds. `describe` gives the summary `graspctl inspect` prints.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from graspctl.core.depth_grid import depth_grid
from graspctl.core.pointcloud import PointCloud
from graspctl.errors import InputError
from graspctl.io.bag_source import BagOptions, BagSource
from graspctl.io.dataset import DATASET_FILE, DatasetSource, is_dataset
from graspctl.io.datasets.arc2017 import ArcBinSource, is_arc_bin
from graspctl.io.datasets.dexnet import DexNetSource, is_dexnet
from graspctl.io.datasets.graspnet1b import GraspNet1BillionSource, is_graspnet1b
from graspctl.io.datasets.graspnet6dof import GraspNetSource, is_graspnet_file
from graspctl.io.datasets.ycb_video import YcbVideoSource, is_ycb_video
from graspctl.io.folder import FolderSource, is_capture_folder
from graspctl.io.organized_cloud import OrganizedCloudSource, is_organized_pcd
from graspctl.io.pointcloud_files import read_pcd, read_pcd_header, read_ply
from graspctl.io.source_base import CaptureSource, every_capture
from graspctl.io.threeview import find_sets, read_three_view


@dataclass
class SourceSummary:
    """What a source holds; `to_dict` is the `inspect --json` output."""

    path: str
    format: str
    topics: list[dict] = field(default_factory=list)
    captures: int | None = None
    unpaired: dict | None = None
    resolution: list[int] | None = None
    intrinsics: dict | None = None
    depth_range_m: list[float] | None = None
    # image pixels one depth reading covers along x and y in the first capture (`core.depth_grid`):
    # 1, 1 on the sensor's own grid, more when the depth is registered to a finer colour image
    depth_pitch: list[float] | None = None
    world_pose: bool = False
    labels: bool = False
    labelled_objects: int = 0
    point_clouds: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def is_bag(path: Path) -> bool:
    return (path.is_file() and path.suffix in (".bag", ".mcap")) or (
        path.is_dir() and (path / "metadata.yaml").exists()
    )


def open_captures(path: str | Path, bag_options: BagOptions | None = None) -> CaptureSource:
    """The capture source at `path`, or InputError when it is missing or of unknown format."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if is_bag(path):
        return BagSource(path, bag_options)
    if is_dataset(path):
        return DatasetSource(path, open_captures)
    for test, kind in (
        (is_capture_folder, FolderSource),
        (is_ycb_video, YcbVideoSource),
        (is_arc_bin, ArcBinSource),
        (is_dexnet, DexNetSource),
        (is_graspnet1b, GraspNet1BillionSource),
    ):
        if test(path):
            return kind(path)
    if is_graspnet_file(path) or (path.is_dir() and any(is_graspnet_file(p) for p in path.glob("*.npy"))):
        return GraspNetSource(path)
    if is_organized_pcd(path) or (
        path.is_dir() and not find_sets(path) and any(is_organized_pcd(p) for p in path.glob("*.pcd"))
    ):
        return OrganizedCloudSource(path)
    if path.suffix in (".pcd", ".ply") or (path.is_dir() and find_sets(path)):
        raise InputError(path, "holds unorganised point clouds, not RGB-D captures")
    raise InputError(
        path, "unknown format (expected a capture folder, .bag, ROS 2 bag folder, .mcap or a known dataset)"
    )


def open_dataset(path: str | Path) -> DatasetSource:
    """The labelled dataset (`dataset.json` and its captures) at `path`."""
    path = Path(path)
    if not is_dataset(path):
        raise InputError(path, f"not a labelled dataset (no {DATASET_FILE})")
    return DatasetSource(path, open_captures)


def describe(path: str | Path, bag_options: BagOptions | None = None) -> SourceSummary:
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file or folder")
    if path.is_file() and path.suffix in (".pcd", ".ply"):
        return _describe_cloud_file(path)
    if path.is_dir() and (sets := find_sets(path)):
        return _describe_three_view(path, sets)
    with open_captures(path, bag_options) as source:
        return _describe_captures(source)


def _describe_captures(source: CaptureSource) -> SourceSummary:
    summary = SourceSummary(path=str(source.path), format=source.format)
    if isinstance(source, BagSource):
        summary.topics = [{"name": t.name, "type": t.msgtype, "count": t.count} for t in source.topics]
        clouds = [t for t in source.topics if t.msgtype == "sensor_msgs/msg/PointCloud2"]
        for cloud in source.point_clouds() if clouds else []:
            summary.point_clouds.append(
                {"frame_id": cloud.frame_id, "points": len(cloud), "fields": _cloud_fields(cloud)}
            )
        organised = source.organised_cloud_topic() if not source.image_topics() else None
        if organised is not None:
            summary.notes.append(f"captures from the organised point clouds of {organised}")
        else:
            try:
                choice = source.choose_topics()
            except InputError as err:
                if not summary.point_clouds:
                    raise
                summary.captures = 0
                summary.notes.append(err.problem)
                return summary
            summary.notes.append(f"colour {choice.color}, depth {choice.depth}, info {choice.info}")
    count, low, high = 0, float("inf"), float("-inf")
    for capture in every_capture(source):
        if count == 0:
            summary.resolution = [capture.intrinsics.width, capture.intrinsics.height]
            summary.intrinsics = capture.intrinsics.to_dict()
            grid = depth_grid(capture.depth)
            summary.depth_pitch = [1.0, 1.0] if grid is None else [grid.pitch_x, grid.pitch_y]
        count += 1
        if (span := capture.depth_range()) is not None:
            low, high = min(low, span[0]), max(high, span[1])
        summary.world_pose |= capture.T_world_camera is not None
        if capture.labels is not None:
            summary.labels = True
            summary.labelled_objects += len(capture.labels.objects)
    summary.captures = count
    if count and low <= high:
        summary.depth_range_m = [low, high]
    if isinstance(source, BagSource):
        stats = source.pairing
        summary.unpaired = {"color": stats.unpaired_color, "depth": stats.unpaired_depth}
    if count == 0:
        raise InputError(source.path, "empty: no captures")
    return summary


def _describe_cloud_file(path: Path) -> SourceSummary:
    if path.suffix == ".pcd":
        header = read_pcd_header(path)
        cloud = read_pcd(path)
        info = {
            "points": len(cloud),
            "fields": list(header.fields),
            "data": header.data,
            "width": header.width,
            "height": header.height,
        }
        fmt = "pcd"
    else:
        cloud = read_ply(path)
        info = {"points": len(cloud), "fields": _cloud_fields(cloud)}
        fmt = "ply"
    finite = cloud.points[np.isfinite(cloud.points).all(axis=1)]  # organised clouds mark invalid points NaN
    info["valid_points"] = len(finite)
    info["bounds_min"] = finite.min(axis=0).tolist() if len(finite) else None
    info["bounds_max"] = finite.max(axis=0).tolist() if len(finite) else None
    return SourceSummary(path=str(path), format=fmt, point_clouds=[info | {"name": path.name}])


def _describe_three_view(path: Path, names: list[str]) -> SourceSummary:
    summary = SourceSummary(path=str(path), format="three-view")
    for name in names:
        views = read_three_view(path, name, headers_only=True)
        summary.point_clouds.append(
            {"name": name, "views": [len(v) for v in views.views], "reference_view": views.reference_view}
        )
    return summary


def _cloud_fields(cloud: PointCloud) -> list[str]:
    names = ["x", "y", "z"]
    if cloud.colors is not None:
        names.append("rgb")
    if cloud.normals is not None:
        names += ["nx", "ny", "nz"]
    return names + list(cloud.fields)
