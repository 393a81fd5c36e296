"""The geometric vision module: crafted scenes with known answers, the real YCB-Video frame, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from graspctl.core.capture import Capture
from graspctl.core.cuboid import Cuboid
from graspctl.core.cuboid_metrics import iou_3d
from graspctl.core.detection import Detection
from graspctl.core.meshes import box, cylinder
from graspctl.core.transforms import make_transform
from graspctl.io.sources import open_captures
from graspctl.pipeline.segmentation import SegmentOptions, main_parts, segment, workspace_frame
from graspctl.reports.detection_metrics import evaluate_capture
from graspctl.synth.generate import D435_COLOR, SynthOptions, write_dataset
from graspctl.synth.presets import look_at, table
from graspctl.synth.render import Body, render
from tests.conftest import shared_data


def _scene(mesh, pose, metallic_mask=None) -> tuple[Capture, np.ndarray]:
    """One object on the table, seen from 0.6 m at a 20 degree tilt, clean depth."""
    T_world_camera = look_at(np.array([0.0, -0.2, 0.57]), np.zeros(3), np.pi / 2)
    bodies = [Body(table().mesh, (150, 115, 80), 0), Body(mesh.transformed(pose), (200, 60, 40), 1)]
    view = render(bodies, D435_COLOR, T_world_camera)
    capture = Capture("0", 0, view.color, view.depth, D435_COLOR, T_world_camera)
    capture.metallic_mask = metallic_mask(view) if metallic_mask else None
    return capture, view.instances


def test_a_box_on_the_table_gives_its_cuboid_and_a_flat_top():
    size = (0.08, 0.12, 0.05)
    pose = make_transform(np.eye(3), [0.02, 0.01, 0.025])
    capture, _ = _scene(box(size), pose)
    result = segment(capture)
    assert len(result.detections) == 1
    (found,) = result.detections
    truth = Cuboid.from_pose_extents(np.eye(3), [0.02, 0.01, 0.025], size)
    camera_truth = Cuboid(
        (truth.corners - capture.T_world_camera[:3, 3]) @ capture.T_world_camera[:3, :3],
        (truth.centroid - capture.T_world_camera[:3, 3]) @ capture.T_world_camera[:3, :3],
    )
    assert sorted(found.cuboid.extents) == pytest.approx(sorted(size), abs=0.006)
    assert iou_3d(found.cuboid, camera_truth) > 0.85
    assert found.top_flat is True and found.metallic is False
    up = capture.T_world_camera[2, :3]
    assert result.table_plane[:3] == pytest.approx(up, abs=0.01)
    assert result.table_plane[3] == pytest.approx(capture.T_world_camera[2, 3], abs=0.003)


def test_a_lying_can_has_a_curved_top():
    lying = make_transform(np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]), [0, 0, 0.035])
    capture, _ = _scene(cylinder(0.035, 0.12, 64, 12), lying)
    (found,) = segment(capture).detections
    assert found.top_flat is False
    assert sorted(found.cuboid.extents) == pytest.approx([0.07, 0.07, 0.12], abs=0.008)


def test_metallic_flag_needs_the_mask_inside_the_object_contour():
    pose = make_transform(np.eye(3), [0, 0, 0.02])
    on_object, _ = _scene(box((0.1, 0.1, 0.04)), pose, lambda view: view.instances == 1)
    assert segment(on_object).detections[0].metallic is True
    # a material network that marks the table around the object, not the object: no metal
    around, _ = _scene(box((0.1, 0.1, 0.04)), pose, lambda view: view.instances == 0)
    assert segment(around).detections[0].metallic is False


def test_real_ycb_video_frame_finds_the_three_labelled_objects():
    capture = next(open_captures(shared_data("ycb-video")).captures())
    result = segment(capture)
    scored = evaluate_capture(capture.id, result.detections, capture.labels, capture.instance_mask)
    found = {o.class_name: o for o in scored.objects}
    assert set(found) == {"009_gelatin_box", "025_mug", "061_foam_brick"}
    for name, obj in found.items():
        assert obj.detection is not None, name
        assert obj.iou3d > 0.5, (name, obj.iou3d)
        assert obj.mask_iou > 0.35, (name, obj.mask_iou)


def test_segment_then_evaluate_on_a_tabletop_dataset(tmp_path):
    dataset = write_dataset(tmp_path / "ds", SynthOptions("tabletop", count=4, seed=21))

    def graspctl(*args):
        return subprocess.run(
            [sys.executable, "-m", "graspctl", *map(str, args)], capture_output=True, text=True, timeout=300
        )

    run = graspctl("segment", dataset, "-o", tmp_path / "det", "-q")
    assert run.returncode == 0, run.stderr
    assert len(list((tmp_path / "det").glob("*.detections.json"))) == 4
    run = graspctl("evaluate", tmp_path / "det", "--labels", dataset, "-o", tmp_path / "rep", "--json")
    (row,) = json.loads(run.stdout)["rows"]
    assert row["planner"] == "segment" and row["n"] == 4
    assert row["recall"] >= 0.9 and row["iou3d_mean"] >= 0.65


def test_a_corrupt_capture_is_reported_and_the_others_are_segmented(tmp_path):
    dataset = write_dataset(tmp_path / "ds", SynthOptions("tabletop", count=3, seed=8, objects="parametric"))
    (dataset / "captures" / "000001.depth.png").write_bytes(b"not a png")
    run = subprocess.run(
        [sys.executable, "-m", "graspctl", "segment", str(dataset), "-o", str(tmp_path / "det"), "-q"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 1, run.stderr  # finished, but a capture was lost
    assert sorted(p.name for p in (tmp_path / "det").glob("*.json")) == [
        "000000.detections.json",
        "000002.detections.json",
        "failures.json",
    ]
    assert "capture 000001" in run.stderr and "000001.depth.png" in run.stderr
    failures = json.loads((tmp_path / "det" / "failures.json").read_text())["failures"]
    assert [f["capture"] for f in failures] == ["000001"] and "000001.depth.png" in failures[0]["reason"]


def test_a_box_standing_against_a_robot_base_is_found_on_the_real_graspnet_frame():
    """GraspNet-1Billion's example frame: the cracker box (object 1, 6 x 16 x 21 cm) stands on the
    table's edge against the robot's base, whose top is as high as the box's. Segmented alone, the box
    is one detection holding its labelled origin (meta.mat pose), no longer than the box, with a flat
    top; the robot's base, beside the table, is no detection."""
    from graspctl.io.sources import every_capture, open_captures
    from graspctl.pipeline.segmentation import segment

    (capture,) = every_capture(open_captures(shared_data("graspnet-example")))
    origin = capture.labels.by_id("0:graspnet_001").pose[:3, 3]
    u, v = np.floor(capture.intrinsics.project(origin[None])[0]).astype(int)
    detections = segment(capture).detections
    (box_detection,) = [d for d in detections if d.mask is not None and d.mask[v, u]]
    assert box_detection.cuboid.extents.max() < 0.25
    assert box_detection.cuboid.contains(origin[None], tol=0.01)[0]
    assert box_detection.top_flat
    assert all(d.cuboid.extents.max() < 0.25 for d in detections)


