"""PCD and PLY readers and writers, checked against Open3D's own files and hand-made LZF streams."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from graspctl.core.pointcloud import PointCloud
from graspctl.errors import InputError
from graspctl.io.pointcloud_files import lzf_decompress, read_pcd, read_ply, write_pcd, write_ply


@pytest.fixture
def cloud() -> PointCloud:
    rng = np.random.default_rng(3)
    points = rng.normal(size=(500, 3)).astype(np.float32)
    normals = points / np.linalg.norm(points, axis=1, keepdims=True)
    colors = rng.integers(0, 256, (500, 3)).astype(np.uint8)
    return PointCloud(
        points, colors=colors, normals=normals, fields={"intensity": rng.random(500).astype(np.float32)}
    )


@pytest.mark.parametrize("data", ["ascii", "binary", "binary_compressed"])
def test_pcd_round_trip(tmp_path, cloud, data):
    write_pcd(tmp_path / "c.pcd", cloud, data=data)
    back = read_pcd(tmp_path / "c.pcd")
    assert np.allclose(back.points, cloud.points, atol=1e-6)
    assert np.array_equal(back.colors, cloud.colors)
    assert np.allclose(back.normals, cloud.normals, atol=1e-6)
    assert np.allclose(back.fields["intensity"], cloud.fields["intensity"], atol=1e-6)


@pytest.mark.parametrize("compressed", [False, True])
def test_reads_pcd_written_by_open3d(tmp_path, cloud, compressed):
    """Open3D's binary_compressed files use real LZF back references, unlike our literal-only writer."""
    path = str(tmp_path / "o3d.pcd")
    o3d.io.write_point_cloud(path, cloud.to_open3d(), write_ascii=False, compressed=compressed)
    back = read_pcd(path)
    assert np.allclose(back.points, cloud.points, atol=1e-6)
    assert np.abs(back.colors.astype(int) - cloud.colors.astype(int)).max() <= 1
    assert np.allclose(back.normals, cloud.normals, atol=1e-6)


def test_open3d_reads_our_pcd(tmp_path, cloud):
    write_pcd(tmp_path / "c.pcd", cloud, data="binary_compressed")
    theirs = o3d.io.read_point_cloud(str(tmp_path / "c.pcd"))
    assert np.allclose(np.asarray(theirs.points), cloud.points, atol=1e-6)


def test_lzf_back_reference_and_overlap():
    # literal "ab", then a back reference of length 6 at distance 2 (overlapping copy): "abababab"
    stream = bytes([1]) + b"ab" + bytes([(4 << 5) | 0, 1])
    assert lzf_decompress(stream, 8) == b"abababab"
    with pytest.raises(ValueError):
        lzf_decompress(bytes([(4 << 5), 9]), 6)


@pytest.mark.parametrize("binary", [True, False])
def test_ply_round_trip_and_open3d_agreement(tmp_path, cloud, binary):
    write_ply(tmp_path / "c.ply", cloud, binary=binary)
    back = read_ply(tmp_path / "c.ply")
    assert np.allclose(back.points, cloud.points, atol=1e-6)
    assert np.array_equal(back.colors, cloud.colors)
    theirs = o3d.io.read_point_cloud(str(tmp_path / "c.ply"))
    assert np.allclose(np.asarray(theirs.points), cloud.points, atol=1e-6)
    o3d.io.write_point_cloud(str(tmp_path / "o3d.ply"), cloud.to_open3d(), write_ascii=not binary)
    assert np.allclose(read_ply(tmp_path / "o3d.ply").normals, cloud.normals, atol=1e-6)


def test_truncated_and_wrong_files_name_the_file(tmp_path, cloud):
    write_pcd(tmp_path / "c.pcd", cloud, data="binary")
    data = (tmp_path / "c.pcd").read_bytes()
    (tmp_path / "cut.pcd").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="truncated") as err:
        read_pcd(tmp_path / "cut.pcd")
    assert "cut.pcd" in str(err.value)
    (tmp_path / "text.ply").write_text("hello\n")
    with pytest.raises(InputError, match="not a PLY file"):
        read_ply(tmp_path / "text.ply")


def test_an_organised_cloud_is_a_capture_with_its_own_intrinsics(tmp_path, captures):
    """A capture saved as an organised PCD (one point per pixel, NaN where the depth has none) reads
    back as a capture: the same depth and colour, and the camera's intrinsics fitted from the points."""
    from graspctl.core.pointcloud import PointCloud
    from graspctl.io.organized_cloud import capture_from_organized
    from graspctl.io.pointcloud_files import write_pcd
    from graspctl.io.sources import describe, open_captures

    capture = captures[0]
    points = capture.intrinsics.backproject(capture.depth).reshape(-1, 3).astype(np.float32)
    cloud = PointCloud(points, colors=capture.color.reshape(-1, 3))
    path = tmp_path / "frame.pcd"
    write_pcd(path, cloud, grid=(capture.intrinsics.width, capture.intrinsics.height))
    (read,) = list(open_captures(path).captures())
    assert read.id == "frame"
    assert np.array_equal(np.isnan(read.depth), np.isnan(capture.depth))
    assert np.allclose(read.depth[~np.isnan(read.depth)], capture.depth[~np.isnan(capture.depth)], atol=1e-6)
    assert np.array_equal(read.color, capture.color)
    for name in ("fx", "fy", "cx", "cy"):
        assert getattr(read.intrinsics, name) == pytest.approx(getattr(capture.intrinsics, name), abs=0.01)
    summary = describe(path).point_clouds[0]
    assert summary["valid_points"] == int(np.isfinite(capture.depth).sum())
    assert all(np.isfinite(summary["bounds_min"])) and all(np.isfinite(summary["bounds_max"]))
    scattered = PointCloud(np.random.default_rng(0).random((capture.depth.size, 3)).astype(np.float32) + 0.5)
    write_pcd(tmp_path / "noise.pcd", scattered, grid=(capture.intrinsics.width, capture.intrinsics.height))
    with pytest.raises(InputError, match="miss a pinhole camera"):
        capture_from_organized(tmp_path / "noise.pcd")
