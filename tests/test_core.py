"""Core types: cuboid corner order and constructors, projections, grasp JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.cuboid import Cuboid
from graspctl.core.detection import Detection
from graspctl.core.grasp import Grasp, GraspPlan
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.core.transforms import make_transform
from graspctl.errors import InputError
from graspctl.io.grasp_json import read_grasps, write_grasps
from graspctl.io.labels_json import read_labels, write_labels


def test_cuboid_corner_order_of_an_axis_aligned_box():
    box = Cuboid.from_pose_extents(np.eye(3), [1.0, 2.0, 3.0], [0.2, 0.4, 0.6])
    assert np.allclose(box.corners[0], [0.9, 1.8, 2.7])
    assert np.allclose(box.corners[2], [1.1, 2.2, 2.7])
    assert np.allclose(box.corners[6], [1.1, 2.2, 3.3])
    assert np.allclose(box.corners[4] - box.corners[0], [0, 0, 0.6])
    assert np.allclose(box.extents, [0.2, 0.4, 0.6])
    assert box.volume == pytest.approx(0.048)
    assert np.allclose(box.corners.mean(axis=0), box.centroid)


def test_cuboid_from_rotated_pose_recovers_axes():
    rotation = Rotation.from_euler("xyz", [20, -35, 110], degrees=True).as_matrix()
    box = Cuboid.from_pose_extents(rotation, [0, 0, 1], [0.1, 0.2, 0.3])
    assert np.allclose(box.axes, rotation)
    assert np.linalg.det(box.axes) == pytest.approx(1.0)


def test_cuboid_from_points_fits_a_sampled_box():
    rng = np.random.default_rng(0)
    rotation = Rotation.from_euler("zyx", [30, 10, -5], degrees=True).as_matrix()
    local = rng.uniform(-1, 1, (4000, 3)) * [0.05, 0.1, 0.15]
    local[:8] = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * [
        0.05,
        0.1,
        0.15,
    ]
    points = local @ rotation.T + [0.2, -0.1, 0.8]
    box = Cuboid.from_points(points)
    assert np.allclose(np.sort(box.extents), [0.1, 0.2, 0.3], atol=2e-3)
    assert np.allclose(box.centroid, [0.2, -0.1, 0.8], atol=2e-3)
    assert box.contains(points, tol=1e-6).all()
    assert np.linalg.det(box.axes) == pytest.approx(1.0)


def test_cuboid_from_model_points_carries_the_offset_centre():
    model = np.array([[0.0, 0.0, 0.0], [0.2, 0.1, 0.4]])
    pose = make_transform(np.diag([1.0, -1.0, -1.0]), [0, 0, 1])
    box = Cuboid.from_model_points(pose, model)
    assert np.allclose(box.centroid, [0.1, -0.05, 0.8])
    assert np.allclose(box.extents, [0.2, 0.1, 0.4])


def test_projection_and_backprojection_are_inverse():
    camera = CameraIntrinsics.from_focal(640, 480, 600, 610, 320, 240)
    assert np.allclose(camera.project(np.array([[0.1, -0.05, 1.0]])), [[380, 209.5]])
    depth = np.full((480, 640), 2.0, np.float32)
    points = camera.backproject(depth)
    assert np.allclose(points[240, 320], [0, 0, 2])
    assert np.allclose(camera.project(points[100:101, 50]), [[50, 100]], atol=1e-3)


def _plan() -> GraspPlan:
    rotation = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    grasps = [
        Grasp(
            "a",
            "two_finger",
            np.array([0.1, 0, 0.5]),
            rotation,
            0.9,
            object_class="box",
            opening_m=0.05,
            contacts=np.array([[0.075, 0, 0.5], [0.125, 0, 0.5]]),
            scores={"depth": 1.0},
        ),
        Grasp("b", "multi_cup", np.array([0, 0.1, 0.6]), np.eye(3), 0.4, cup_pattern=[1, 0, 1, 1]),
    ]
    return GraspPlan("000001", "multimodal", "hcg", grasps, timing_s={"total": 0.1}, source_path="x.bag")


def test_grasp_json_round_trip(tmp_path):
    path = tmp_path / "g.json"
    write_grasps(path, _plan())
    plan = read_grasps(path)
    assert [g.rank for g in plan.grasps] == [0, 1]
    assert plan.best.object_id == "a"
    assert np.allclose(plan.best.rotation, _plan().grasps[0].rotation)
    assert plan.grasps[1].cup_pattern == [1, 0, 1, 1]
    data = json.loads(path.read_text())
    assert data["grasps"][1]["opening_m"] is None and data["grasps"][1]["joints"] is None
    assert not list(tmp_path.glob(".*")), "the temporary file of the atomic write was left behind"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.update(schema="graspctl.grasps/9"), "unknown schema"),
        (lambda d: d["grasps"][0].update(rotation=np.diag([1, 1, -1]).tolist()), "right-handed"),
        (lambda d: d["grasps"][0].update(modality="scoop"), "modality"),
        (lambda d: d["grasps"][0].pop("contacts"), "contacts is missing"),
        (lambda d: d["grasps"][0].update(quat_xyzw=[0, 0, 0, 1]), "quat_xyzw"),
        (lambda d: d["grasps"].reverse(), "rank"),
    ],
)
def test_grasp_json_rejects_broken_files(tmp_path, change, message):
    path = tmp_path / "g.json"
    write_grasps(path, _plan())
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=message) as err:
        read_grasps(path)
    assert str(path) in str(err.value)


def test_detection_and_labels_round_trip(tmp_path):
    box = Cuboid.from_pose_extents(np.eye(3), [0, 0, 1], [0.1, 0.1, 0.1])
    detection = Detection.from_dict(Detection("3", "mug", box, metallic=True).to_dict())
    assert detection.metallic and np.allclose(detection.cuboid.corners, box.corners)
    labels = SceneLabels(
        [ObjectLabel("3", "mug", np.eye(4), cuboid=box, mass_kg=0.3)], table_plane=np.array([0, -1, 0, 0.5])
    )
    write_labels(tmp_path / "l.json", labels)
    back = read_labels(tmp_path / "l.json")
    assert back.by_id("3").mass_kg == 0.3
    assert np.allclose(back.table_plane, [0, -1, 0, 0.5])
    assert np.allclose(back.objects[0].cuboid.corners, box.corners)


def test_gripper_spec_names_unknown_fields():
    from graspctl.grippers.spec import GripperSpec

    spec = GripperSpec.from_dict(
        {"name": "msc4", "kind": "multi_cup", "cup_layout": [0, 0, 0.04, 0, 0, 0.04, 0.04, 0.04]}
    )
    assert spec.cup_layout.shape == (4, 2)
    with pytest.raises(ValueError, match="finger_widht"):
        GripperSpec.from_dict({"name": "x", "kind": "parallel", "finger_widht": 0.02})
    with pytest.raises(ValueError, match="kind"):
        GripperSpec.from_dict({"name": "x", "kind": "claw"})


def test_atomic_directory_replacement_keeps_the_old_one_on_failure(tmp_path):
    from graspctl.io.atomic import atomic_path

    target = tmp_path / "bag"
    with atomic_path(target) as tmp:
        tmp.mkdir()
        (tmp / "a").write_text("1")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.mkdir()
        (tmp / "a").write_text("2")
        raise RuntimeError("writer failed")
    assert (target / "a").read_text() == "1"
    with atomic_path(target) as tmp:
        tmp.mkdir()
        (tmp / "a").write_text("3")
    assert (target / "a").read_text() == "3"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]


def test_table_frame_puts_the_table_top_at_zero_and_the_objects_above():
    """A camera 0.8 m above a table, looking straight down: the plane z = 0.8 of the camera frame, normal
    (0, 0, -1) towards the camera. The point under the camera goes to z = 0, the camera to z = 0.8, and
    the frame is a rotation (no mirror)."""
    from graspctl.core.transforms import is_rigid, table_frame, transform_points

    frame = table_frame(np.array([0.0, 0.0, -1.0, 0.8]))
    assert is_rigid(frame) and np.linalg.det(frame[:3, :3]) == pytest.approx(1.0)
    floor, camera = transform_points(frame, np.array([[0.1, -0.2, 0.8], [0.0, 0.0, 0.0]]))
    assert floor[2] == pytest.approx(0.0, abs=1e-12) and camera[2] == pytest.approx(0.8)
    assert np.linalg.norm(floor[:2]) == pytest.approx(np.hypot(0.1, 0.2))