def test_the_cuboid_turns_with_the_objects_upper_part():
    """A 20 x 2 cm bar 5 cm high lying along x on a low 16 cm square plate turned 45 degrees (a tool on
    its base, as a drill's body stands above its battery): the footprint's minimum-area rectangle is
    the plate's diamond, turned 45 degrees, but fingers close on the bar. The cuboid follows the bar,
    along x, and still spans the whole footprint (the diamond's 22.6 cm diagonals)."""
    from graspctl.pipeline import segmentation

    rng = np.random.default_rng(0)
    square = rng.uniform(-0.08, 0.08, (4000, 2))
    turn = np.array([[np.cos(np.pi / 4), -np.sin(np.pi / 4)], [np.sin(np.pi / 4), np.cos(np.pi / 4)]])
    plate = np.column_stack([square @ turn.T, np.full(len(square), 0.01)])
    bar = np.column_stack([rng.uniform(-0.1, 0.1, 1500), rng.uniform(-0.01, 0.01, 1500), np.full(1500, 0.05)])
    world = np.vstack([plate, bar])
    camera_height = 1.0  # camera 1 m above the table, looking straight down: camera = (x, -y, 1 - z)
    points = np.column_stack([world[:, 0], -world[:, 1], camera_height - world[:, 2]])
    plane = np.array([0.0, 0.0, -1.0, camera_height])  # normal towards the camera
    size = (D435_COLOR.height, D435_COLOR.width)
    capture = Capture("0", 0, np.zeros((*size, 3), np.uint8), np.ones(size, np.float32), D435_COLOR)
    mask = np.ones(size, bool)
    found = segmentation._detection(
        "0", points, world[:, 2], np.zeros_like(points), mask, plane, capture, segmentation.SegmentOptions()
    )
    long_axis = found.cuboid.axes[:, int(np.argmax(np.abs(found.cuboid.axes[0, :2])))]
    assert abs(long_axis[0]) == pytest.approx(1.0, abs=0.01)  # along x, the bar
    assert sorted(found.cuboid.extents[:2]) == pytest.approx([0.226, 0.226], abs=0.01)


