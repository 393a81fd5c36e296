"""Three-view registration: the real sets of ../shared/data/sorour-3view and synthetic single-3view scenes."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import open3d as o3d
import pytest

from graspctl.io.mesh_files import read_mesh_ply
from graspctl.io.pointcloud_files import write_pcd
from graspctl.io.threeview import read_three_view
from graspctl.pipeline.registration import RegistrationFailed, ViewSet, register, views_from_captures
from graspctl.synth.generate import SynthOptions, render_scene, write_dataset
from tests.conftest import shared_data

OBJECTS = ("mug", "cereals_box", "banana", "coffee_jar", "realsense_box", "toilet_paper_roll")


def _rotation_deg(transform: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(transform[:3, :3]) - 1) / 2, -1, 1))))


def test_real_sets_register_without_getting_worse_and_find_the_object(tmp_path):
    out = tmp_path / "reg"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "graspctl",
            "register-views",
            str(shared_data("sorour-3view")),
            "-o",
            str(out),
            "-q",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    for name in OBJECTS:
        report = json.loads((out / name / "registration.json").read_text())
        assert report["schema"] == "graspctl.registration/1"
        assert report["reference_view"] == (2 if name == "realsense_box" else 1)
        for edge in report["edges"]:
            assert edge["inlier_rmse_m"] <= edge["inlier_rmse_initial_m"] + 1e-9, (name, edge)
            assert edge["fitness"] > 0.3
        assert 100 <= report["points"]["object"] <= 500 and report["points"]["table"] == 500
        plane = np.array(report["table_plane"])
        assert abs(plane[2]) > 0.9  # the table faces the reference camera
        obj = np.asarray(o3d.io.read_point_cloud(str(out / name / "object.ply")).points)
        height = obj @ plane[:3] + plane[3]
        assert height.min() > 0.0 and 0.02 < height.max() < 0.3, name  # above the table, object-sized
        assert np.ptp(obj[:, :2], axis=0).max() < 0.25, name


def test_a_real_set_without_poses_or_colours_warns_that_shape_alone_aligned_it(tmp_path):
    # the real PCDs carry no colours; without their tf file global alignment goes by shape alone
    data, out = shared_data("sorour-3view"), tmp_path / "reg"
    command = [sys.executable, "-m", "graspctl", "register-views", str(data), "--name", "banana"]
    run = subprocess.run(
        [*command, "--no-poses", "-o", str(out), "-q"], capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr
    assert "banana: the views have neither poses nor colours" in run.stderr
    report = json.loads((out / "banana" / "registration.json").read_text())
    assert report["initial_alignment"] == "global registration"
    assert any("neither poses nor colours" in w for w in report["warnings"])


def test_refinement_stays_near_the_recorded_transforms():
    views = read_three_view(shared_data("sorour-3view"), "coffee_jar")
    result = register(ViewSet("coffee_jar", views.views, views.T_ref_view, views.reference_view))
    for given, refined in zip(views.T_ref_view, result.T_ref_view, strict=True):
        change = np.linalg.inv(given) @ refined
        assert _rotation_deg(change) < 5.0 and np.linalg.norm(change[:3, 3]) < 0.02


def test_views_that_do_not_overlap_are_an_error_not_a_silent_merge(tmp_path):
    views = read_three_view(shared_data("sorour-3view"), "banana")
    poses = views.T_ref_view.copy()
    poses[0, :3, 3] += [0.6, 0.0, 0.0]  # view 0 placed far beside the others
    with pytest.raises(RegistrationFailed, match="do not align"):
        register(ViewSet("banana", views.views, poses, views.reference_view))
    result = register(ViewSet("banana", views.views, poses, views.reference_view), allow_poor=True)
    assert result.warnings and "do not align" in result.warnings[0]
    folder = tmp_path / "bad"
    folder.mkdir()
    for k, view in enumerate(views.views):
        write_pcd(folder / f"banana_{k}.pcd", view)
    np.savetxt(folder / "banana_tf.txt", poses.reshape(-1, 4))
    run = subprocess.run(
        [sys.executable, "-m", "graspctl", "register-views", str(folder), "-o", str(tmp_path / "out"), "-q"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 2 and "do not align" in run.stderr and "Traceback" not in run.stderr


@pytest.fixture(scope="module")
def synthetic():
    return [render_scene(SynthOptions("single-3view", seed=5), index) for index in range(3)]


def test_synthetic_views_with_true_poses_give_the_mesh(synthetic, tmp_path):
    dataset = write_dataset(tmp_path / "ds", SynthOptions("single-3view", count=1, seed=5))
    for captures in synthetic[:1]:
        result = register(views_from_captures("s", captures))
        truth = np.array([np.linalg.inv(captures[0].T_world_camera) @ c.T_world_camera for c in captures])
        for estimate, true in zip(result.T_ref_view, truth, strict=True):
            error = np.linalg.inv(true) @ estimate
            assert _rotation_deg(error) < 1.0 and np.linalg.norm(error[:3, 3]) < 0.003
        label = captures[0].labels.objects[0]
        vertices, triangles = read_mesh_ply(dataset / label.mesh)
        mesh = o3d.t.geometry.RaycastingScene()
        mesh.add_triangles(
            (vertices @ label.pose[:3, :3].T + label.pose[:3, 3]).astype(np.float32),
            triangles.astype(np.uint32),
        )
        distance = mesh.compute_distance(o3d.core.Tensor(result.object_cloud.points)).numpy()
        assert distance.mean() < 0.003


@pytest.mark.parametrize("index", [8, 15])
def test_synthetic_views_without_poses_align_globally(index):
    # seed 1: scene 15 is a tall square box seen from opposite sides (it looks the same turned half
    # round, only the table's texture tells), scene 8 a small box whose views' object centroids differ
    # by 2 cm; both within 1 degree and 3 mm of the true relative poses
    captures = render_scene(SynthOptions("single-3view", seed=1), index)
    result = register(views_from_captures("s", captures, use_poses=False))
    assert result.initial_from == "global registration"
    truth = np.array([np.linalg.inv(captures[0].T_world_camera) @ c.T_world_camera for c in captures])
    for estimate, true in zip(result.T_ref_view, truth, strict=True):
        error = np.linalg.inv(true) @ estimate
        assert _rotation_deg(error) < 1.0 and np.linalg.norm(error[:3, 3]) < 0.003


def test_evaluate_reports_the_pose_error_put_in_by_hand(tmp_path):
    """A registration whose view 1 is turned 2 degrees about z and shifted 1 mm: evaluate says so."""
    from scipy.spatial.transform import Rotation

    dataset = write_dataset(tmp_path / "ds", SynthOptions("single-3view", count=1, seed=3))
    out = tmp_path / "reg"
    run = subprocess.run(
        [sys.executable, "-m", "graspctl", "register-views", str(dataset), "-o", str(out), "-q"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    report_file = out / "scene0000" / "registration.json"
    report = json.loads(report_file.read_text())
    truth = {c.id: c for c in render_scene(SynthOptions("single-3view", seed=3), 0)}
    pose = {k: truth[k].labels.objects[0].pose for k in truth}
    ids = [v["id"] for v in report["views"]]
    for view in report["views"]:
        view["T_ref_view"] = (pose[ids[0]] @ np.linalg.inv(pose[view["id"]])).tolist()  # exact
    nudge = np.eye(4)
    nudge[:3, :3] = Rotation.from_euler("z", 2, degrees=True).as_matrix()
    nudge[:3, 3] = [0.001, 0, 0]
    report["views"][1]["T_ref_view"] = (np.array(report["views"][1]["T_ref_view"]) @ nudge).tolist()
    report_file.write_text(json.dumps(report))
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "graspctl",
            "evaluate",
            str(out),
            "--labels",
            str(dataset),
            "-o",
            str(tmp_path / "rep"),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    (row,) = json.loads(run.stdout)["rows"]
    assert row["kind"] == "registration" and row["n"] == 1 and row["success_rate"] == 0.0
    assert row["rotation_error_max_deg"] == pytest.approx(2.0, abs=1e-6)
    assert row["translation_error_max_m"] == pytest.approx(0.001, abs=1e-9)
    assert row["cloud_to_mesh_mean_m"] < 0.003


def test_given_poses_of_views_that_overlap_little_are_kept_when_the_views_agree():
    """A real set whose pairs all fall below the fitness threshold (raised here to 0.99, as for views of
    different sides): with its given poses its tables agree and no view's object stands in front of
    another's surface, so the set registers, with a warning per pair and the true fitness on record."""
    from dataclasses import replace

    from graspctl.pipeline.registration import RegistrationOptions

    views = read_three_view(shared_data("sorour-3view"), "banana")
    given = ViewSet("banana", views.views, views.T_ref_view, views.reference_view)
    result = register(given, replace(RegistrationOptions(), min_fitness=0.99))
    assert len([w for w in result.warnings if "given poses are kept" in w]) == 3
    assert all(edge.fitness < 0.99 for edge in result.edges)
    plain = register(given)  # the same poses as without the raised threshold
    assert np.allclose(result.T_ref_view, plain.T_ref_view)


