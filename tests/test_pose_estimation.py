"""`estimate-poses`: known models' poses from detections, judged against the data's own poses (the
synthetic labels' meshes at their poses; YCB-Video's published poses with its own model points)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from graspctl.core import meshes
from graspctl.core.cuboid import Cuboid
from graspctl.core.detection import Detection
from graspctl.grippers.registry import load_gripper
from graspctl.io.detections_json import DetectionSet, read_detections, write_detections
from graspctl.io.mesh_files import read_mesh, write_mesh_ply
from graspctl.io.sources import open_captures
from graspctl.pipeline.gt_detections import detections_from_labels
from graspctl.pipeline.planning import PlanRequest, plan_source
from graspctl.pipeline.pose_estimation import (
    ModelLibrary,
    _principal_spans,
    _rigid_fits,
    distinct_rotations,
    estimate_poses,
    model_symmetries,
)
from graspctl.reports.evaluate import evaluate
from tests.conftest import shared_data, synthetic_capture
from tests.test_batch_and_reports import DEMO, run


def _add_s(true_points: np.ndarray, estimated_points: np.ndarray) -> float:
    """Mean distance from each true surface point to the nearest estimated one (ADD-S)."""
    return float(cKDTree(estimated_points).query(true_points)[0].mean())


def test_real_ycb_video_gelatin_box_and_foam_brick_come_within_a_centimetre_of_the_published_poses():
    """The frame's labelled masks as detections (classes and poses removed), the YCB meshes as the known
    models. ADD-S is taken between the dataset's own model points at its published pose and the chosen
    mesh at the estimated pose: two independent models of the same object. The mug has no mesh among
    the models, so it must get none rather than a wrong one."""
    frame = shared_data("ycb-video")
    capture = next(open_captures(frame).captures())
    detections = [
        replace(d, pose=None, mesh=None, class_name="unknown")
        for d in detections_from_labels(capture.labels, capture.instance_mask)
    ]
    library = ModelLibrary([shared_data("ycb-meshes")])
    result = estimate_poses(capture, detections, library)
    by_class = {
        obj.class_name: (obj, estimate)
        for obj, estimate in zip(capture.labels.objects, result.estimates, strict=True)
    }
    for labelled, name in (("009_gelatin_box", "gelatin_box"), ("061_foam_brick", "foam_brick")):
        obj, estimate = by_class[labelled]
        assert estimate.model == name and estimate.pose is not None
        truth = np.loadtxt(frame / "models" / labelled / "points.xyz") @ obj.pose[:3, :3].T + obj.pose[:3, 3]
        model = library.models[name]
        placed = model.points @ estimate.pose[:3, :3].T + estimate.pose[:3, 3]
        assert _add_s(truth, placed) < 0.01, labelled
        assert estimate.score > 0.8
    mug, estimate = by_class["025_mug"]
    assert estimate.model is None and estimate.pose is None
    written = {d.object_id: d for d in result.detections}
    assert written[mug.object_id].mesh is None and written[mug.object_id].pose_score is None
    # the detections estimated two at a time: each estimate is its own, so the same models and poses
    threaded = estimate_poses(capture, detections, library, threads=2)
    for one, other in zip(result.estimates, threaded.estimates, strict=True):
        assert one.model == other.model and one.score == pytest.approx(other.score, abs=1e-9)
        assert (one.pose is None) == (other.pose is None)
        if one.pose is not None and other.pose is not None:
            np.testing.assert_allclose(one.pose, other.pose, atol=1e-9)


def test_poses_on_synthetic_scenes_and_the_cad_path_through_the_command(tmp_path):
    """The bundled tabletop scenes' labelled masks written as detections without class, pose or mesh;
    `graspctl estimate-poses` with the scenes' own mesh folder; each object more than half visible is
    scored by ADD-S between its labelled mesh at its labelled pose and the chosen mesh at the estimated
    pose. Then `plan --detections` takes the written models (copied into the output folder)."""
    data = DEMO / "tabletop"
    plain = tmp_path / "masks"
    captures = list(open_captures(data).captures())
    for capture in captures:
        detections = [
            replace(d, pose=None, mesh=None, class_name="unknown")
            for d in detections_from_labels(capture.labels, capture.instance_mask)
        ]
        write_detections(plain, DetectionSet(capture.id, "labels", detections))
    out = tmp_path / "poses"
    done = run("estimate-poses", data, "--models", data / "meshes", "--detections", plain, "-o", out, "-q")
    assert done.returncode == 0, done.stderr
    judged = good = 0
    for capture in captures:
        found = read_detections(out / f"{capture.id}.detections.json")
        assert found.detector == "estimate-poses"
        for obj, detection in zip(capture.labels.objects, found.detections, strict=True):
            if (obj.visible_fraction or 0.0) <= 0.5:
                continue
            judged += 1
            if detection.pose is None:
                continue
            vertices, _ = read_mesh(data / obj.mesh)
            truth = vertices @ obj.pose[:3, :3].T + obj.pose[:3, 3]
            chosen, _ = read_mesh(out / str(detection.mesh))
            placed = chosen @ detection.pose[:3, :3].T + detection.pose[:3, 3]
            good += _add_s(truth, placed) < 0.01
    assert judged >= 10
    assert good / judged >= 0.8, f"{good} of {judged} within ADD-S 1 cm"
    grasps = tmp_path / "grasps"
    planned = plan_source(data, PlanRequest("multimodal", load_gripper("hcg"), out), grasps)
    assert not planned.failed
    assert len(list(grasps.glob("*.grasps.json"))) == len(captures)


def test_a_missing_models_folder_is_one_line_and_exit_2(tmp_path):
    data = DEMO / "tabletop"
    result = run(
        "estimate-poses", data, "--models", tmp_path / "none", "--detections", tmp_path, "-o", tmp_path / "o"
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "none" in lines[0] and "models folder not found" in lines[0]


def test_symmetries_of_a_box_a_cylinder_and_a_box_with_a_knob():
    """A box of three different sides maps onto itself by the three half turns about its axes only; a
    cylinder also by every 30-degree turn about its axis; the box with a knob on its top, off every
    axis, by nothing but the identity."""

    def samples(mesh: meshes.Mesh) -> np.ndarray:
        import open3d as o3d

        o3d_mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(mesh.vertices), o3d.utility.Vector3iVector(mesh.triangles)
        )
        o3d.utility.random.seed(0)
        return np.asarray(o3d_mesh.sample_points_uniformly(20000).voxel_down_sample(0.004).points)

    box = model_symmetries(samples(meshes.box((0.12, 0.08, 0.05))), 0.004)
    assert len(box) == 4
    assert all(np.isclose(abs(np.trace(r)), 1.0, atol=1e-6) or np.isclose(np.trace(r), 3.0) for r in box)
    cylinder = model_symmetries(samples(meshes.cylinder(0.04, 0.12, 96, 12)), 0.004)
    assert len(cylinder) >= 12
    knob = meshes.box((0.03, 0.03, 0.03)).transformed(_shift(0.04, 0.02, 0.035))
    lopsided = model_symmetries(samples(meshes.merged([meshes.box((0.12, 0.08, 0.05)), knob])), 0.004)
    assert len(lopsided) == 1


def test_rotations_that_place_a_symmetric_model_alike_are_one_hypothesis():
    """The 24 rotations that map a cube's axes onto each other, for a box whose symmetries are its
    three half turns: each placement of the box is reached by 4 of them (R, R S for the 3 half turns),
    so 24 / 4 = 6 remain, no two a half turn apart, and every dropped one is a kept one turned by a
    half turn. Without symmetries all 24 remain; a rotation 10 degrees off a kept one is the same
    hypothesis, 30 degrees off it is not."""
    import itertools

    cube = []
    for order in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            rotation = np.eye(3)[list(order)] * np.array(signs)[:, None]
            if np.linalg.det(rotation) > 0:
                cube.append(rotation)
    cube = np.array(cube)
    half_turns = np.array([np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])])
    kept = distinct_rotations(cube, half_turns)
    assert len(kept) == 6
    for a, b in itertools.combinations(kept, 2):
        assert not any(np.allclose(a, b @ s) for s in half_turns)
    for rotation in cube:
        assert any(np.allclose(rotation, k @ s) for k in kept for s in half_turns)
    assert len(distinct_rotations(cube, np.eye(3)[None])) == 24
    near = Rotation.from_euler("z", 10, degrees=True).as_matrix()
    far = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    assert len(distinct_rotations(np.array([np.eye(3), near]), np.eye(3)[None])) == 1
    assert len(distinct_rotations(np.array([np.eye(3), far]), np.eye(3)[None])) == 2


def test_aligned_starts_lay_a_turned_box_along_its_seen_axes(tmp_path, monkeypatch):
    """A 12 x 8 x 5 cm box turned off every axis of the 90-degree grid: the principal axes of its
    surface points are its own edges, so one of the aligned starts is its true rotation (up to one of
    its half turns); the box's 4 symmetries leave 24 / 4 = 6 starts, all rotations. The grid alone
    comes no nearer than 30 degrees to that rotation."""
    monkeypatch.setenv("GRASPCTL_CACHE", str(tmp_path / "cache"))
    box = meshes.box((0.12, 0.08, 0.05))
    write_mesh_ply(tmp_path / "box.ply", box.vertices, box.triangles)
    model = ModelLibrary([tmp_path]).models["box"]
    truth = Rotation.from_euler("zyx", [35, 20, -25], degrees=True).as_matrix()
    seen = model.points @ truth.T + np.array([0.02, -0.05, 0.7])
    _, axes = _principal_spans(seen)
    starts = model.aligned_starts(axes)

    def nearest_degrees(rotations: np.ndarray) -> float:
        traces = np.einsum("ab,kac,sbc->ks", truth, rotations, model.symmetries).max(axis=1)
        return float(np.degrees(np.arccos(np.clip((traces.max() - 1) / 2, -1, 1))))

    assert np.isclose(np.linalg.det(axes), 1.0)  # a right-handed frame, or every start is a mirror
    assert len(model.symmetries) == 4 and len(starts) == 6
    assert np.allclose(np.linalg.det(starts), 1.0) and np.allclose(
        starts @ starts.transpose(0, 2, 1), np.eye(3)
    )
    assert nearest_degrees(starts) < 1.0
    assert nearest_degrees(model.start_rotations(4)) > 30.0


def _shift(x: float, y: float, z: float) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, 3] = [x, y, z]
    return transform


def test_the_batched_rigid_fit_recovers_known_motions():
    rng = np.random.default_rng(3)
    model = rng.normal(size=(4, 40, 3))
    rotations = Rotation.random(4, random_state=5).as_matrix()
    shifts = rng.normal(size=(4, 3))
    moved = np.einsum("kij,knj->kni", rotations, model) + shifts[:, None]
    weight = np.ones((4, 40))
    weight[:, 30:] = 0.0  # pairs without weight change nothing
    moved[:, 30:] += 5.0
    found_rotations, found_shifts = _rigid_fits(model, moved, weight)
    assert np.allclose(found_rotations, rotations, atol=1e-9)
    assert np.allclose(found_shifts, shifts, atol=1e-9)
    assert np.allclose(np.linalg.det(found_rotations), 1.0)


def test_a_detection_too_small_or_too_thin_for_a_pose_gets_no_model_and_no_error():
    """A 6 x 6 px patch 10 cm from the camera is 1 mm across: one 4 mm voxel, no surface to place a
    model on (fewer than MIN_SEEN_POINTS), so no model; a one-pixel row of 60 px at 0.5 m is a 5 cm
    segment of collinear points, whose principal axes are still a frame, and is estimated without
    error."""
    capture = synthetic_capture(0, np.random.default_rng(0))
    capture.depth[:] = 0.1
    patch = np.zeros(capture.depth.shape, bool)
    patch[100:106, 100:106] = True
    box = Cuboid.from_pose_extents(np.eye(3), np.array([0.0, 0.0, 0.1]), np.full(3, 0.01))
    library = ModelLibrary([DEMO / "tabletop" / "meshes"])
    found = estimate_poses(capture, [Detection("0", "unknown", box, mask=patch)], library).estimates[0]
    assert found.model is None and found.pose is None and found.scores == {}
    capture.depth[:] = 0.5
    row = np.zeros(capture.depth.shape, bool)
    row[240, 300:360] = True
    line = estimate_poses(capture, [Detection("1", "unknown", box, mask=row)], library).estimates[0]
    assert line.object_id == "1" and 0.0 <= line.score <= 1.0


def test_the_distance_field_answers_as_a_tree_does_to_a_voxel():
    """Points off a random cloud: the field's distance to the nearest cloud point is a tree's within a
    voxel's diagonal (the query and the cloud point each lie somewhere in their voxels), capped; its
    nearest point is at most two diagonals farther than the true nearest; off the grid: the cap, -1."""
    from graspctl.pipeline.pose_estimation import DistanceField

    rng = np.random.default_rng(4)
    cloud = rng.uniform(-0.05, 0.05, (300, 3))
    field = DistanceField.around(cloud, 0.002, 0.02)
    queries = rng.uniform(-0.07, 0.07, (2000, 3))
    distance, nearest = field.query(queries, 0.015)
    exact = cKDTree(cloud).query(queries)[0]
    diagonal = 0.002 * np.sqrt(3)
    assert np.all(np.abs(distance - np.minimum(exact, 0.015)) <= diagonal + 1e-6)
    found = nearest >= 0
    assert found.mean() > 0.9
    chosen = np.linalg.norm(cloud[nearest[found]] - queries[found], axis=1)
    assert np.all(chosen <= exact[found] + 2 * diagonal)
    far, none = field.query(np.array([[1.0, 0.0, 0.0]]), 0.015)
    assert far[0] == 0.015 and none[0] == -1


@pytest.mark.parametrize("folder_kind", ["mesh files", "ycb folders"])
def test_the_library_reads_mesh_folders_and_ycb_folders(tmp_path, folder_kind):
    if folder_kind == "mesh files":
        library = ModelLibrary([DEMO / "tabletop" / "meshes"])
        assert set(library.models) == {p.stem for p in (DEMO / "tabletop" / "meshes").glob("*.ply")}
        box = library.models["box_small"]
        assert np.allclose(np.sort(box.box_extents), [0.04, 0.05, 0.07], atol=2e-3)
    else:
        root = shared_data("ycb-meshes")
        one = tmp_path / "ycb"
        one.mkdir()
        (one / "master_chef_can").symlink_to(root / "master_chef_can")
        library = ModelLibrary([one])
        can = library.models["master_chef_can"]
        raw, _ = read_mesh(root / "master_chef_can" / "textured_simple_reoriented.obj")
        # the URDF scales this scan by 0.7
        assert np.allclose(np.ptp(can.vertices, axis=0), 0.7 * np.ptp(raw, axis=0))


def test_a_models_samples_are_computed_once_and_read_back(tmp_path, monkeypatch):
    """The second library of the same meshes reads its models from the cache folder, equal to the first
    library's; a damaged entry is computed again, and the same."""
    monkeypatch.setenv("GRASPCTL_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "models"
    folder.mkdir()
    (folder / "box.ply").symlink_to(DEMO / "tabletop" / "meshes" / "box_small.ply")
    first = ModelLibrary([folder]).models["box"]
    entries = list((tmp_path / "cache" / "pose_models").glob("*.npz"))
    assert len(entries) == 1
    import graspctl.pipeline.pose_estimation as pose_estimation

    computed = pose_estimation.model_samples

    def refused(*args, **kwargs):
        raise AssertionError("computed again, not read from the cache")

    monkeypatch.setattr(pose_estimation, "model_samples", refused)
    second = ModelLibrary([folder]).models["box"]
    monkeypatch.setattr(pose_estimation, "model_samples", computed)
    entries[0].write_bytes(b"not an npz file")
    third = ModelLibrary([folder]).models["box"]
    for model in (second, third):
        assert np.array_equal(model.points, first.points) and np.array_equal(model.normals, first.normals)
        assert np.array_equal(model.box_pose, first.box_pose)
        assert np.array_equal(model.box_extents, first.box_extents)
        assert np.array_equal(model.symmetries, first.symmetries)
    assert len(first.symmetries) >= 4  # a box keeps its half turns about each axis


def test_add_s_known_answers_on_a_labelled_box():
    """The labelled box at its own pose is 0 away; half a turn about its own vertical axis maps it onto
    itself (ADD-S, unlike ADD, does not count that), so only the two samplings of its surface differ:
    less than their spacing, sqrt(0.0408 m^2 / 4000) = 3.2 mm; moved 0.3 m along x, each of its points
    lies at least 0.3 m minus the box's 0.12 m length from the moved one."""
    from graspctl.reports.pose_metrics import pose_error

    data = DEMO / "tabletop"
    capture = next(
        c
        for c in open_captures(data).captures()
        if any(o.class_name == "box_medium" for o in c.labels.objects)
    )
    obj = next(o for o in capture.labels.objects if o.class_name == "box_medium")
    truth = replace(
        next(d for d in detections_from_labels(capture.labels) if d.object_id == obj.object_id),
        pose_score=1.0,
    )
    cache: dict = {}
    assert pose_error(truth, obj, data, data, cache) < 1e-3
    half_turn = np.diag([-1.0, -1.0, 1.0, 1.0])
    turned = replace(truth, pose=truth.pose @ half_turn)
    assert pose_error(turned, obj, data, data, cache) < 0.0032
    moved = truth.pose.copy()
    moved[:3, 3] += 0.3 * truth.pose[:3, 0]
    assert pose_error(replace(truth, pose=moved), obj, data, data, cache) > 0.3 - 0.12


def test_evaluate_reports_the_pose_rows_of_estimated_detections(tmp_path):
    """Detections that carry the labels' own classes, meshes and poses as estimates: every object more
    than half visible is within 1 cm; the same files without pose scores are no estimates, and the row
    has no pose columns."""
    data = DEMO / "tabletop"
    for folder, score in (("estimated", 1.0), ("plain", None)):
        for capture in open_captures(data).captures():
            detections = [
                replace(d, mesh=str((data / d.mesh).resolve()), pose_score=score)
                for d in detections_from_labels(capture.labels, capture.instance_mask)
            ]
            write_detections(tmp_path / folder, DetectionSet(capture.id, "estimator", detections))
        row = next(r for r in evaluate(tmp_path / folder, data).rows if r["kind"] == "detections")
        if score is None:
            assert "pose_within_1cm_rate" not in row
        else:
            assert row["pose_within_1cm_rate"] == 1.0 and row["pose_class_accuracy"] == 1.0
            assert row["adds_median_m"] < 1e-3 and row["pose_n"] >= 10