def test_only_points_over_the_tables_extent_can_be_objects():
    """A camera 1 m above a 40 cm table (plane z = 0 in the world, the camera looking straight down):
    points 10 cm up over the table's middle are over it; points as high just beyond its edge (a robot's
    base beside the table) are not; a table seen as a 2 cm sliver keeps its whole extent."""
    from graspctl.pipeline.segmentation import over_table, table_region

    rows, cols = np.mgrid[0:200, 0:200]
    x, y = (cols - 100) * 0.004, (rows - 100) * 0.004  # 4 mm a pixel, 80 cm across
    height = np.where((np.abs(x) > 0.2) | (np.abs(y) > 0.2), 0.1, 0.0)  # structure around the table
    height[90:110, 90:110] = 0.1  # an object on the table's middle
    points = np.stack([x, -y, 1.0 - height], axis=-1)
    plane = np.array([0.0, 0.0, -1.0, 1.0])
    table = height == 0.0
    inside = over_table(points, plane, table_region(table))
    assert inside[100, 100] and not inside[100, 195] and not inside[5, 5]
    sliver = np.zeros_like(table)
    sliver[100, 95:100] = True  # 2 cm of table: less than the 1 cm margin on each side leaves nothing
    assert over_table(points, plane, table_region(sliver))[100, 97]


def test_the_table_seen_in_pieces_is_the_whole_table():
    """The 40 cm table of the test above, seen past a 10 cm wall of objects standing across it at
    y = 4-14 cm: its part behind them (6 cm deep, a quarter of the 24 cm part in front) is table too,
    so a box 5 cm high standing there is over the table (the part in front alone does not reach it);
    a 2 x 2 pixel speck of plane-high points out on the structure is no part of the table."""
    from graspctl.pipeline.segmentation import over_table, table_region

    rows, cols = np.mgrid[0:200, 0:200]
    x, y = (cols - 100) * 0.004, (rows - 100) * 0.004
    height = np.where((np.abs(x) > 0.2) | (np.abs(y) > 0.2), 0.1, 0.0)
    height[(y >= 0.04) & (y < 0.14) & (np.abs(x) <= 0.2)] = 0.1  # the wall of objects
    height[140:146, 97:103] = 0.05  # the box behind it
    height[5:7, 5:7] = 0.0  # the speck
    points = np.stack([x, -y, 1.0 - height], axis=-1)
    plane = np.array([0.0, 0.0, -1.0, 1.0])
    region = table_region(height == 0.0)
    assert region is not None and region[148, 100] and region[100, 100] and not region[5, 5]
    inside = over_table(points, plane, region)
    assert inside[143, 100] and not inside[100, 195] and not inside[5, 5]
    in_front = region & (y < 0.04)
    assert not over_table(points, plane, in_front)[143, 100]


