"""Readers on the real files of ../shared/data, checked against the figures its README measured."""

from __future__ import annotations

import numpy as np
import pytest

from graspctl.core.transforms import is_rigid, transform_points
from graspctl.io.bag_source import BagSource
from graspctl.io.datasets.graspnet6dof import load_scene
from graspctl.io.pointcloud_files import read_pcd, read_pcd_header
from graspctl.io.sources import open_captures
from graspctl.io.threeview import find_sets, read_three_view
from tests.conftest import shared_data

THREE_VIEW_POINTS = {
    "mug": (114248, 114820, 107944),
    "cereals_box": (111730, 108584, 101180),
    "banana": (116360, 118851, 111870),
    "coffee_jar": (115615, 116198, 109803),
    "realsense_box": (115186, 116880, 109827),
    "toilet_paper_roll": (113886, 115954, 109785),
}


def test_three_view_sets_match_their_headers_and_have_rigid_transforms():
    folder = shared_data("sorour-3view")
    assert find_sets(folder) == sorted(THREE_VIEW_POINTS)
    for name, counts in THREE_VIEW_POINTS.items():
        views = read_three_view(folder, name)
        assert tuple(len(v) for v in views.views) == counts
        for i, view in enumerate(views.views):
            header = read_pcd_header(folder / f"{name}_{i}.pcd")
            assert header.points == header.width == len(view) and header.data == "ascii"
            assert view.points[:, 2].min() >= 0.30 and view.points[:, 2].max() <= 0.65
        assert all(is_rigid(t, tol=1e-3) for t in views.T_ref_view)
        assert views.reference_view == (2 if name == "realsense_box" else 1)


def test_three_view_transforms_align_view_one_to_view_zero():
    """README: registered view 1 lies about 2 mm from registered view 0 (median nearest neighbour)."""
    from scipy.spatial import cKDTree

    views = read_three_view(shared_data("sorour-3view"), "mug")
    v0 = transform_points(views.T_ref_view[0], views.views[0].points[::4].astype(float))
    v1 = transform_points(views.T_ref_view[1], views.views[1].points[::4].astype(float))
    distance, _ = cKDTree(v0).query(v1)
    assert 0.001 < np.median(distance) < 0.003


def test_mug_view_is_mostly_a_table_plane_at_0446m():
    import open3d as o3d

    cloud = read_pcd(shared_data("sorour-3view", "mug_1.pcd"))
    o3d.utility.random.seed(1)
    plane, inliers = cloud.to_open3d().segment_plane(0.005, 3, 200)
    assert len(inliers) / len(cloud) > 0.9
    normal = np.asarray(plane[:3]) * np.sign(plane[2])
    assert normal[2] > 0.9
    assert abs(plane[3]) / np.linalg.norm(plane[:3]) == pytest.approx(0.446, abs=0.01)


def test_ros1_bag_pointclouds_with_padding_and_extra_fields():
    with BagSource(shared_data("bags", "test.bag")) as bag:
        topics = {t.name: (t.msgtype, t.count) for t in bag.topics}
        assert topics["/luminar_pointcloud"] == ("sensor_msgs/msg/PointCloud2", 5)
        assert topics["/base_scan"] == ("sensor_msgs/msg/LaserScan", 5)
        clouds = list(bag.point_clouds("/luminar_pointcloud"))
    assert len(clouds) == 5
    assert all(35707 <= len(c) <= 36457 for c in clouds)
    assert min(len(c) for c in clouds) == 35707 and max(len(c) for c in clouds) == 36457
    first = clouds[0]
    assert first.frame_id == "luminar_lidar"
    assert set(first.fields) == {"intensity", "time_sec", "time_nsec", "laser_id"}
    assert first.fields["laser_id"].dtype == np.uint16
    assert set(np.unique(np.concatenate([c.fields["laser_id"] for c in clouds]))) <= {0, 1}
    low, high = (
        first.points.min(axis=0),
        first.points.max(axis=0),
    )  # README: x -200..193, y 4.5..251, z -17..6.5
    assert np.allclose(low, [-200.4, 4.55, -17.0], atol=0.1) and np.allclose(
        high, [193.0, 250.8, 6.45], atol=0.1
    )
    assert 0 <= first.fields["intensity"].min() <= first.fields["intensity"].max() <= 2.0
    assert np.median(np.linalg.norm(first.points, axis=1)) == pytest.approx(56, abs=0.5)
    assert first.stamp_ns // 10**9 == 1583971570


