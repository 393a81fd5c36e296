"""The multimodal planner stage by stage, each against answers derived by hand, then whole plans on
crafted scenes whose right grasp is known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.cuboid import Cuboid
from graspctl.core.cuboid_metrics import intersection_volume
from graspctl.core.detection import Detection
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.core.sat import collision_counts, cuboids_intersect
from graspctl.core.transforms import make_transform
from graspctl.grippers.registry import load_gripper
from graspctl.io.sources import open_captures
from graspctl.pipeline.multimodal import MultimodalOptions, MultimodalPlanner, gripper_modalities
from graspctl.pipeline.multimodal.faces import camera_up, cuboid_faces, gravity_aligned, upward_faces
from graspctl.pipeline.multimodal.feasibility import cup_fits, fingertip_space, seal_surface
from graspctl.pipeline.multimodal.finger_ik import FingerPlacement
from graspctl.pipeline.multimodal.magnetic import metal_regions
from graspctl.pipeline.multimodal.sampling import suction_candidates, two_finger_candidates
from graspctl.pipeline.multimodal.scoring import (
    GraspWeights,
    ObjectWeights,
    barycenter_scores,
    collision_scores,
    depth_scores,
    grasp_totals,
    object_totals,
)
from graspctl.pipeline.multimodal.visibility import ModelScenes, object_view
from graspctl.pipeline.segmentation import segment
from graspctl.reports.grasp_checks import CheckOptions, GroundTruthScene, check_grasp
from tests.conftest import shared_data

CAMERA = CameraIntrinsics.from_focal(640, 480, 600.0, 600.0, 320.0, 240.0)
DOWN = np.array([0.0, 0.0, 1.0])  # the camera looks straight down: the approach from above is +z


def _rotation_about_x(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _box(extents, centre, rotation=None) -> Cuboid:
    rotation = np.eye(3) if rotation is None else rotation
    return Cuboid.from_pose_extents(rotation, np.asarray(centre, float), np.asarray(extents, float))


# --- faces -------------------------------------------------------------------------------------------


def test_faces_of_a_known_cuboid_have_outward_normals_and_centres():
    cuboid = _box((0.1, 0.2, 0.3), (0.0, 0.0, 1.0))
    faces = cuboid_faces(cuboid)
    centres = sorted(tuple(np.round(f.center, 6)) for f in faces)
    expected = sorted([(0.05, 0, 1), (-0.05, 0, 1), (0, 0.1, 1), (0, -0.1, 1), (0, 0, 1.15), (0, 0, 0.85)])
    assert np.allclose(centres, expected)
    for face in faces:
        outward = face.center - cuboid.centroid
        assert np.allclose(face.normal, outward / np.linalg.norm(outward))
        assert np.allclose(
            face.normal, np.cross(face.v1, face.v2) / np.linalg.norm(np.cross(face.v1, face.v2))
        )
        assert face.depth == pytest.approx(2 * np.linalg.norm(outward))
    top = next(f for f in faces if np.allclose(f.center, (0, 0, 0.85)))
    assert sorted(top.dims) == pytest.approx([0.1, 0.2])


def test_upward_faces_follow_eta_and_the_camera_up():
    up = camera_up(None)
    assert np.allclose(up, (0, 0, -1))
    level = upward_faces(_box((0.1, 0.2, 0.3), (0, 0, 1)), up, np.radians(30))
    assert len(level) == 1 and np.allclose(level[0].normal, up)
    tilted = upward_faces(_box((0.1, 0.2, 0.3), (0, 0, 1), _rotation_about_x(20)), up, np.radians(30))
    assert len(tilted) == 1 and np.degrees(np.arccos(tilted[0].normal @ up)) == pytest.approx(20)
    rolled = _box((0.1, 0.2, 0.3), (0, 0, 1), _rotation_about_x(45))
    assert upward_faces(rolled, up, np.radians(30)) == []
    aligned = gravity_aligned(rolled, up)
    top = upward_faces(aligned, up, np.radians(1))
    assert len(top) == 1 and np.allclose(top[0].normal, up)
    assert np.all(aligned.contains(rolled.corners, tol=1e-9))  # the new box still encloses the old


def test_camera_up_is_world_z_in_the_camera_frame():
    pose = make_transform(np.diag([1.0, -1.0, -1.0]), [0, 0, 1])  # camera 1 m above, looking down
    assert np.allclose(camera_up(pose), (0, 0, -1))


# --- synthesis ---------------------------------------------------------------------------------------


def _top_face(extents=(0.06, 0.12, 0.05), centre=(0, 0, 0.9)):
    return next(f for f in cuboid_faces(_box(extents, centre)) if f.normal @ [0, 0, -1] > 0.99)


def test_two_finger_samples_close_across_the_narrow_side_in_lambda_steps():
    face = _top_face()
    candidates = two_finger_candidates(face, clearance_m=0.08, stride_m=0.01, fingertip_length_m=0.02)
    # only the 0.06 side fits the 0.08 clearance; the grasp slides along the 0.12 side, keeping the
    # 0.02 fingertip on the face: |d| <= 0.05 gives g = 0, +-1, ..., +-5
    assert len(candidates) == 11
    assert np.allclose(candidates.widths, 0.06)
    assert sorted(np.round(candidates.points[:, 1], 6)) == pytest.approx(np.arange(-0.05, 0.051, 0.01))
    assert np.allclose(candidates.points[:, [0, 2]], [0, 0.875])  # the face nearer the camera
    for rotation in candidates.rotations:
        assert np.linalg.det(rotation) == pytest.approx(1.0)
        assert np.allclose(rotation[:, 2], DOWN)  # approach = -normal
        assert abs(rotation[:, 1] @ [1, 0, 0]) == pytest.approx(1.0)  # binormal across the 0.06 side
    wide = two_finger_candidates(face, clearance_m=0.26, stride_m=0.01, fingertip_length_m=0.02)
    assert len(wide) == 11 + 5  # the other side: |d| <= 0.02 along the 0.06 side
    assert sorted(set(np.round(wide.widths, 6))) == [0.06, 0.12]


def test_suction_rings_are_homogeneous():
    face = _top_face()
    candidates = suction_candidates(face, ring_step_m=0.01)
    assert len(candidates) == 1 + 6 + 12 + 18  # rings up to half the shorter side, 6 m per ring
    radii = np.linalg.norm(candidates.points - face.center, axis=1)
    assert sorted(set(np.round(radii, 6))) == pytest.approx([0, 0.01, 0.02, 0.03])
    ring = candidates.points[np.isclose(radii, 0.02)]
    gaps = np.linalg.norm(ring - np.roll(ring, 1, axis=0), axis=1)
    assert np.allclose(gaps, 2 * 0.02 * np.sin(np.pi / 12))  # neighbours about delta apart
    assert np.allclose(candidates.rotations[:, :, 2], DOWN)


# --- separating axis theorem -------------------------------------------------------------------------


def test_sat_on_touching_separated_and_rotated_boxes():
    unit = (1.0, 1.0, 1.0)
    a = _box(unit, (0, 0, 0))
    assert cuboids_intersect(a, _box(unit, (1.0, 0, 0)))  # faces touch
    assert not cuboids_intersect(a, _box(unit, (1.001, 0, 0)))
    assert cuboids_intersect(a, _box(unit, (1.001, 0, 0)), tolerance=0.002)
    yaw = np.array(
        [[np.cos(np.pi / 4), -np.sin(np.pi / 4), 0], [np.sin(np.pi / 4), np.cos(np.pi / 4), 0], [0, 0, 1]]
    )
    reach = 0.5 + np.sqrt(2) / 2  # a 45-degree cube reaches sqrt(2)/2 along x
    assert cuboids_intersect(a, _box(unit, (reach - 0.01, 0, 0), yaw))
    assert not cuboids_intersect(a, _box(unit, (reach + 0.01, 0, 0), yaw))
    # edge against edge: no face normal separates these two, only an edge cross product; sampling
    # the unit cube finds points inside both at 1.36 and none at 1.42
    turned = Rotation.from_euler("xyz", [45, 45, 0], degrees=True).as_matrix()
    along = np.array([1.0, 0, 1.0]) / np.sqrt(2)
    samples = np.random.default_rng(0).uniform(-0.5, 0.5, (400_000, 3))
    for distance in (1.36, 1.42):
        other = _box(unit, along * distance, turned)
        assert cuboids_intersect(a, other) == bool(other.contains(samples).any())
    assert not cuboids_intersect(a, _box(unit, along * 1.42, turned))
    counts = collision_counts([a, _box(unit, (0.9, 0, 0)), _box(unit, (1.8, 0, 0)), _box(unit, (5, 0, 0))])
    assert counts.tolist() == [1, 2, 1, 0]


# --- scores ------------------------------------------------------------------------------------------


def test_score_equations():
    assert depth_scores(np.array([0.1, 0.3, 0.2])).tolist() == pytest.approx([0.0, 1.0, 0.5])
    assert depth_scores(np.array([0.4])).tolist() == [1.0]  # one object: no division by zero
    assert collision_scores(np.array([0, 2, 1])).tolist() == pytest.approx([1.0, 0.0, 0.5])
    assert collision_scores(np.array([3, 3])).tolist() == [1.0, 1.0]
    total = object_totals(np.array([1.0]), np.array([0.5]), np.array([0.0]), ObjectWeights(2, 1, 1))
    assert total[0] == pytest.approx((2 * 1 + 0.5 + 0) / 4)
    assert barycenter_scores(np.array([0.0, 0.05, 0.1]), np.array([0.1, 0.1, 0.1])).tolist() == pytest.approx(
        [1.0, 0.5, 0.0]
    )
    assert grasp_totals(np.array([0.5]), 0.25, None, GraspWeights())[0] == pytest.approx(0.375)
    side = grasp_totals(np.array([0.5]), 0.25, np.array([True]), GraspWeights(1, 1, 2))
    assert side[0] == pytest.approx((0.5 + 0.25 + 2) / 4)


# --- feasibility on crafted depth images -------------------------------------------------------------


def _depth_scene(boxes: list[tuple[tuple[float, float, float, float], float]], table=1.0) -> np.ndarray:
    """Depth image of a table at `table` m with axis-aligned blocks (x0, x1, y0, y1) at given depths."""
    rows, cols = np.indices((CAMERA.height, CAMERA.width))
    x = (cols - CAMERA.cx) / CAMERA.fx
    y = (rows - CAMERA.cy) / CAMERA.fy
    depth = np.full((CAMERA.height, CAMERA.width), table, np.float32)
    for (x0, x1, y0, y1), z in boxes:
        inside = (x * z >= x0) & (x * z <= x1) & (y * z >= y0) & (y * z <= y1)
        depth[inside] = np.minimum(depth[inside], z)
    return depth


def _finger_room(depth) -> bool:
    points = CAMERA.backproject(depth)
    rotation = np.column_stack([[0, 1.0, 0], [-1.0, 0, 0], DOWN])  # binormal along x
    return bool(
        fingertip_space(
            np.array([[0, 0, 0.9]]),
            rotation[None],
            np.array([0.03 + 0.01 + 0.005]),
            np.array([0.035]),
            (0.02, 0.02),
            points,
            CAMERA,
        )[0]
    )


def test_fingertip_space_needs_seventy_percent_free_pixels():
    box = ((-0.03, 0.03, -0.03, 0.03), 0.9)
    assert _finger_room(_depth_scene([box]))
    # a neighbour 2 cm below the top face beside the +x finger: too shallow for d_aff = 3.5 cm
    rectangle = (0.0325, 0.0575, -0.0125, 0.0125)  # the fingertip rectangle, 5 mm larger
    width = rectangle[1] - rectangle[0]
    small = ((rectangle[0], rectangle[0] + 0.2 * width, -0.02, 0.02), 0.92)
    large = ((rectangle[0], rectangle[0] + 0.5 * width, -0.02, 0.02), 0.92)
    assert _finger_room(_depth_scene([box, small]))  # 20 % blocked
    assert not _finger_room(_depth_scene([box, large]))  # 50 % blocked
    deep = ((rectangle[0], rectangle[1], -0.02, 0.02), 0.95)  # 5 cm below the top: out of the way
    assert _finger_room(_depth_scene([box, deep]))


def test_a_filled_hole_beside_the_target_is_its_own_shadow_at_a_far_camera():
    """A 6 cm box standing 15 cm tall, its top 1.05 m from a camera looking down (a Panda's 8 cm jaw
    opens 7 cm: half-span 3 + 0.9 + 0.5 cm), with 9 px of missing depth beside its +x side (the
    projector's shadow). `holes_closed` gives those pixels the box top's depth from up to 7 px away:
    at 1.05 m (600 px focal) 7 px is 1.225 cm. The fingertip's samples land on columns 339, 341, 343,
    345, 347 and 349; column 343's filled point lies (343 - 320) / 600 x 1.05 - 0.03 = 1.025 cm
    beside the box, beyond the 1 cm shadow tolerance but within the fill's reach: the box's own
    shadow, free. Without the box as the target the same points are obstacles."""
    from graspctl.pipeline.multimodal.feasibility import holes_closed

    depth = _depth_scene([((-0.03, 0.03, -0.03, 0.03), 1.05)], table=1.2)
    rows, cols = np.indices(depth.shape)
    shadow = (cols >= 338) & (cols <= 346) & (np.abs(rows - CAMERA.cy) <= 0.03 * 600 / 1.05)
    depth[shadow] = np.nan
    points = CAMERA.backproject(holes_closed(depth))
    rotation = np.column_stack([[0, 1.0, 0], [-1.0, 0, 0], DOWN])  # binormal along x
    box = _box((0.06, 0.06, 0.15), (0.0, 0.0, 1.125))

    def room(target: Cuboid | None) -> bool:
        half_span = np.array([0.03 + 0.009 + 0.005])
        return bool(
            fingertip_space(
                np.array([[0.0, 0.0, 1.05]]),
                rotation[None],
                half_span,
                np.array([0.04]),
                (0.02, 0.018),
                points,
                CAMERA,
                hidden_by=target,
            )[0]
        )

    assert room(box)
    assert not room(None)


def test_cup_fits_inside_the_visible_face():
    depth = _depth_scene([((-0.03, 0.03, -0.03, 0.03), 0.9)])
    detection = Detection("0", "box", _box((0.06, 0.06, 0.1), (0, 0, 0.95)))
    view = object_view(detection, CAMERA.backproject(depth), CAMERA, ModelScenes(), 0.01)
    surface = np.array([[0.0, 0.0, 0.9], [0.025, 0.0, 0.9], [0.015, 0.0, 0.9]])  # centre, 2.5 and 1.5 cm off
    rotations = np.repeat(np.diag([1.0, -1.0, 1.0])[None], 3, axis=0)  # approach +z, the camera's view
    # a 20 mm cup (+ 0.5 mm): its rim passes the face edge 3 cm out from 2.5 cm off (1 px = 1.5 mm here)
    assert cup_fits(view, view.visible, surface, rotations, 0.0105, CAMERA).tolist() == [True, False, True]
    # a 70 mm cup never fits on a 60 mm face
    assert not cup_fits(view, view.visible, surface, rotations, 0.035, CAMERA).any()


def test_cup_fits_on_a_level_top_seen_obliquely():
    """A 6 x 16 cm top seen 60 degrees off straight down is a thin band in the image; a 30 mm cup fits
    on it in space (the case of the real cheez-it box), 2 cm from its short edge it does not."""
    tilt = np.radians(60)
    # camera frame: the top's plane through (0, 0, 0.5) with its normal tilted towards the camera
    normal = np.array([0.0, -np.sin(tilt), -np.cos(tilt)])
    u1 = np.array([1.0, 0.0, 0.0])
    u2 = np.cross(normal, u1)
    rows, cols = np.indices((CAMERA.height, CAMERA.width))
    rays = np.stack([(cols - CAMERA.cx) / CAMERA.fx, (rows - CAMERA.cy) / CAMERA.fy, np.ones(cols.shape)], -1)
    centre = np.array([0.0, 0.0, 0.5])
    scale = (centre @ normal) / (rays @ normal)
    points = rays * scale[..., None]
    local = points - centre
    on_top = (np.abs(local @ u1) <= 0.08) & (np.abs(local @ u2) <= 0.03)
    depth = np.where(on_top, points[..., 2], 1.5).astype(np.float32)
    box = Cuboid.from_pose_extents(
        np.column_stack([u1, u2, normal]), centre - 0.05 * normal, [0.16, 0.06, 0.1]
    )
    view = object_view(Detection("0", "box", box), CAMERA.backproject(depth), CAMERA, ModelScenes(), 0.01)
    assert view.visible.sum() > 0
    rotation = np.column_stack([u1, np.cross(-normal, u1), -normal])
    surface = np.array([centre, centre + 0.07 * u1])
    fits = cup_fits(view, view.visible, surface, np.stack([rotation, rotation]), 0.017, CAMERA)
    assert fits.tolist() == [True, False]


def _seal(depth_of) -> bool:
    cols = np.indices((CAMERA.height, CAMERA.width))[1]
    x = (cols - CAMERA.cx) / CAMERA.fx
    depth = np.full((CAMERA.height, CAMERA.width), np.nan, np.float32)
    for _ in range(3):  # fixed point: depth depends on x = ray * depth
        base = np.nan_to_num(depth, nan=0.9)
        depth = depth_of(x * base).astype(np.float32)
    points = CAMERA.backproject(depth)
    rotation = np.column_stack([[1.0, 0, 0], [0, 1.0, 0], DOWN])
    return bool(
        seal_surface(
            np.array([[0, 0, depth[240, 320]]]),
            rotation[None],
            0.01,
            points,
            CAMERA,
            0.0015,
            np.radians(15),
            0.004,
        ).ok[0]
    )


def test_seal_needs_a_flat_surface_under_the_cup():
    assert _seal(lambda x: np.full_like(x, 0.9))
    assert _seal(lambda x: 0.9 + np.tan(np.radians(10)) * x)  # tilted 10 degrees: the cup tilts with it
    assert not _seal(lambda x: 0.9 + np.tan(np.radians(25)) * x)
    # a can of radius 2 cm on its side: the 1 cm cup's rim lifts r^2 / 2R = 2.5 mm off the surface
    radius = 0.02
    assert not _seal(lambda x: 0.9 + radius - np.sqrt(np.clip(radius**2 - x**2, 0, None)))
    gentle = 0.2  # radius 20 cm: 0.25 mm, seals
    assert _seal(lambda x: 0.9 + gentle - np.sqrt(np.clip(gentle**2 - x**2, 0, None)))


# --- magnetic ----------------------------------------------------------------------------------------


def test_magnet_goes_to_a_plate_centre_and_onto_a_washer_ring():
    depth = _depth_scene([((-0.05, 0.01, -0.02, 0.02), 0.996), ((0.05, 0.1, -0.025, 0.025), 0.997)])
    points = CAMERA.backproject(depth)
    rows, cols = np.indices(depth.shape)
    x, y = (cols - CAMERA.cx) / CAMERA.fx * depth, (rows - CAMERA.cy) / CAMERA.fy * depth
    plate = (x >= -0.05) & (x <= 0.01) & (np.abs(y) <= 0.02)
    ring = np.hypot(x - 0.075, y)
    washer = (ring <= 0.025) & (ring >= 0.012)
    depth[(x >= 0.05) & (x <= 0.1) & (np.abs(y) <= 0.025) & ~washer] = (
        1.0  # the washer's hole shows the table
    )
    points = CAMERA.backproject(depth)
    regions = metal_regions(plate | washer, points, CAMERA, np.array([0, 0, -1.0]), 0.003)
    assert len(regions) == 2
    plate_region = min(regions, key=lambda r: r.point[0])
    assert plate_region.point[:2] == pytest.approx([-0.02, 0.0], abs=0.002)
    assert plate_region.thickness_m == pytest.approx(0.004, abs=0.0005)
    assert plate_region.size_m == pytest.approx(0.06, abs=0.004)
    assert abs(plate_region.direction @ [1, 0, 0]) == pytest.approx(1, abs=1e-3)  # along the plate
    washer_region = max(regions, key=lambda r: r.point[0])
    distance = np.hypot(washer_region.point[0] - 0.075, washer_region.point[1])
    assert 0.012 + 0.003 - 0.001 <= distance <= 0.025 - 0.003 + 0.001  # on the metal, not in the hole
    assert washer_region.thickness_m == pytest.approx(0.003, abs=0.0005)


# --- kinematics --------------------------------------------------------------------------------------


def test_finger_ik_reaches_openings_and_height_differences():
    spec = load_gripper("hcg")
    fingers = FingerPlacement(spec)
    joints = fingers.pinch(0.05)
    tips = fingers.kinematics.forward(np.array([joints[n] for n in fingers.kinematics.joint_names]))
    left, right = (tips[f][:3, 3] for f in spec.fingertip_frames)
    assert np.linalg.norm(left - right) == pytest.approx(0.05 + 2 * spec.tip_frame_inset_m, abs=1e-3)
    assert left[2] == pytest.approx(right[2], abs=1e-3)  # symmetric: both fingertips at one height
    assert fingers.pinch(0.6) is None  # beyond any finger posture
    joints = fingers.cups(0.1, 0.03)
    tips = fingers.kinematics.forward(np.array([joints[n] for n in fingers.kinematics.joint_names]))
    left, right = (tips[f][:3, 3] for f in spec.fingertip_frames)
    assert left[1] - right[1] == pytest.approx(0.1, abs=1e-3)
    assert left[2] - right[2] == pytest.approx(0.03, abs=1e-3)
    assert FingerPlacement(load_gripper("schmalz")).pinch(0.05) is None  # no fingers to place


def test_modalities_come_from_the_gripper():
    assert gripper_modalities(load_gripper("hcg")) == [
        "two_finger",
        "suction",
        "double_suction",
        "double_object_suction",
        "magnetic",
    ]
    assert gripper_modalities(load_gripper("panda")) == ["two_finger"]
    assert gripper_modalities(load_gripper("schmalz")) == ["suction"]


# --- whole plans on crafted scenes -------------------------------------------------------------------


def _scene_capture(boxes: list[tuple[tuple[float, float, float], tuple[float, float, float]]]) -> tuple:
    """Camera 1 m above a table, looking down; boxes (extents, centre) standing on the table."""
    pose = make_transform(np.diag([1.0, -1.0, -1.0]), [0, 0, 1.0])  # world z up, camera z down
    regions = []
    detections, labels = [], []
    for index, (extents, centre) in enumerate(boxes):
        top = centre[2] - extents[2] / 2
        regions.append(
            (
                (
                    centre[0] - extents[0] / 2,
                    centre[0] + extents[0] / 2,
                    centre[1] - extents[1] / 2,
                    centre[1] + extents[1] / 2,
                ),
                top,
            )
        )
        cuboid = _box(extents, centre)
        detections.append(Detection(str(index), "box", cuboid))
        labels.append(ObjectLabel(str(index), "box", make_transform(np.eye(3), centre), cuboid=cuboid))
    depth = _depth_scene(regions)
    capture = Capture(
        "scene",
        0,
        np.full((*depth.shape, 3), 128, np.uint8),
        depth,
        CAMERA,
        T_world_camera=pose,
        labels=SceneLabels(labels, table_plane=np.array([0, 0, -1.0, 1.0])),
    )
    return capture, detections


def test_big_box_gets_double_suction_at_quarter_lengths():
    capture, detections = _scene_capture([((0.2, 0.1, 0.05), (0.0, 0.0, 0.975))])
    planner = MultimodalPlanner(load_gripper("hcg"))
    plan = planner.plan(capture, detections)
    best = plan.best
    assert best.modality == "double_suction"
    cups = sorted(best.contacts.tolist())
    assert np.allclose(cups, [[-0.05, 0, 0.95], [0.05, 0, 0.95]], atol=1e-3)  # dim / 4 = 5 cm from the centre
    assert abs(best.binormal @ [1, 0, 0]) == pytest.approx(1)  # along the major axis
    assert best.joints is not None
    scene = GroundTruthScene(capture.labels, None)
    assert check_grasp(best, scene, load_gripper("hcg"), CheckOptions()).valid


def test_small_box_is_pinched_across_and_the_top_object_goes_first():
    capture, detections = _scene_capture(
        [((0.05, 0.08, 0.04), (-0.12, 0.0, 0.98)), ((0.05, 0.08, 0.1), (0.12, 0.0, 0.95))]
    )
    panda = load_gripper("panda")
    plan = MultimodalPlanner(panda).plan(capture, detections)
    best = plan.best
    assert best.object_id == "1"  # the taller box scores 1 on depth
    assert best.modality == "two_finger"
    assert best.opening_m == pytest.approx(0.05, abs=0.002)  # across the 5 cm side, within the 8 cm clearance
    assert abs(best.binormal @ [1, 0, 0]) == pytest.approx(1)
    depth = min(panda.affordance_depth_m, 2 / 3 * 0.1) - panda.fingertip_size_m[0] / 2
    assert best.position[2] == pytest.approx(0.9 + depth, abs=0.002)  # fingertip centre below the top
    scene = GroundTruthScene(capture.labels, None)
    assert check_grasp(best, scene, panda, CheckOptions()).valid
    scores = {o["object_id"]: o["scores"] for o in plan.objects}
    assert scores["1"]["depth"] == 1.0 and scores["0"]["depth"] == 0.0


def test_a_wide_gripper_closes_across_the_shorter_side():
    """The hcg's 26 cm clearance spans both sides of a 12 x 6 cm top, and both centre grasps are at
    the barycenter: without a preference the tie goes to the 12 cm side, sampled first; the paper's
    optional smaller-side preference (weight 0.25: a grasp across the shorter side wins unless it lies
    a quarter of the face's half diagonal farther from the centre) closes across the 6 cm side."""
    capture, detections = _scene_capture([((0.12, 0.06, 0.05), (0.0, 0.0, 0.975))])

    def best(weights: GraspWeights):
        options = MultimodalOptions(modalities=("two_finger",), grasp_weights=weights)
        return MultimodalPlanner(load_gripper("hcg"), options).plan(capture, detections).best

    preferred = best(GraspWeights())
    assert abs(preferred.binormal @ [0, 1, 0]) == pytest.approx(1)  # across the 6 cm side
    assert preferred.opening_m == pytest.approx(0.06, abs=0.003)
    assert np.allclose(preferred.position[:2], [0, 0], atol=1e-6)
    indifferent = best(GraspWeights(smaller_side=0.0))
    assert indifferent.opening_m == pytest.approx(0.12, abs=0.003)
    assert indifferent.scores["barycenter"] == preferred.scores["barycenter"] == 1.0


def test_blocked_fingers_fall_back_to_another_modality():
    # two boxes 8 mm apart: no room for a fingertip between them, but the top is fine for a cup
    capture, detections = _scene_capture(
        [((0.05, 0.05, 0.08), (-0.029, 0.0, 0.96)), ((0.05, 0.05, 0.08), (0.029, 0.0, 0.96))]
    )
    options = MultimodalOptions(modalities=("two_finger", "suction"))
    plan = MultimodalPlanner(load_gripper("hcg"), options).plan(capture, detections)
    assert plan.best.modality in ("suction", "two_finger")
    for grasp in plan.grasps:
        if grasp.modality == "two_finger":  # only across the free direction (y), never into the gap
            assert abs(grasp.binormal @ [0, 1, 0]) == pytest.approx(1)
    pair = MultimodalPlanner(load_gripper("hcg")).plan(capture, detections).best
    assert pair.modality == "double_object_suction"  # side by side, 8 mm apart
    assert sorted(np.round(pair.contacts[:, 0], 3).tolist()) == pytest.approx([-0.029, 0.029], abs=0.002)


def test_two_cuboids_that_interpenetrate_are_no_double_object_pair():
    """The two boxes of test_blocked_fingers_fall_back_to_another_modality, but the right one's
    detected cuboid reaches 2 cm into the left one (as a segmenter cuts one object in two parts where
    its depth steps): 0.02 x 0.05 x 0.08 m shared, 40 % of the left box's volume, over the 25 % two
    solid bodies side by side can show. No double-object pair; each part keeps its own cups."""
    capture, detections = _scene_capture(
        [((0.05, 0.05, 0.08), (-0.029, 0.0, 0.96)), ((0.05, 0.05, 0.08), (0.029, 0.0, 0.96))]
    )
    detections[1] = Detection("1", "box", _box((0.078, 0.05, 0.08), (0.015, 0.0, 0.96)))
    shared = intersection_volume(detections[0].cuboid, detections[1].cuboid)
    assert shared == pytest.approx(0.02 * 0.05 * 0.08, rel=1e-6)
    plan = MultimodalPlanner(load_gripper("hcg")).plan(capture, detections)
    assert not [g for g in plan.grasps if g.modality == "double_object_suction"]
    assert {g.object_id for g in plan.grasps if "suction" in g.modality} >= {"0", "1"}
    apart = MultimodalPlanner(load_gripper("hcg"), MultimodalOptions(pair_max_overlap=0.5))
    assert apart.plan(capture, detections).best.modality == "double_object_suction"


def test_double_object_suction_seals_both_cups_along_its_one_approach():
    """The two boxes of test_blocked_fingers_fall_back_to_another_modality, whose level tops make the
    pair the best grasp, but the right box's top is tilted 21 degrees about x and its detected cuboid
    only 7. A cup along that face's normal meets the top 14 degrees off its approach, within the seal's
    15, and the box keeps its single-cup grasps; the pair comes in halfway between the two faces
    (3.5 degrees from each), 17.5 degrees off the tilted top, where that cup would not seal: no pair."""
    capture, detections = _scene_capture(
        [((0.05, 0.05, 0.08), (-0.029, 0.0, 0.96)), ((0.05, 0.05, 0.08), (0.029, 0.0, 0.96))]
    )
    rows, cols = np.indices(capture.depth.shape)
    x, y = (cols - CAMERA.cx) / CAMERA.fx, (rows - CAMERA.cy) / CAMERA.fy
    z = 0.92 / (1 - np.tan(np.radians(21)) * y)  # the plane z = 0.92 + tan(21 deg) y along each ray
    right = (x * z >= 0.004) & (x * z <= 0.054) & (np.abs(y * z) <= 0.025)
    capture.depth[right] = z[right]
    detections[1] = Detection("1", "box", _box((0.05, 0.05, 0.08), (0.029, 0.0, 0.96), _rotation_about_x(7)))
    plan = MultimodalPlanner(load_gripper("hcg")).plan(capture, detections)
    assert not [g for g in plan.grasps if g.modality == "double_object_suction"]
    assert {g.object_id for g in plan.grasps if g.modality == "suction"} >= {"0", "1"}


def test_closing_holes_at_the_image_border_invents_no_depth():
    """A hole reaching the image's edge stays a hole (no reading to take): it gets no depth, least of
    all the float maximum that would make it free space."""
    from graspctl.pipeline.multimodal.feasibility import holes_closed

    depth = np.full((60, 80), 0.9, np.float32)
    depth[:, :30] = np.nan  # a hole wider than the filter, along the left edge
    depth[20:23, 50:53] = np.nan  # a pinhole inside the surface
    closed = holes_closed(depth)
    assert np.isnan(closed[:, :20]).all()
    assert np.allclose(closed[20:23, 50:53], 0.9)
    assert np.nanmax(closed) == pytest.approx(0.9)


def _standing_board(side_suction: bool = True, gripper: str = "schmalz"):
    """A 2.5 x 9 x 10 cm board standing on its edge, seen from 0.55 m at 55 degrees from straight down
    (35 degrees above the table), its 9 x 10 cm face towards the camera: the top (2.5 cm wide) is
    narrower than the 30 mm cup. Returns the plan, the capture and the board's outward face normal."""
    from graspctl.core.meshes import box
    from graspctl.synth.generate import D435_COLOR
    from graspctl.synth.presets import look_at, table
    from graspctl.synth.render import Body, render

    size = (0.09, 0.025, 0.10)
    centre = np.array([0.0, 0.0, 0.05])
    tilt = np.radians(55)
    eye = np.array([0.0, -0.55 * np.sin(tilt), 0.55 * np.cos(tilt)])
    T_world_camera = look_at(eye, np.array([0.0, 0.0, 0.05]), -np.pi / 2)
    pose = make_transform(np.eye(3), centre)
    bodies = [Body(table().mesh, (150, 115, 80), 0), Body(box(size).transformed(pose), (200, 60, 40), 1)]
    view = render(bodies, D435_COLOR, T_world_camera)
    to_camera = np.linalg.inv(T_world_camera)
    camera_pose = to_camera @ pose
    cuboid = Cuboid.from_pose_extents(camera_pose[:3, :3], camera_pose[:3, 3], size)
    label = ObjectLabel("0", "board", camera_pose, cuboid=cuboid)
    capture = Capture(
        "board", 0, view.color, view.depth, D435_COLOR, T_world_camera, labels=SceneLabels([label])
    )
    options = MultimodalOptions(side_suction=side_suction)
    plan = MultimodalPlanner(load_gripper(gripper), options).plan(capture, [Detection("0", "board", cuboid)])
    face_normal = to_camera[:3, :3] @ np.array([0.0, -1.0, 0.0])  # the face looking at the camera
    return plan, capture, face_normal


def test_a_suction_tool_comes_in_sideways_where_the_top_takes_no_cup():
    """The board's top is 2.5 cm wide: no 30 mm cup fits (the paper's planner has no grasp); the
    camera-facing 9 x 10 cm side takes it, the tool moving in level, against the face's normal, its
    40 mm body clear of the table (centre at least the body's reach, 2.8 cm, plus 5 mm up). The mesh
    ground truth says the cup seals."""
    plan, capture, normal = _standing_board()
    assert plan.status == "ok"
    best = plan.best
    assert best.modality == "suction" and "flatness" in best.scores
    assert best.approach @ -normal == pytest.approx(1.0, abs=0.01)
    world = capture.T_world_camera[:3, :3] @ best.position + capture.T_world_camera[:3, 3]
    assert world[1] == pytest.approx(-0.0125, abs=0.003)  # on the face, 1.25 cm in front of the centre
    assert abs(world[0]) <= 0.045 - 0.015 and 0.028 + 0.005 <= world[2] <= 0.1 - 0.015
    scene = GroundTruthScene(capture.labels, None)
    assert check_grasp(best, scene, load_gripper("schmalz"), CheckOptions()).valid
    paper_only, _, _ = _standing_board(side_suction=False)
    assert paper_only.status == "no_feasible_grasp"
    assert load_gripper("schmalz").tool_radius_m() == pytest.approx(np.hypot(0.02, 0.02))


def test_sideways_suction_is_for_suction_only_tools():
    """A hybrid gripper's cups sit on its fingers, whose other parts would hang below a sideways cup:
    it pinches the board instead, and never gets a sideways grasp."""
    plan, _, _ = _standing_board(gripper="hcg")
    assert all("flatness" not in g.scores for g in plan.grasps)


def test_the_rim_lifts_off_a_saddle_by_both_bendings():
    """h = k (x^2 - y^2) bends by k either way: a plane through a 1 cm cup's rim misses it by
    r^2 * 2k = 2 r^2 k, twice the lift of either bending alone. With r^2 k = 1 mm the rim lifts 2 mm:
    no seal at the 1.5 mm limit, though a cylinder of the same bending (1 mm) seals."""
    k = 0.001 / 0.01**2
    rows, cols = np.indices((CAMERA.height, CAMERA.width))
    depth = np.full((CAMERA.height, CAMERA.width), 0.9, np.float32)
    for _ in range(3):  # fixed point: the surface's x, y depend on the depth along each ray
        x = (cols - CAMERA.cx) / CAMERA.fx * depth
        y = (rows - CAMERA.cy) / CAMERA.fy * depth
        saddle = (0.9 - k * (x**2 - y**2)).astype(np.float32)
        depth = saddle
    points = CAMERA.backproject(saddle)
    rotation = np.column_stack([[1.0, 0, 0], [0, 1.0, 0], DOWN])[None]
    seal = seal_surface(
        np.array([[0, 0, 0.9]]), rotation, 0.01, points, CAMERA, 0.0015, np.radians(15), 0.004
    )
    assert not seal.ok[0] and seal.rim_lift_m[0] == pytest.approx(0.002, rel=0.1)
    cylinder = (0.9 - k * x**2).astype(np.float32)
    seal = seal_surface(
        np.array([[0, 0, 0.9]]),
        rotation,
        0.01,
        CAMERA.backproject(cylinder),
        CAMERA,
        0.0015,
        np.radians(15),
        0.004,
    )
    assert seal.ok[0] and seal.rim_lift_m[0] == pytest.approx(0.001, rel=0.1)


def test_objects_cut_by_the_image_border_get_no_grasp_unless_asked():
    """Two equal boxes, the one marked truncated (the border cuts it) scored higher (taller): by
    default it gets no grasp; `truncated="last"` ranks it after the other, `"rank"` first."""
    capture, detections = _scene_capture(
        [((0.05, 0.08, 0.04), (-0.12, 0.0, 0.98)), ((0.05, 0.08, 0.1), (0.12, 0.0, 0.95))]
    )
    detections[1].truncated = True
    panda = load_gripper("panda")

    def order(policy: str) -> list[str]:
        plan = MultimodalPlanner(panda, MultimodalOptions(truncated=policy)).plan(capture, detections)
        return list(dict.fromkeys(g.object_id for g in plan.grasps))

    assert order("skip") == ["0"]
    assert order("last") == ["0", "1"]
    assert order("rank") == ["1", "0"]
    with pytest.raises(ValueError, match="truncated"):
        MultimodalOptions(truncated="never")


def test_flatness_falls_from_one_to_zero_at_the_lift_limit():
    from graspctl.pipeline.multimodal.scoring import flatness_scores

    scores = flatness_scores(np.array([0.0, 0.00075, 0.0015, 0.003, np.nan]), 0.0015)
    assert scores == pytest.approx([1.0, 0.5, 0.0, 0.0, 0.0])


def test_a_flashlight_lying_in_the_real_arc_bin_is_pinched_across():
    """The ARC 2017 bin, camera 0: the flashlight lies on the bin floor, 2.9 cm high, its blue body
    covering rows 300-326 and columns 274-349 of the colour image (read off the file). Its
    affordance depth (2/3 of its height, 1.9 cm) reaches down most of a Panda fingertip's 2 cm, so
    the Panda pinches it across: the rank-0 grasp closes on it from above the bin floor, its contacts
    on the blue body, an opening about its 2 cm diameter."""
    capture = next(iter(open_captures(shared_data("arc2017-bin")).captures()))
    found = segment(capture)
    best = MultimodalPlanner(load_gripper("panda")).plan(capture, found.detections).best
    assert best is not None and best.modality == "two_finger"
    pixels = capture.intrinsics.project(np.asarray(best.contacts))
    assert ((pixels[:, 1] >= 300) & (pixels[:, 1] <= 326)).all()
    assert ((pixels[:, 0] >= 274) & (pixels[:, 0] <= 349)).all()
    assert 0.012 < best.opening_m < 0.03
    floor_up = found.table_plane[:3]
    assert -best.approach @ floor_up > np.cos(np.radians(10))


def _posed_boxes(tmp_path, boxes: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]]):
    """Detections with CAD models: each box's mesh written under `tmp_path`, posed at its centre
    (camera frame, z down from 1 m above the table) with its cuboid the model's."""
    from graspctl.core.meshes import box
    from graspctl.io.mesh_files import write_mesh_ply

    detections = []
    for name, (extents, centre) in boxes.items():
        mesh = box(extents, spacing=0.005)
        write_mesh_ply(tmp_path / f"{name}.ply", mesh.vertices, mesh.triangles)
        pose = make_transform(np.eye(3), centre)
        detections.append(Detection(name, "box", _box(extents, centre), pose=pose, mesh=f"{name}.ply"))
    return detections