def test_the_row_extremes_span_the_whole_masks_convex_hull():
    """An L of pixels (a 40-row bar 10 wide, and a 10-row foot 50 wide) with a hole and stray pixels:
    the hull of each row's first and last pixel fills the same polygon as the hull of every pixel,
    and is 2 points a row."""
    import cv2

    from graspctl.pipeline.segmentation import row_extremes

    mask = np.zeros((60, 80), bool)
    mask[5:45, 10:20] = True
    mask[35:45, 10:60] = True
    mask[20:25, 12:15] = False  # a hole changes nothing
    mask[50, 70] = mask[2, 3] = True  # strays are hull vertices
    extremes = row_extremes(mask)
    assert extremes.shape == (2 * 42, 2)
    rows, cols = np.nonzero(mask)
    every = np.column_stack([cols, rows]).astype(np.int32)
    filled = [np.zeros(mask.shape, np.uint8) for _ in range(2)]
    cv2.fillConvexPoly(filled[0], cv2.convexHull(extremes), 1)
    cv2.fillConvexPoly(filled[1], cv2.convexHull(every), 1)
    assert np.array_equal(filled[0], filled[1]) and filled[0][mask].all()


def test_normals_of_a_tilted_plane_face_the_camera():
    """Points of the plane z = 1 + 0.5 x seen from the origin: its unit normal (-0.5, 0, 1) / 1.118,
    turned towards the camera (negative z), whichever way round the tangents are given; NaN where a
    tangent is unknown."""
    from graspctl.core.camera import facing_normals

    x, y = np.meshgrid(np.linspace(-0.2, 0.2, 9), np.linspace(-0.1, 0.1, 5))
    points = np.stack([x, y, 1 + 0.5 * x], axis=-1)
    along_cols, along_rows = np.zeros_like(points), np.zeros_like(points)
    along_cols[:, 1:-1] = points[:, 2:] - points[:, :-2]
    along_rows[1:-1] = points[2:] - points[:-2]
    along_rows[0] = np.nan
    expected = np.array([0.5, 0.0, -1.0]) / np.sqrt(1.25)
    for first, second in ((along_cols, along_rows), (along_rows, along_cols)):
        normals = facing_normals(first, second, points)
        assert np.allclose(normals[1:-1, 1:-1], expected)
        assert np.isnan(normals[0]).all()


def test_the_robot_coming_into_view_is_no_object_on_the_real_dexnet_frame():
    """Dex-Net's clutter frame 0: the robot's hardware stands along the bottom edge, 15 cm above the
    board, entering the view from beyond it. The right-hand part reaches past the board's extent and
    is no detection at all; the left-hand part, over the board, is cut by the image border, and the
    multimodal planner gives such objects no grasp, so no suction cup lands on the robot."""
    from graspctl.grippers.registry import load_gripper
    from graspctl.io.sources import every_capture
    from graspctl.pipeline.multimodal import MultimodalPlanner

    capture = next(c for c in every_capture(open_captures(shared_data("dexnet-clutter"))) if c.id == "0")
    detections = segment(capture).detections
    assert not any(d.mask is not None and d.mask[455, 500] for d in detections)  # the right-hand part
    (left,) = [d for d in detections if d.mask is not None and d.mask[455, 150]]
    assert left.truncated
    plan = MultimodalPlanner(load_gripper("schmalz")).plan(capture, detections)
    assert all(not next(d for d in detections if d.object_id == g.object_id).truncated for g in plan.grasps)


