"""Ground truth given as points (real datasets): hand-made grasps on the real frames with answers known
from the objects' published geometry, and `evaluate` scoring the real captures."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from graspctl.core.grasp import Grasp, GraspPlan
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.grippers.registry import load_gripper
from graspctl.io.grasp_json import write_grasps
from graspctl.io.sources import open_captures
from graspctl.pipeline.segmentation import SegmentOptions, fit_table_plane
from graspctl.reports.grasp_checks import CheckOptions, check_grasp
from graspctl.reports.points_truth import PointsGroundTruthScene, measured_rest, object_points
from tests.conftest import shared_data


def _capture(dataset: str, capture_id: str | None = None):
    for capture in open_captures(shared_data(dataset)).captures():
        if capture_id is None or capture.id == capture_id:
            return capture
    raise AssertionError(f"{dataset} has no capture {capture_id}")


def _scene(capture) -> PointsGroundTruthScene:
    return PointsGroundTruthScene(
        capture.labels, measured_rest(capture, capture.labels, capture.instance_mask)
    )


def _up(capture) -> np.ndarray:
    """The table's normal, fitted to the measured depth (these datasets give no world pose)."""
    points = capture.intrinsics.backproject(capture.depth)
    return fit_table_plane(points, np.isfinite(capture.depth), None, SegmentOptions())[:3]


def _box_axes(capture, object_id: str, up: np.ndarray):
    """A box-shaped object's axes from its model points (object frame), in the camera frame: the one
    closest to `up` first (made to point up), then the shorter and the longer of the other two, with the
    extents along them and the box's centre."""
    obj = capture.labels.by_id(object_id)
    local = np.asarray(obj.points)
    centre_local = (local.min(axis=0) + local.max(axis=0)) / 2
    extents = np.ptp(local, axis=0)
    axes = obj.pose[:3, :3]
    vertical = int(np.argmax(np.abs(axes.T @ up)))
    sign = np.sign(axes[:, vertical] @ up)
    others = sorted((k for k in range(3) if k != vertical), key=lambda k: extents[k])
    centre = obj.pose[:3, :3] @ centre_local + obj.pose[:3, 3]
    return (
        sign * axes[:, vertical],
        axes[:, others[0]],
        axes[:, others[1]],
        extents[[vertical, *others]],
        centre,
    )


def _pinch(up, across, centre, height, top_depth_m, opening_m) -> Grasp:
    """A two-finger grasp from straight above closing along `across`, the pads' centres `top_depth_m`
    below the top face."""
    approach = -up
    binormal = across - (across @ up) * up
    binormal /= np.linalg.norm(binormal)
    axis = np.cross(binormal, approach)
    position = centre + up * (height / 2 - top_depth_m)
    return Grasp(
        "2:061_foam_brick",
        "two_finger",
        position,
        np.column_stack([axis, binormal, approach]),
        1.0,
        opening_m=opening_m,
    )


def _brick_pinch_axes(capture, up):
    """The standing foam brick's axes: `across` the horizontal axis more square to the line to the mug
    it stands against (fingers closing along it stay clear of the mug), `towards` the other."""
    _, first, second, extents, centre = _box_axes(capture, "2:061_foam_brick", up)
    mug = object_points(capture.labels.by_id("1:025_mug")).mean(axis=0) - centre
    if abs(first @ mug) > abs(second @ mug):
        first, second = second, first
        extents = extents[[0, 2, 1]]
    return first, second, extents, centre


def test_a_top_down_pinch_across_the_real_foam_brick():
    """YCB-Video's foam brick (5 x 5 x 7.8 cm, standing) by its published model points and pose: a Panda
    pinch from above across a 5 cm side, pads 1.5 cm below the top, 1 cm wider than the brick, is valid;
    5 cm higher the fingers close on nothing; with half the opening the pads come down on the brick;
    closing towards the mug it stands against, a finger comes down on the mug."""
    capture = _capture("ycb-video")
    scene = _scene(capture)
    assert scene.kind == "points" and scene.ids[-1] == "measured"
    up = _up(capture)
    across, towards, extents, centre = _brick_pinch_axes(capture, up)
    assert np.sort(extents) == pytest.approx([0.05, 0.05, 0.078], abs=0.004)
    panda, options = load_gripper("panda"), CheckOptions()
    opening = extents[1] + 0.01

    def verdict(closing, depth, width):
        return check_grasp(_pinch(up, closing, centre, extents[0], depth, width), scene, panda, options)

    good = verdict(across, 0.015, opening)
    assert good.valid and good.target == "2:061_foam_brick", good.reason
    high = verdict(across, -0.035, opening)
    assert not high.valid and "closes on nothing" in high.reason
    narrow = verdict(across, 0.015, opening / 2)
    assert not narrow.valid and "2:061_foam_brick on the way down" in narrow.reason
    blocked = verdict(towards, 0.015, extents[2] + 0.01)
    assert not blocked.valid and "1:025_mug on the way down" in blocked.reason


