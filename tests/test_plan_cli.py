"""`graspctl plan` and the grasp rows of `graspctl evaluate`, end to end on the bundled datasets and on
the real YCB-Video frame, every grasp judged on ground-truth meshes."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import pandas as pd
import pytest

from graspctl.core.labels import SceneLabels
from graspctl.grippers.registry import load_gripper
from graspctl.io.grasp_json import read_grasps
from graspctl.io.mesh_files import read_mesh, write_mesh_ply
from graspctl.io.sources import open_captures
from graspctl.pipeline.gt_detections import detections_from_labels
from graspctl.pipeline.multimodal import MultimodalPlanner
from graspctl.reports.grasp_checks import CheckOptions, GroundTruthScene, check_grasp
from tests.conftest import shared_data
from tests.test_cli import assert_input_error, run

DEMO = Path(__import__("graspctl").__file__).parent / "data" / "demo"


def _plan_and_evaluate(tmp_path: Path, preset: str, *extra: str) -> dict:
    out = tmp_path / f"grasps-{preset}"
    result = run("plan", DEMO / preset, "--gt-detections", "-o", out, "-q", *extra)
    assert result.returncode == 0, result.stderr
    report = run("evaluate", out, "--labels", DEMO / preset, "-o", tmp_path / f"report-{preset}", "--json")
    assert report.returncode == 0, report.stderr
    rows = [r for r in json.loads(report.stdout)["rows"] if r["kind"] == "grasps"]
    assert len(rows) == 1
    return rows[0]


def test_plan_writes_one_valid_grasp_file_per_capture(tmp_path):
    row = _plan_and_evaluate(tmp_path, "tabletop")
    assert row["n"] == 2 and row["success_rate"] == 1.0 and row["detections"] == "ground_truth"
    files = sorted((tmp_path / "grasps-tabletop").glob("*.grasps.json"))
    assert [f.name for f in files] == ["000000.grasps.json", "000001.grasps.json"]
    plan = read_grasps(files[0])
    assert plan.planner == "multimodal" and plan.gripper == "hcg" and plan.status == "ok"
    assert plan.timing_s["total"] > 0 and {"visibility", "feasibility", "object_scores"} <= set(plan.timing_s)
    assert [g.rank for g in plan.grasps] == list(range(len(plan.grasps)))
    assert len(plan.objects) == len(open_captures(DEMO / "tabletop").ground_truth().__next__().labels.objects)
    for grasp in plan.grasps:
        assert np.linalg.det(grasp.rotation) == pytest.approx(1.0)
        if grasp.modality == "two_finger":
            assert grasp.opening_m is not None and grasp.joints is not None  # hcg fingers: IK joints


def test_double_preset_picks_two_objects_at_once_and_metal_gets_magnets(tmp_path):
    double = _plan_and_evaluate(tmp_path, "double")
    assert double["success_rate"] == 1.0
    assert double["n_double_object_suction"] >= 1
    metallic = _plan_and_evaluate(tmp_path, "metallic")
    assert metallic["success_rate"] == 1.0
    assert metallic["objects_magnetic"] >= 1 and metallic["object_success_rate"] > 0.9


def test_grippers_differ_in_what_they_can_pick(tmp_path):
    rows = {
        g: _plan_and_evaluate(tmp_path / g, "tabletop", "--gripper", g) for g in ("hcg", "panda", "schmalz")
    }
    assert rows["panda"]["n_suction"] == 0 and rows["panda"]["n_two_finger"] == 2
    assert rows["schmalz"]["n_two_finger"] == 0 and rows["schmalz"]["n_suction"] == 2
    assert rows["hcg"]["object_coverage"] > max(
        rows["panda"]["object_coverage"], rows["schmalz"]["object_coverage"]
    )


def test_plan_from_detection_files_and_bad_input(tmp_path):
    detections = tmp_path / "detections"
    assert run("segment", DEMO / "tabletop", "-o", detections, "-q").returncode == 0
    out = tmp_path / "grasps"
    result = run("plan", DEMO / "tabletop", "--detections", detections, "-o", out, "-q")
    assert result.returncode == 0, result.stderr
    assert read_grasps(out / "000000.grasps.json").planner_params["detections"] == "segment"
    (detections / "000001.detections.json").unlink()  # one capture without detections: reported, skipped
    result = run("plan", DEMO / "tabletop", "--detections", detections, "-o", tmp_path / "partial", "-q")
    assert result.returncode == 1 and "capture 000001" in result.stderr
    again = run(
        "plan",
        DEMO / "tabletop",
        "--detections",
        detections,
        "-o",
        tmp_path / "lenient",
        "-q",
        "--allow-failures",
    )
    assert again.returncode == 0 and "capture 000001" in again.stderr
    assert sorted(p.name for p in (tmp_path / "partial").iterdir()) == ["000000.grasps.json", "failures.json"]
    assert_input_error(run("plan", DEMO / "tabletop", "-o", out), DEMO / "tabletop", "--gt-detections")
    bad = run("plan", DEMO / "tabletop", "--gt-detections", "--param", "free_share=lots", "-o", out)
    assert_input_error(bad, Path("--param free_share"), "'lots' is not a number")
    unknown = run("plan", DEMO / "tabletop", "--gt-detections", "--param", "speed=9", "-o", out)
    assert_input_error(unknown, Path("speed"), "not a multimodal option")


def _aligned_mesh(mesh_path: Path, model_points: np.ndarray, out: Path) -> Path:
    """The YCB mesh moved into the YCB-Video model frame (the two differ): point-to-plane ICP from the
    model points, started from each proper principal-axes pairing, keeping the best fit."""
    vertices, triangles = read_mesh(mesh_path)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(triangles)
    )
    mesh.compute_vertex_normals()
    target = o3d.geometry.PointCloud(mesh.vertices)
    target.normals = mesh.vertex_normals
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model_points))
    target_points = np.asarray(target.points)
    source_axes = np.linalg.eigh(np.cov((model_points - model_points.mean(0)).T))[1]
    target_axes = np.linalg.eigh(np.cov((target_points - target_points.mean(0)).T))[1]
    best = None
    for signs in np.array(np.meshgrid([1, -1], [1, -1], [1, -1])).T.reshape(-1, 3):
        rotation = target_axes @ np.diag(signs) @ source_axes.T
        if np.linalg.det(rotation) < 0:
            continue
        start = np.eye(4)
        start[:3, :3], start[:3, 3] = rotation, target_points.mean(0) - rotation @ model_points.mean(0)
        fit = o3d.pipelines.registration.registration_icp(
            source,
            target,
            0.01,
            start,
            o3d.pipelines.registration.TransformationEstimationPointToPlane(),
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=60),
        )
        if best is None or (fit.fitness, -fit.inlier_rmse) > (best.fitness, -best.inlier_rmse):
            best = fit
    assert best.fitness > 0.99 and best.inlier_rmse < 0.001  # the two models agree to a millimetre
    to_model = np.linalg.inv(best.transformation)
    write_mesh_ply(out, vertices @ to_model[:3, :3].T + to_model[:3, 3], triangles)
    return out


def test_real_ycb_video_frame_grasps_check_out_on_the_ycb_meshes(tmp_path):
    """Ground-truth cuboids on the real depth; every grasp on an object with a YCB mesh is valid on it."""
    frame = shared_data("ycb-video")
    capture = next(open_captures(frame).captures())
    detections = detections_from_labels(capture.labels, capture.instance_mask)
    assert all(d.mesh is None for d in detections)  # YCB-Video models are point files: cuboids only
    hcg = load_gripper("hcg")
    plan = MultimodalPlanner(hcg).plan(capture, detections)
    assert plan.planner_params["up"] == "table_plane"  # no extrinsics: up from the fitted table
    assert {o["object_id"] for o in plan.objects} == {o.object_id for o in capture.labels.objects}
    for scores in (o["scores"] for o in plan.objects):
        assert scores["visibility"] > 0.3  # eq. (2) on the real depth
    labels = []
    for obj in capture.labels.objects:
        short = obj.class_name.split("_", 1)[1]
        mesh = shared_data("ycb-meshes") / short / "textured_simple_reoriented.obj"
        if mesh.exists():
            points = np.loadtxt(frame / "models" / obj.class_name / "points.xyz")
            labels.append(
                obj.__class__(
                    **{**obj.__dict__, "mesh": str(_aligned_mesh(mesh, points, tmp_path / f"{short}.ply"))}
                )
            )
    scene = GroundTruthScene(SceneLabels(labels), None)
    with_mesh = {label.object_id for label in labels}
    checked = [g for g in plan.grasps if g.object_id in with_mesh]
    assert checked, "no grasp on the objects that have YCB meshes"
    for grasp in checked:
        verdict = check_grasp(grasp, scene, hcg, CheckOptions())
        assert verdict.valid, (grasp.object_id, grasp.modality, verdict.reason)
        assert verdict.target == grasp.object_id


def test_spheres_plans_every_real_object_collision_free_with_both_grippers(tmp_path):
    from graspctl.pipeline.spheres.hand_model import hand_model
    from graspctl.pipeline.spheres.planner import object_clouds

    data = shared_data("sorour-3view")
    registered = tmp_path / "registered"
    assert run("register-views", data, "-o", registered, "-q").returncode == 0
    clouds = {c.name: c for c in object_clouds(registered)}
    assert len(clouds) == 6
    # the Panda plans on the raw view sets (registered inline), the Allegro on register-views' output
    for gripper, source, extra in (
        ("panda", data, []),
        ("allegro", registered, ["--param", "grid_steps=12"]),
    ):
        out = tmp_path / gripper
        result = run(
            "plan", source, "--planner", "spheres", "--gripper", gripper, "-o", out, "-q", "--png", *extra
        )
        assert result.returncode == 0, result.stderr
        model = hand_model(gripper)
        for name, cloud in clouds.items():
            plan = read_grasps(out / f"{name}.grasps.json")
            assert plan.status == "ok" and plan.planner == "spheres"
            grasp = plan.best
            assert grasp.modality == "hand" and grasp.pose_frame == load_gripper(gripper).base_frame
            assert set(grasp.joints) == set(model.joint_names)
            gripper_points = model.cloud @ grasp.rotation.T + grasp.position
            heights = gripper_points @ cloud.table_plane[:3] + cloud.table_plane[3]
            assert heights.min() > 0, (gripper, name)  # above the table
            local = (cloud.points - grasp.position) @ grasp.rotation
            assert not model.ellipsoids.inside(local).any(), (gripper, name)  # clear of the object cloud
            # some finger can reach the object (the real mug's best pose reached nothing once)
            gaps = np.linalg.norm(local[:, None, None] - model.sphere_centres[None], axis=3)
            assert (gaps < model.sphere_radii[None]).any(), (gripper, name)
            assert cv2.imread(str(out / f"{name}.png")) is not None
            # the closing stage's record: one finger per contact, every joint where it stopped
            assert (
                grasp.contact_fingers is not None and len(grasp.contact_fingers) == len(grasp.contacts) >= 2
            )
            assert grasp.contact_fingers[0] == load_gripper(gripper).fingertip_frames[0]
            assert set(grasp.closed_joints or {}) == set(model.joint_names)
    # evaluate on the real clouds as ground truth (the raw sets registered by evaluate, and register-views'
    # output, where each gripper planned): every grasp closes on its object
    for gripper, source in (("panda", data), ("allegro", registered)):
        report = tmp_path / f"report-{gripper}"
        result = run("evaluate", tmp_path / gripper, "--labels", source, "-o", report)
        assert result.returncode == 0, result.stderr
        captures = pd.read_csv(report / "grasp_captures.csv")
        assert len(captures) == 6 and set(captures.gripper) == {gripper}
        assert captures.valid.all(), captures[~captures.valid][["capture", "reason"]]
        assert captures.reason.str.contains("close on the target").all()
        assert "reach_valid" in captures  # the paper's own reach test, beside


def test_a_batch_of_view_sets_with_broken_ones_plans_all_the_others(tmp_path):
    """Among real three-view sets, one with a damaged tf file and one without any: both are named in
    failures.json, the good set is planned, and the exit code says input was lost."""
    folder = tmp_path / "sets"
    folder.mkdir()
    real = shared_data("sorour-3view")
    for path in real.glob("mug_*"):
        (folder / path.name).symlink_to(path)
    for k in range(3):
        (folder / f"broken_{k}.pcd").symlink_to(real / f"banana_{k}.pcd")
        (folder / f"untied_{k}.pcd").symlink_to(real / f"banana_{k}.pcd")
    (folder / "broken_tf.txt").write_text("1 0 0\nnot a matrix\n")
    out = tmp_path / "grasps"
    result = run("plan", folder, "--planner", "spheres", "--gripper", "panda", "-o", out, "-q")
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    failures = {
        f["capture"]: f["reason"] for f in json.loads((out / "failures.json").read_text())["failures"]
    }
    assert sorted(failures) == ["broken", "untied"]
    assert "broken_tf.txt" in failures["broken"] and "no tf file" in failures["untied"]
    assert read_grasps(out / "mug.grasps.json").best is not None