def test_an_object_that_would_float_on_the_models_rests_on_the_highest_beneath_it(tmp_path):
    """A 6 x 6 x 4 cm box lies on a 10 cm cube (true top 10 cm above the table, 0.9 m from the
    camera), beside a 2 cm flat box whose top is 8 cm lower, under the upper box's edge. With the cube
    posed right the models touch: the cube is not free, the flat box is. With the cube's model and
    cuboid posed 1.5 cm too low, nothing touches the upper box, whose bottom stays 10 cm above the
    table: it must rest on something, and the highest thing beneath it is the cube (its top 1.5 cm
    down, within the 1 cm band of itself), not the flat box 8 cm lower."""
    pose = make_transform(np.diag([1.0, -1.0, -1.0]), [0, 0, 1.0])  # world z up, camera z down
    depth = _depth_scene([((-0.05, 0.05, -0.05, 0.05), 0.9), ((0.02, 0.08, -0.03, 0.03), 0.86)])
    capture = Capture(
        "stack", 0, np.full((*depth.shape, 3), 128, np.uint8), depth, CAMERA, T_world_camera=pose
    )
    planner = MultimodalPlanner(load_gripper("hcg"), mesh_root=tmp_path)
    upper = ((0.06, 0.06, 0.04), (0.05, 0.0, 0.88))  # its bottom at 0.9 m, 10 cm above the table
    flat = (
        (0.04, 0.1, 0.02),
        (0.09, 0.0, 0.99),
    )  # top at 0.98 m, beside the cube, under the upper box's edge
    for cube_z, expected in ((0.95, "touching models"), (0.965, "cube posed 1.5 cm low")):
        cube = ((0.1, 0.1, 0.1), (0.0, 0.0, cube_z))
        detections = _posed_boxes(tmp_path, {"cube": cube, "upper": upper, "flat": flat})
        plan = planner.plan(capture, detections)
        free = {o["object_id"]: o["scores"]["free"] for o in plan.objects}
        assert free == {"cube": 0.0, "upper": 1.0, "flat": 1.0}, expected
    # the same upper box standing on the table (bottom at 1 m) needs no support: all are free
    lone = _posed_boxes(
        tmp_path,
        {"cube": ((0.1, 0.1, 0.1), (0.0, 0.0, 0.965)), "upper": ((0.06, 0.06, 0.04), (0.2, 0.0, 0.98))},
    )
    plan = planner.plan(capture, lone)
    assert all(o["scores"]["free"] == 1.0 for o in plan.objects)