@pytest.mark.parametrize(
    ("moved", "why"), [("lifted", "table planes differ"), ("slid", "in front of what view|outside what view")]
)
def test_given_poses_that_contradict_each_other_are_refused_naming_the_pair(moved, why):
    """The same set with one view's given pose wrong beyond what refinement reaches: lifted 10 cm off
    the table (the tables disagree), or slid 15 cm along it (its object then stands where another camera
    saw the table, or out of its sight)."""
    from dataclasses import replace

    from graspctl.pipeline.registration import RegistrationOptions

    views = read_three_view(shared_data("sorour-3view"), "banana")
    poses = np.array(views.T_ref_view, dtype=float)
    reference = views.reference_view
    other = next(k for k in range(3) if k != reference)
    up = np.asarray(register(ViewSet("banana", views.views, poses, reference)).table_plane[:3])
    along = np.cross(up, [1.0, 0.0, 0.0])
    poses[other][:3, 3] += 0.1 * up if moved == "lifted" else 0.15 * along / np.linalg.norm(along)
    strict = replace(RegistrationOptions(), min_fitness=0.99)
    with pytest.raises(RegistrationFailed, match=why) as raised:
        register(ViewSet("banana", views.views, poses, reference), strict)
    assert f"{other}" in str(raised.value) and "given poses disagree" in str(raised.value)