def test_a_masks_strip_on_the_object_below_is_left_out_and_its_own_rim_kept():
    # heights above the table: a 40 x 40 px object face whose upper edge (row 20) stands 10 cm up,
    # going down 1 mm per row; its mask bleeds across a gap of unsteady pixels onto a 4 px strip of
    # the object it stands beside, 4 cm high (6 cm below where they meet: a step of more than 12 mm);
    # a 3 x 3 px speck of its own rim, above its upper edge at 10.5 cm, and a 40 x 2 px sliver of its
    # top seen at a grazing angle, at its edge's height, are cut off from it by unsteady rows too
    height = np.full((80, 80), np.nan)
    mask = np.zeros((80, 80), bool)
    height[20:60, 20:60] = 0.10 - 0.001 * np.arange(40)[:, None]
    height[20:60, 62:66] = 0.04
    height[15:18, 30:33] = 0.105
    height[17:19, 40:60] = 0.10
    mask[20:60, 20:60] = mask[20:60, 62:66] = mask[15:18, 30:33] = mask[17:19, 40:60] = True
    mask[19, :] = False  # the unsteady row between the face and what lies above its edge
    kept = main_parts(mask, height, share=0.3, step_m=0.012)
    assert kept[20:60, 20:60].all() and kept[15:18, 30:33].all() and kept[17:19, 40:60].all()
    assert not kept[:, 62:66].any()
    assert kept.sum() == 40 * 40 + 9 + 40
    # a part as large as a tenth of the largest is a main part, wherever it lies; share 0 keeps all
    assert main_parts(mask, height, share=0.1, step_m=0.012).sum() == mask.sum()
    assert main_parts(mask, height, share=0.0, step_m=0.012).sum() == mask.sum()


def test_a_tall_object_at_the_image_border_is_no_structure_beyond_the_table():
    """A camera 1 m straight above a table that fills the image (0.5 mm a pixel there) sees the top of
    a box 25 cm high, 2.25 x 6 cm, cut by the left border. The table at both its ends lies within the
    1 cm margin of the table's seen extent (20 px from the border), and the depth smoothing's fringe
    lifts its pixels there above the threshold; it is table all the same (measured on the plane), so
    the box is an object, not an arm reaching in from beyond the table."""
    depth = np.full((320, 320), 1.0, np.float32)
    depth[80:240, 0:60] = 0.75
    capture = _looking_down(depth, np.full((320, 320, 3), 120, np.uint8))
    (detection,) = segment(capture).detections
    assert detection.truncated
    assert detection.cuboid.extents[2] == pytest.approx(0.25, abs=0.01)
    assert sorted(detection.cuboid.extents[:2]) == pytest.approx([0.0225, 0.06], abs=0.003)


def _looking_down(depth: np.ndarray, color: np.ndarray) -> Capture:
    """A capture from a camera 1 m straight above the table (depth 1.0), 0.5 mm a pixel there."""
    from graspctl.core.camera import CameraIntrinsics

    size = depth.shape[0]
    intrinsics = CameraIntrinsics(
        size, size, np.array([[2000.0, 0, size / 2], [0, 2000.0, size / 2], [0, 0, 1]])
    )
    T_world_camera = np.diag([1.0, -1.0, -1.0, 1.0])
    T_world_camera[2, 3] = 1.0
    return Capture("0", 0, color, depth.astype(np.float32), intrinsics, T_world_camera)


def test_two_boxes_split_by_a_flying_pixel_step_are_two_objects():
    """Two boxes of one colour side by side, 10 cm and 6.4 cm high, seen from 1 m above. A column of
    mixed pixels at their junction reads halfway (as a stereo sensor blends the two): two steps of
    18 mm, each under the 21 mm step size at 0.9 m, but 36 mm across the mixed pixel. They are two
    objects of their own heights."""
    depth = np.full((320, 320), 1.0)
    depth[100:220, 80:160] = 0.90
    depth[100:220, 161:240] = 0.936
    depth[100:220, 160] = 0.918
    tall, _ = _tall_and_low(depth)
    assert tall.mask[100:220, 80:160].mean() > 0.95 and not tall.mask[100:220, 161:240].any()


def _tall_and_low(depth: np.ndarray) -> tuple[Detection, Detection]:
    """The two detections of a 10 cm box left of column 160 and a 6.4 cm box right of it, seen from
    1 m above (`_looking_down`): two objects, each of its own height."""
    detections = segment(_looking_down(depth, np.full((320, 320, 3), 120, np.uint8))).detections
    (tall,) = [d for d in detections if d.mask[160, 120]]
    (low,) = [d for d in detections if d.mask[160, 200]]
    assert tall is not low
    assert tall.cuboid.extents[2] == pytest.approx(0.1, abs=0.004)
    assert low.cuboid.extents[2] == pytest.approx(0.064, abs=0.004)
    return tall, low