def test_ycb_video_frame_depth_intrinsics_and_labelled_poses():
    captures = list(open_captures(shared_data("ycb-video")).captures())
    assert len(captures) == 1
    frame = captures[0]
    valid = np.isfinite(frame.depth)
    assert valid.mean() == pytest.approx(0.90, abs=0.005)
    assert frame.depth_range() == pytest.approx((0.495, 1.569), abs=0.001)
    assert np.nanmedian(frame.depth) == pytest.approx(0.631, abs=0.002)
    assert frame.intrinsics.fx == pytest.approx(1066.778, abs=1e-3)
    assert frame.intrinsics.cy == pytest.approx(241.3109, abs=1e-4)
    labels = frame.labels
    assert [o.class_name for o in labels.objects] == ["009_gelatin_box", "025_mug", "061_foam_brick"]
    assert np.allclose(labels.objects[0].pose[:3, 3], [-0.031, -0.008, 0.593], atol=0.001)
    expected_on_mask = {"009_gelatin_box": 0.97, "025_mug": 0.70, "061_foam_brick": 0.98}
    source = open_captures(shared_data("ycb-video"))
    for obj in labels.objects:
        model = source.model_points(obj.class_name)
        pixels = np.rint(frame.intrinsics.project(transform_points(obj.pose, model))).astype(int)
        inside = (pixels[:, 0] >= 0) & (pixels[:, 0] < 640) & (pixels[:, 1] >= 0) & (pixels[:, 1] < 480)
        on_mask = frame.instance_mask[pixels[inside, 1], pixels[inside, 0]] == obj.instance_id
        assert on_mask.mean() >= expected_on_mask[obj.class_name], obj.class_name
        assert obj.cuboid.contains(transform_points(obj.pose, model), tol=1e-6).all()


def test_arc_bin_views():
    source = open_captures(shared_data("arc2017-bin"))
    views = list(source.captures())
    assert [v.id for v in views] == ["input-0", "input-1"]
    assert [round(float(np.isfinite(v.depth).mean()), 3) for v in views] == [0.625, 0.736]
    assert np.nanmedian(views[0].depth) == pytest.approx(0.784, abs=0.002)
    assert np.nanmedian(views[1].depth) == pytest.approx(0.572, abs=0.002)
    assert views[0].intrinsics.fx == pytest.approx(619.871, abs=1e-3)
    assert views[1].intrinsics.cy == pytest.approx(247.691, abs=1e-3)
    assert np.allclose(views[0].T_world_camera[:3, 3], [1.318, 0.196, 0.453], atol=1e-3)
    assert np.allclose(views[1].T_world_camera[:3, 3], [0.537, 0.188, 0.280], atol=1e-3)
    background = source.background(0)
    assert background.id == "background-0" and background.depth.shape == (480, 640)


def test_dexnet_clutter_depth_mask_and_camera_pose():
    views = list(open_captures(shared_data("dexnet-clutter")).captures())
    assert len(views) == 2
    first = views[0]
    assert first.depth.shape == (480, 640) and np.isfinite(first.depth).all()
    assert first.depth_range() == pytest.approx((0.538, 0.817), abs=0.001)
    assert np.median(first.depth) == pytest.approx(0.727, abs=0.002)
    assert [round(float((v.instance_mask > 0).mean()), 3) for v in views] == pytest.approx(
        [0.048, 0.054], abs=0.001
    )
    assert first.intrinsics.fx == 525.0 and first.intrinsics.cx == 319.5
    assert np.allclose(first.T_world_camera[:3, 3], [0.214280, 0.004186, 0.872913])
    assert first.T_world_camera[2, 2] < -0.97


@pytest.mark.parametrize(
    ("name", "missing", "points"), [("cheezit", 0.348, 34325), ("mustard", 0.392, 24040)]
)
def test_graspnet_scenes(name, missing, points):
    scene = load_scene(shared_data("6dof-graspnet", f"{name}.npy"))
    capture = scene.capture
    assert np.isnan(capture.depth).mean() == pytest.approx(missing, abs=0.001)
    assert capture.intrinsics.fx == pytest.approx(616.3653, abs=1e-4)
    assert len(scene.object_cloud) == points
    pixels = np.rint(capture.intrinsics.project(scene.object_cloud.points.astype(float))).astype(int)
    assert ((pixels >= 0) & (pixels < [640, 480])).all()
    measured = capture.depth[pixels[:, 1], pixels[:, 0]]
    residual = np.abs(measured - scene.object_cloud.points[:, 2])
    assert np.nanmedian(residual) < 0.001