def test_footprints_overlap_along_up_whatever_the_heights():
    """A 10 cm square and the same square turned 45 degrees about up, whose corner reaches
    5 cm + 5 * sqrt(2) cm = 12.07 cm from its centre towards the first: their shadows on the table
    overlap when the centres are 12.0 cm apart and not at 12.2 cm, however far apart in height; seen
    along x instead, the same boxes 1 m apart in z cast disjoint shadows."""
    from graspctl.core.sat import footprints_overlap

    square = _box((0.1, 0.1, 0.05), (0.0, 0.0, 0.0))
    turned = Rotation.from_euler("z", 45, degrees=True).as_matrix()
    reach = 0.05 + 0.05 * np.sqrt(2)
    up = np.array([0.0, 0.0, 1.0])
    near = _box((0.1, 0.1, 0.05), (reach - 0.001, 0.0, 1.0), turned)
    far = _box((0.1, 0.1, 0.05), (reach + 0.001, 0.0, 1.0), turned)
    assert footprints_overlap(square, near, up) and not footprints_overlap(square, far, up)
    assert footprints_overlap(square, far, up, tolerance=0.003)
    assert not footprints_overlap(square, near, np.array([1.0, 0.0, 0.0]))


def test_a_face_moved_onto_the_measured_top_keeps_its_bottom():
    """A 6 x 6 x 10 cm cuboid standing on the table 1 m below the camera, whose top the depth shows
    8 mm lower than the cuboid's (at 0.908 m, not 0.9): the corrected top face lies on the measured
    top, and the faces beside it, from there down to the cuboid's unchanged bottom, are 9.2 cm high."""
    from graspctl.pipeline.multimodal.refinement import corrected_face

    depth = _depth_scene([((-0.03, 0.03, -0.03, 0.03), 0.908)])
    detection = Detection("0", "box", _box((0.06, 0.06, 0.1), (0, 0, 0.95)))
    view = object_view(detection, CAMERA.backproject(depth), CAMERA, ModelScenes(), 0.01)
    top = next(f for f in cuboid_faces(detection.cuboid) if f.normal @ [0, 0, -1.0] > 0.99)
    assert top.depth == pytest.approx(0.1) and top.center[2] == pytest.approx(0.9)
    moved = corrected_face(top, view)
    assert moved.center[2] == pytest.approx(0.908, abs=5e-4)
    assert moved.depth == pytest.approx(0.092, abs=5e-4)