def test_two_boxes_with_a_sensor_hole_along_their_step_are_two_objects():
    """The boxes of test_two_boxes_split_by_a_flying_pixel_step_are_two_objects, 10 cm and 6.4 cm high,
    with a 2-pixel run of missing readings along their junction instead (a stereo sensor's hole beside
    an occluding edge). Across the hole the depth steps 36 mm, over the 21 mm step size at 0.9 m: two
    objects of their own heights, though the closing that bridges dropouts joins the two sides. The
    same hole inside one box's top, where the depth does not step, leaves it one object."""
    depth = np.full((320, 320), 1.0)
    depth[100:220, 80:160] = 0.90
    depth[100:220, 162:240] = 0.936
    depth[100:220, 160:162] = np.nan
    tall, low = _tall_and_low(depth)
    assert not tall.mask[100:220, 162:240].any() and not low.mask[100:220, 80:160].any()
    one = np.full((320, 320), 1.0)
    one[100:220, 80:240] = 0.90
    one[100:220, 160:162] = np.nan
    (box,) = segment(_looking_down(one, np.full((320, 320, 3), 120, np.uint8))).detections
    assert box.mask[160, 120] and box.mask[160, 200]
    # 160 x 120 pixels of 0.45 mm at 0.9 m, 0.1 m high
    assert sorted(box.cuboid.extents) == pytest.approx([0.054, 0.072, 0.1], abs=0.003)


def test_two_lids_meeting_in_a_groove_are_two_objects_though_they_form_a_ridge():
    """A red and a blue lid, each 4 x 6 cm, tilted towards each other like a roof: height
    0.06 - 0.3 |x| m, less a smooth groove 8 mm deep where they meet (a Gaussian of 1 cm). As wholes
    the two look like the faces of one convex ridge (each rises towards the other by 4 mm on average),
    but where they meet the surface falls into the groove on both sides: a concave junction, two
    objects. Each detection holds one lid (the blue one less the edge band its neighbour takes)."""
    x = (np.arange(320) + 0.5 - 160) / 2000 * 0.95  # at the lids' depth
    across, along = np.meshgrid(x, x)
    height = 0.06 - 0.3 * np.abs(across) - 0.008 * np.exp(-((across / 0.01) ** 2))
    lids = (np.abs(across) < 0.04) & (np.abs(along) < 0.03)
    red, blue = lids & (across < 0), lids & (across >= 0)
    color = np.full((320, 320, 3), 120, np.uint8)
    color[red], color[blue] = (200, 40, 40), (40, 40, 200)
    detections = segment(_looking_down(np.where(lids, 1.0 - height, 1.0), color)).detections
    assert len(detections) == 2
    reds = [(d.mask & red).sum() / red.sum() for d in detections]
    blues = [(d.mask & blue).sum() / blue.sum() for d in detections]
    assert max(reds) > 0.95 and min(reds) < 0.01
    assert max(blues) > 0.85 and min(blues) < 0.15
    assert np.argmax(reds) != np.argmax(blues)


def test_a_box_lying_on_another_gets_its_own_height():
    """Seen from 1 m straight above, an 8 x 6 cm box 3 cm high (red) lies on the middle of a
    16 x 12 cm box 10 cm high (grey): the geometric module gives the upper box a cuboid from the lower
    one's top (10 cm up) to its own (13 cm), not down to the table, and the lower box its 10 cm. (An
    object below that reaches higher than the lowest points of one on it is no support, as a mug's walls
    around its inside: test_real_ycb_video_frame_finds_the_three_labelled_objects.)"""
    depth = np.full((320, 320), 1.0)
    color = np.full((320, 320, 3), 120, np.uint8)
    depth[100:220, 80:240] = 0.90
    depth[130:190, 130:190] = 0.87
    color[130:190, 130:190] = (200, 40, 40)
    capture = _looking_down(depth, color)
    detections = segment(capture).detections
    (upper,) = [d for d in detections if d.mask[160, 160]]
    (lower,) = [d for d in detections if d.mask[110, 90]]
    heights = 1.0 - upper.cuboid.corners[:, 2]  # the camera looks straight down from 1 m
    assert heights.min() == pytest.approx(0.10, abs=0.005) and heights.max() == pytest.approx(0.13, abs=0.005)
    assert lower.cuboid.extents[2] == pytest.approx(0.10, abs=0.005)