def test_a_cup_on_the_real_cheezit_top_and_off_its_edge():
    """6-DoF GraspNet's cheez-it box by its own published points: the Schmalz 30 mm cup at the middle of
    the box's top (the object's highest points) seals; 3 cm beyond the top's narrow edge it does not."""
    capture = _capture("6dof-graspnet", "cheezit")
    scene = _scene(capture)
    up = _up(capture)
    points = object_points(capture.labels.objects[0])
    heights = points @ up
    top = points[heights > heights.max() - 0.004]
    centre = np.median(top, axis=0)
    flat = top - centre
    spread = np.linalg.svd(flat - flat.mean(axis=0), full_matrices=False)[2]
    narrow = spread[1] - (spread[1] @ up) * up  # across the top's short side (the box's thickness)
    narrow /= np.linalg.norm(narrow)
    axis = np.cross(narrow, -up)
    rotation = np.column_stack([axis, narrow, -up])
    schmalz, options = load_gripper("schmalz"), CheckOptions()
    on_top = check_grasp(Grasp("0:cheezit", "suction", centre, rotation, 1.0), scene, schmalz, options)
    assert on_top.valid and on_top.target == "0:cheezit", on_top.reason
    half_width = np.ptp(flat @ narrow) / 2
    off = centre + narrow * (half_width + 0.03)
    beyond = check_grasp(Grasp("0:cheezit", "suction", off, rotation, 1.0), scene, schmalz, options)
    assert not beyond.valid


def test_points_scene_casts_onto_the_published_points():
    """A ray straight at the brick's centre from 20 cm out lands on its surface: the hit lies within a
    ball's radius of a published point, and no published point lies on the ray before it."""
    capture = _capture("ycb-video")
    scene = _scene(capture)
    points = object_points(capture.labels.by_id("2:061_foam_brick"))
    centre = points.mean(axis=0)
    direction = centre / np.linalg.norm(centre)  # from the camera through the brick's centre
    origin = centre - 0.2 * direction
    t, names, normals = scene.cast(origin[None], direction, 0.3)
    assert names == ["2:061_foam_brick"]
    hit = origin + t[0] * direction
    assert np.linalg.norm(points - hit, axis=1).min() <= scene.radius[0] + 1e-9
    along = (points - origin) @ direction
    across = np.linalg.norm((points - origin) - along[:, None] * direction, axis=1)
    assert not ((across < 0.001) & (along < t[0] - scene.radius[0])).any()
    assert normals[0] @ direction < -0.5  # facing the ray