def test_a_taller_cuboid_sharing_a_lower_ones_volume_on_the_table_stands_on_it():
    """A 10 x 10 x 3 cm flat box on the table (1 m below the camera), and a 6 x 6 cm box 8 cm tall lying
    on it, half over its edge, whose cuboid (fitted to what the camera sees) goes down to the table:
    the two cuboids share 5 x 6 x 3 = 90 cm3, 30 % of the flat box's 300 cm3, which solid bodies cannot,
    so the tall box stands on the flat one and the flat one is not free. Standing beside the flat box,
    touching it or sharing 0.5 cm of its width (3 %), the tall box leaves it free."""
    pose = make_transform(np.diag([1.0, -1.0, -1.0]), [0, 0, 1.0])  # world z up, camera z down
    planner = MultimodalPlanner(load_gripper("hcg"))
    flat = Detection("flat", "box", _box((0.1, 0.1, 0.03), (0.0, 0.0, 0.985)))
    for x0, expected in ((0.0, 0.0), (0.05, 1.0), (0.045, 1.0)):
        depth = _depth_scene([((-0.05, 0.05, -0.05, 0.05), 0.97), ((x0, x0 + 0.06, -0.03, 0.03), 0.89)])
        capture = Capture(
            "pile", 0, np.full((*depth.shape, 3), 128, np.uint8), depth, CAMERA, T_world_camera=pose
        )
        tall = Detection("tall", "box", _box((0.06, 0.06, 0.11), (x0 + 0.03, 0.0, 0.945)))
        plan = planner.plan(capture, [flat, tall])
        free = {o["object_id"]: o["scores"]["free"] for o in plan.objects}
        assert free == {"flat": expected, "tall": 1.0}, x0