def test_a_speck_over_the_bare_table_joins_no_object():
    """Seen from 1 m straight above, a 6 x 6 cm box 5 cm high stands in the middle of the table, and a
    3 x 3 pixel speck 3 cm from the box reads 5 cm above the table (a sensor's outlier). The speck is
    too small to be an object, and nothing above the table connects it to the box: no detection takes
    it in."""
    depth = np.full((320, 320), 1.0)
    depth[100:220, 100:220] = 0.95
    depth[37:40, 200:203] = 0.95
    detections = segment(_looking_down(depth, np.full((320, 320, 3), 120, np.uint8))).detections
    assert not any(d.mask[30:50].any() for d in detections)
    (box,) = [d for d in detections if d.mask[160, 160]]
    assert box.mask[100:220, 100:220].mean() > 0.95


def test_a_flat_top_is_flat_through_a_far_sensors_noise_and_a_lying_can_is_not():
    """Seen from 1 m straight above through depth noise of 3.5 mm RMS, correlated over about 8 pixels
    as a stereo sensor's matching window makes it (at that range such a sensor sees even the table as
    rough as that), a 6 x 6 cm box top 6 cm up is flat: it is no rougher than the table around it. A
    can of 3.3 cm radius lying on its side under the same noise is not: its top strip curves across
    by 1 / 3.3 cm."""
    rng = np.random.default_rng(0)
    box = np.full((320, 320), 1.0)
    box[100:220, 100:220] = 0.94
    across = (np.arange(320) + 0.5 - 160) / 2000  # metres at the table, 0.5 mm a pixel
    radius = 0.033
    curve = np.where(np.abs(across) < radius, radius + np.sqrt(np.clip(radius**2 - across**2, 0, None)), 0.0)
    can = np.full((320, 320), 1.0)
    can[:, 80:240] -= curve[:, None]
    for depth, flat in ((box, True), (can, False)):
        coarse = cv2.resize(rng.normal(0.0, 1.0, (40, 40)), (320, 320), interpolation=cv2.INTER_CUBIC)
        noisy = depth + 0.0035 * coarse / coarse.std()
        detections = segment(_looking_down(noisy, np.full((320, 320, 3), 120, np.uint8))).detections
        (found,) = [d for d in detections if d.mask[160, 160]]
        assert found.top_flat is flat


def test_a_workspace_box_in_the_world_frame_keeps_to_the_objects_standing_inside_it():
    """Two 6 x 6 x 5 cm boxes on the table, at world x = 0 and x = 0.15. A workspace box of x, y in
    [-0.08, 0.08] m (world frame, which the capture has) holds only the first: it is the one detection
    left, whole, and without the box both are found."""
    T_world_camera = look_at(np.array([0.0, -0.2, 0.57]), np.zeros(3), np.pi / 2)
    size = (0.06, 0.06, 0.05)
    bodies = [Body(table().mesh, (150, 115, 80), 0)] + [
        Body(box(size).transformed(make_transform(np.eye(3), [x, 0.0, 0.025])), (200, 60, 40), k + 1)
        for k, x in enumerate((0.0, 0.15))
    ]
    view = render(bodies, D435_COLOR, T_world_camera)
    capture = Capture("0", 0, view.color, view.depth, D435_COLOR, T_world_camera)
    to_world = capture.T_world_camera
    centres = [d.cuboid.centroid @ to_world[:3, :3].T + to_world[:3, 3] for d in segment(capture).detections]
    assert sorted(round(float(c[0]), 2) for c in centres) == pytest.approx([0.0, 0.15], abs=0.01)
    options = SegmentOptions(workspace=(-0.08, -0.08, -0.01, 0.08, 0.08, 0.3))
    (kept,) = segment(capture, options).detections
    centre = kept.cuboid.centroid @ to_world[:3, :3].T + to_world[:3, 3]
    assert centre[:2] == pytest.approx([0.0, 0.0], abs=0.01)
    assert sorted(kept.cuboid.extents) == pytest.approx(sorted(size), abs=0.006)