def _unevenly_sampled_box() -> PointsGroundTruthScene:
    """A 6 x 6 x 3 cm box whose top face lies in the plane z = 0.5 m (the camera looking down +z at
    it), sampled as a model's vertices are: every 1 mm along its edges, every 10 mm inside its faces
    (holes 7 mm from the nearest point: wider than a point's ball and the gap retry's)."""
    half = np.array([0.03, 0.03, 0.015])
    points = []
    for axis in range(3):
        u, v = [k for k in range(3) if k != axis]
        inner = np.stack(np.meshgrid(*[np.arange(-h + 0.005, h - 0.004, 0.01) for h in half[[u, v]]]), -1)
        for side in (-1, 1):
            face = np.zeros((inner.size // 2, 3))
            face[:, [u, v]] = inner.reshape(-1, 2)
            face[:, axis] = side * half[axis]
            points.append(face)
            for w, other in ((u, v), (v, u)):
                edge = np.arange(-half[w], half[w] + 1e-9, 0.001)
                for end in (-1, 1):
                    line = np.zeros((len(edge), 3))
                    line[:, w], line[:, other], line[:, axis] = edge, end * half[other], side * half[axis]
                    points.append(line)
    box = np.unique(np.vstack(points).round(6), axis=0)
    pose = np.eye(4)
    pose[2, 3] = 0.515  # the box's centre: its top (the -z face, towards the camera) at z = 0.5
    return PointsGroundTruthScene(SceneLabels([ObjectLabel("box", "box", pose, points=box)]))


def test_sparse_faces_of_published_points_are_closed_without_thickening():
    """Rays down the middle of the sparse top face's grid cells (7 mm from any point) land on the top
    at z = 0.5 m; a ray 5 mm above the top and parallel to it (a fingertip passing over a face) and a
    ray 5 mm outside the box's side land nowhere."""
    scene = _unevenly_sampled_box()
    centres = np.array([[x, y] for x in (-0.02, 0.0, 0.02) for y in (-0.02, 0.0, 0.02)])
    origins = np.column_stack([centres, np.full(len(centres), 0.45)])
    t, names, normals = scene.cast(origins, np.array([0.0, 0.0, 1.0]), 0.1)
    assert names == ["box"] * len(centres)
    assert t == pytest.approx(np.full(len(centres), 0.05), abs=0.0005)
    assert np.abs(normals[:, 2]) == pytest.approx(np.ones(len(centres)), abs=1e-3)
    over, names_over, _ = scene.cast(np.array([[-0.05, 0.0, 0.495]]), np.array([1.0, 0, 0]), 0.1)
    assert names_over == [None] and not np.isfinite(over[0])
    outside, names_out, _ = scene.cast(np.array([[0.035, 0.0, 0.45]]), np.array([0, 0, 1.0]), 0.1)
    assert names_out == [None] and not np.isfinite(outside[0])


def _measured_plane(spacing: float, hole: float = 0.0) -> PointsGroundTruthScene:
    """A measured surface alone (no labelled object near it): the plane z = 0.5 m in the camera frame,
    10 x 10 cm, sampled every `spacing`, less a square hole `hole` wide at its centre."""
    grid = np.arange(-0.05, 0.05 + 1e-9, spacing)
    x, y = (a.ravel() for a in np.meshgrid(grid, grid))
    keep = (np.abs(x) > hole / 2) | (np.abs(y) > hole / 2)
    rest = np.column_stack([x[keep], y[keep], np.full(keep.sum(), 0.5)])
    far = np.eye(4)
    far[:3, 3] = (1.0, 1.0, 1.0)
    labels = SceneLabels([ObjectLabel("far", "far", far, points=np.zeros((1, 3)))])
    return PointsGroundTruthScene(labels, rest)


def test_a_ray_stopping_above_a_measured_surface_does_not_meet_it():
    """A densely measured plane (1 mm apart; the points' balls 2 mm): a fingertip's ray coming straight
    down and stopping 3.5 mm above it meets nothing, though the retry for gaps tries balls twice as
    large; one stopping 1.5 mm above it touches it; one going on meets it at the plane."""
    scene = _measured_plane(0.001)
    down = np.array([0.0, 0.0, 1.0])
    start = np.array([[0.0003, 0.0004, 0.4]])
    assert scene.radius[-1] == pytest.approx(0.002)
    stopping, names, _ = scene.cast(start, down, 0.0965)
    assert names == [None] and not np.isfinite(stopping[0])
    touching, names, _ = scene.cast(start, down, 0.0985)
    assert names == ["measured"] and touching[0] == pytest.approx(0.098, abs=0.0006)  # 2 mm short
    through, names, _ = scene.cast(start, down, 0.2)
    assert names == ["measured"] and through[0] == pytest.approx(0.1, abs=0.0005)


def test_a_ray_through_a_gap_in_the_measured_surface_meets_it():
    """The same plane sampled every 2 mm (balls of 3 mm) with an 8 mm hole: a ray down the hole's
    middle passes 4 mm or more from every point, misses the balls, and is caught by the retry's wider
    discs at the plane's depth; a ray parallel to the plane 4 mm above it meets nothing."""
    scene = _measured_plane(0.002, hole=0.0085)
    t, names, _ = scene.cast(np.array([[0.0, 0.0, 0.4]]), np.array([0.0, 0.0, 1.0]), 0.2)
    assert names == ["measured"] and t[0] == pytest.approx(0.1, abs=0.001)
    over, names, _ = scene.cast(np.array([[-0.04, 0.0, 0.496]]), np.array([1.0, 0.0, 0.0]), 0.08)
    assert names == [None] and not np.isfinite(over[0])


def test_a_pinch_square_to_the_line_of_sight_meets_the_seen_outline():
    """On a body whose points cover the seen side only, a contact reached moving towards the camera
    (a finger closing on the body from behind) is unobserved; one reached moving square to the line of
    sight, or 10 degrees off it (a pinch under a camera looking down), lies on the outline the camera
    saw edge-on and is observed."""
    pose = np.eye(4)
    seen = ObjectLabel("seen", "seen", pose, points=np.array([[0.0, 0.0, 0.5]]), points_partial=True)
    scene = PointsGroundTruthScene(SceneLabels([seen]))
    contact = np.array([[0.0, 0.0, 0.5]])
    towards_camera = np.array([0.0, -np.sin(np.radians(45)), -np.cos(np.radians(45))])
    slightly = np.array([np.cos(np.radians(10)), 0.0, -np.sin(np.radians(10))])
    assert scene.unobserved(contact, ["seen"], towards_camera).tolist() == [True]
    assert scene.unobserved(contact, ["seen"], np.array([1.0, 0.0, 0.0])).tolist() == [False]
    assert scene.unobserved(contact, ["seen"], slightly).tolist() == [False]


def test_a_cup_on_the_real_foam_brick_top_lands_on_its_sparse_points():
    """YCB-Video's foam brick model points leave a 12 mm hole in the middle of its top: the Schmalz
    30 mm cup straight down on the top's centre still lands on the brick and seals."""
    capture = _capture("ycb-video")
    scene = _scene(capture)
    up, _, _, extents, centre = _box_axes(capture, "2:061_foam_brick", _up(capture))
    across = np.cross(up, [1.0, 0, 0])
    across /= np.linalg.norm(across)
    rotation = np.column_stack([np.cross(across, -up), across, -up])
    top = centre + up * extents[0] / 2
    cup = check_grasp(
        Grasp("2:061_foam_brick", "suction", top, rotation, 1.0),
        scene,
        load_gripper("schmalz"),
        CheckOptions(),
    )
    assert cup.valid and cup.target == "2:061_foam_brick", cup.reason


def test_dexnet_foreground_components_are_the_labelled_objects():
    """Dex-Net's frame 0 foreground mask has four connected components: four objects known by points."""
    capture = _capture("dexnet-clutter", "0")
    assert [o.object_id for o in capture.labels.objects] == ["1", "2", "3", "4"]
    for obj in capture.labels.objects:
        pixels = capture.instance_mask == obj.instance_id
        assert len(obj.points) == int((pixels & np.isfinite(capture.depth)).sum())
        assert obj.points_partial


def _evaluate(tmp_path, dataset: str, capture_id: str, grasp: Grasp, gripper: str) -> dict:
    out = tmp_path / dataset / "grasps"
    out.mkdir(parents=True)
    plan = GraspPlan(capture_id, "hand-made", gripper, [grasp], timing_s={"total": 0.1})
    write_grasps(out / f"{capture_id}.grasps.json", plan)
    command = ["evaluate", out, "--labels", shared_data(dataset), "-o", tmp_path / dataset / "rep", "--json"]
    run = subprocess.run(
        [sys.executable, "-m", "graspctl", *map(str, command)], capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr
    (row,) = [r for r in json.loads(run.stdout)["rows"] if r["kind"] == "grasps"]
    return row


def test_evaluate_scores_real_captures_by_their_points(tmp_path):
    """`evaluate` on the real YCB-Video frame: the row says `ground_truth: points`, and the hand-made
    valid pinch above scores 1, the one 5 cm too high 0."""
    capture = _capture("ycb-video")
    up = _up(capture)
    across, _, extents, centre = _brick_pinch_axes(capture, up)
    good = _pinch(up, across, centre, extents[0], 0.015, extents[1] + 0.01)
    row = _evaluate(tmp_path / "good", "ycb-video", "000001", good, "panda")
    assert row["ground_truth"] == "points" and row["success_rate"] == 1.0
    high = _pinch(up, across, centre, extents[0], -0.035, extents[1] + 0.01)
    assert _evaluate(tmp_path / "high", "ycb-video", "000001", high, "panda")["success_rate"] == 0.0


def test_a_graspnet_frame_is_scored_by_its_poses_alone(tmp_path):
    """The GraspNet-1Billion example frame labels nine objects by pose only (meta.mat, no models): a
    grasp centred on an object's origin is aimed at it; the same grasp slid 20 % of the way towards the
    camera (the same pixel, inside the workspace, about 9 cm off) is not; one on a pixel outside the
    workspace mask is not; `evaluate` says `ground_truth: pose`."""
    from graspctl.reports.evaluate import load_ground_truth
    from graspctl.reports.pose_truth import check_by_pose

    ground = load_ground_truth(shared_data("graspnet-example")).by_capture["graspnet-example"]
    assert ground.labels.ground_truth_kind == "pose" and len(ground.labels.objects) == 9
    target = ground.labels.objects[4]
    origin = target.pose[:3, 3]
    down = np.column_stack([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    on = check_by_pose(Grasp("x", "two_finger", origin, down, 1.0), ground)
    assert on.valid and on.target == target.object_id, on.reason
    nearer = check_by_pose(Grasp("x", "two_finger", 0.8 * origin, down, 1.0), ground)
    assert not nearer.valid and "cm from" in nearer.reason
    assert ground.workspace_mask is not None and not ground.workspace_mask[0, 0]
    corner = ground.intrinsics.backproject(np.full((1, 1), 0.45))[0, 0]  # pixel (0, 0) at 0.45 m
    outside = check_by_pose(Grasp("x", "two_finger", corner, down, 1.0), ground)
    assert not outside.valid and "outside the workspace mask" in outside.reason
    row = _evaluate(
        tmp_path, "graspnet-example", "graspnet-example", Grasp("x", "two_finger", origin, down, 1.0), "panda"
    )
    assert row["ground_truth"] == "pose" and row["success_rate"] == 1.0