def test_d_aff_is_two_thirds_of_the_height_under_each_grasp():
    """A 6 x 12 cm box on the table 1 m below the camera, its cuboid 3 cm tall, whose top is stepped:
    4 cm of its length at 3 cm above the table, the other 8 cm at 2.5 cm. The face moves onto the
    lower, larger level (2.5 cm high), but a pinch on the higher step has 3 cm under it: d_aff there is
    2/3 x 3 = 2 cm, on the lower level 2/3 x 2.5 = 1.67 cm."""
    pose = make_transform(np.diag([1.0, -1.0, -1.0]), [0, 0, 1.0])  # world z up, camera z down
    depth = _depth_scene([((-0.03, 0.03, -0.06, -0.02), 0.970), ((-0.03, 0.03, -0.02, 0.06), 0.975)])
    capture = Capture(
        "step", 0, np.full((*depth.shape, 3), 128, np.uint8), depth, CAMERA, T_world_camera=pose
    )
    box = Detection("0", "box", _box((0.06, 0.12, 0.03), (0.0, 0.0, 0.985)))
    options = MultimodalOptions(modalities=("two_finger",), max_grasps_per_object=0)
    plan = MultimodalPlanner(load_gripper("panda"), options).plan(capture, [box])
    pinches = [g for g in plan.grasps if g.modality == "two_finger"]
    high = [g.scores["affordance_depth_m"] for g in pinches if g.position[1] < -0.035]
    low = [g.scores["affordance_depth_m"] for g in pinches if g.position[1] > 0.0]
    assert high and low
    assert np.allclose(high, 0.02, atol=5e-4) and np.allclose(low, 0.025 * 2 / 3, atol=5e-4)