def test_the_table_frame_stands_below_the_camera_with_x_to_the_images_right():
    """A table 1 m below a camera tilted 30 degrees down from straight (normal (0, -1/2, -sqrt(3)/2) in
    the camera frame, towards the camera): the camera sits 1 m straight above the frame's origin, the
    camera's x laid on the table is the frame's x, and the optical axis meets the table tan(30 deg) =
    0.577 m ahead of the origin, along y."""
    normal = np.array([0.0, -0.5, -np.sqrt(3) / 2])
    frame = workspace_frame(np.append(normal, 1.0), None)

    def to_frame(point: np.ndarray) -> np.ndarray:
        return frame[:3, :3] @ point + frame[:3, 3]

    foot = -1.0 * normal
    assert to_frame(np.zeros(3)) == pytest.approx([0, 0, 1.0], abs=1e-9)
    assert to_frame(foot) == pytest.approx([0, 0, 0], abs=1e-9)
    assert to_frame(foot + np.array([0.1, 0, 0])) == pytest.approx([0.1, 0, 0], abs=1e-9)
    assert to_frame(np.array([0, 0, 2 / np.sqrt(3)])) == pytest.approx([0, np.tan(np.pi / 6), 0], abs=1e-9)
    world = make_transform(np.eye(3), [1.0, 2.0, 3.0])
    assert workspace_frame(np.append(normal, 1.0), world) == pytest.approx(world)


def test_a_table_frame_workspace_keeps_to_the_foam_brick_on_the_real_ycb_video_frame():
    """The YCB-Video frame has no world pose, so the box is in its table frame. With a 12 cm box around
    the foam brick's labelled origin (meta.mat pose), from the table up to 30 cm, one detection is left:
    it covers the brick's labelled pixels and hardly any of the gelatin box's or the mug's, and its
    centre lies in the box. Without the box all three objects are found."""
    capture = next(open_captures(shared_data("ycb-video")).captures())
    plain = segment(capture)
    frame = workspace_frame(plain.table_plane, None)
    labelled = {o.class_name: capture.instance_mask == o.instance_id for o in capture.labels.objects}
    brick = capture.labels.by_id("2:061_foam_brick").pose[:3, 3]
    x, y, _ = frame[:3, :3] @ brick + frame[:3, 3]
    low, high = np.array([x - 0.06, y - 0.06, -0.01]), np.array([x + 0.06, y + 0.06, 0.3])
    kept = segment(capture, SegmentOptions(workspace=(*low, *high))).detections

    def covered(detections: list[Detection], name: str) -> float:
        union = np.any([d.mask for d in detections if d.mask is not None], axis=0)
        return float((union & labelled[name]).sum() / labelled[name].sum())

    assert min(covered(plain.detections, name) for name in labelled) > 0.5
    assert len(kept) == 1 and covered(kept, "061_foam_brick") > 0.8
    assert covered(kept, "009_gelatin_box") < 0.05 and covered(kept, "025_mug") < 0.05
    centre = frame[:3, :3] @ kept[0].cuboid.centroid + frame[:3, 3]
    assert np.all(centre >= low) and np.all(centre <= high)


def test_a_workspace_that_is_not_six_ordered_numbers_is_one_line_and_exit_2(tmp_path):
    out = str(tmp_path / "out")
    for text, said in (("0,0,0,1,1", "six numbers"), ("0.2,0,0,0.1,1,1", "x0 must be below x1")):
        run = subprocess.run(
            [sys.executable, "-m", "graspctl", "segment", str(tmp_path), "--workspace", text, "-o", out],
            capture_output=True,
            text=True,
        )
        assert run.returncode == 2
        assert run.stderr.count("\n") == 1 and said in run.stderr and "workspace" in run.stderr
