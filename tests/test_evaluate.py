"""The evaluation framework: oriented-box IoU by hand, and `graspctl evaluate` on perfect and perturbed
detections."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspctl.core.cuboid import Cuboid
from graspctl.core.cuboid_metrics import corner_error, intersection_volume, iou_3d
from graspctl.core.detection import Detection
from graspctl.io.detections_json import DetectionSet, read_detections, write_detections
from graspctl.io.sources import open_dataset
from graspctl.pipeline.gt_detections import detections_from_labels
from graspctl.synth.generate import SynthOptions, write_dataset

CUBE = Cuboid.from_pose_extents(np.eye(3), [0, 0, 0], [1, 1, 1])


def test_iou_of_shifted_rotated_and_separate_boxes():
    assert iou_3d(CUBE, CUBE) == pytest.approx(1.0)
    shifted = Cuboid.from_pose_extents(np.eye(3), [0.5, 0, 0], [1, 1, 1])
    assert iou_3d(CUBE, shifted) == pytest.approx(1 / 3)  # 0.5 shared of 1.5
    turned = Cuboid.from_pose_extents(
        Rotation.from_euler("z", 45, degrees=True).as_matrix(), [0, 0, 0], [1, 1, 1]
    )
    octagon = 2 * (np.sqrt(2) - 1)  # a square cut by the same square turned 45 degrees
    assert intersection_volume(CUBE, turned) == pytest.approx(octagon)
    assert iou_3d(CUBE, turned) == pytest.approx(octagon / (2 - octagon))
    apart = Cuboid.from_pose_extents(np.eye(3), [1.5, 0, 0], [1, 1, 1])
    touching = Cuboid.from_pose_extents(np.eye(3), [1.0, 0, 0], [1, 1, 1])
    assert iou_3d(CUBE, apart) == 0.0 and iou_3d(CUBE, touching) == pytest.approx(0.0)
    inner = Cuboid.from_pose_extents(np.eye(3), [0, 0, 0], [0.5, 0.5, 0.5])
    assert iou_3d(CUBE, inner) == pytest.approx(0.125)


def test_corner_error_ignores_how_a_box_is_labelled():
    relabelled = Cuboid.from_pose_extents(
        Rotation.from_euler("x", 180, degrees=True).as_matrix(), [0, 0, 0], [1, 1, 1]
    )
    assert corner_error(relabelled, CUBE) == pytest.approx(0.0, abs=1e-12)
    moved = Cuboid.from_pose_extents(np.eye(3), [0.03, 0.04, 0], [1, 1, 1])
    assert corner_error(moved, CUBE) == pytest.approx(0.05)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_dataset(
        tmp_path_factory.mktemp("eval") / "ds", SynthOptions("tabletop", count=3, seed=4, format="mcap")
    )


def _write(folder, dataset, shift: float, detector: str):
    """Label cuboids moved by `shift` along their own first axis."""
    for truth in open_dataset(dataset).ground_truth():
        detections = []
        for d in detections_from_labels(truth.labels, truth.instance_mask):
            corners = d.cuboid.corners + shift * d.cuboid.axes[:, 0]
            cuboid = Cuboid(corners, d.cuboid.centroid + shift * d.cuboid.axes[:, 0])
            detections.append(Detection(d.object_id, d.class_name, cuboid, d.metallic, mask=d.mask))
        write_detections(folder, DetectionSet(truth.capture_id, detector, detections, {"total": 0.05}))


def _evaluate(results, dataset, out) -> dict:
    command = [
        sys.executable,
        "-m",
        "graspctl",
        "evaluate",
        str(results),
        "--labels",
        str(dataset),
        "-o",
        str(out),
        "--json",
    ]
    run = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


def test_perfect_detections_score_one(tmp_path, dataset):
    _write(tmp_path / "det", dataset, 0.0, "labels")
    report = _evaluate(tmp_path / "det", dataset, tmp_path / "report")
    assert report["schema"] == "graspctl.report/1"
    (row,) = report["rows"]
    assert (row["kind"], row["planner"], row["scenario"], row["n"]) == ("detections", "labels", "tabletop", 3)
    assert row["iou3d_mean"] == pytest.approx(1.0) and row["mask_iou_mean"] == pytest.approx(1.0)
    assert row["corner_error_mean_m"] == pytest.approx(0.0, abs=1e-9)
    assert row["spurious"] == 0 and row["precision"] == 1.0 and row["time_median_s"] == 0.05
    assert row["success_rate"] == 1.0
    for name in ("report.json", "report.md", "rows.csv", "detection_objects.csv"):
        assert (tmp_path / "report" / name).stat().st_size > 0


def test_perturbed_detections_score_the_iou_computed_by_hand(tmp_path, dataset):
    shift = 0.01
    _write(tmp_path / "det", dataset, shift, "shifted")
    report = _evaluate(tmp_path / "det", dataset, tmp_path / "report")
    expected = []
    for truth in open_dataset(dataset).ground_truth():
        for obj in truth.labels.objects:
            if obj.visible_fraction >= 0.1:
                x = obj.cuboid.extents[0]  # overlap shrinks along x by the shift; the union grows by it
                expected.append((x - shift) / (x + shift))
    (row,) = report["rows"]
    assert row["iou3d_mean"] == pytest.approx(np.mean(expected), rel=1e-9)
    assert row["corner_error_mean_m"] == pytest.approx(shift)


def test_detection_files_round_trip(tmp_path):
    mask = np.zeros((4, 5), bool)
    mask[1:3, 2:4] = True
    detection = Detection("7", "mug", CUBE, metallic=True, mask=mask)
    write_detections(tmp_path, DetectionSet("000009", "seg", [detection], {"total": 0.2}))
    back = read_detections(tmp_path / "000009.detections.json")
    assert back.detector == "seg" and back.detections[0].metallic
    assert np.array_equal(back.detections[0].mask, mask)


def test_evaluate_without_results_is_an_input_error(tmp_path, dataset):
    (tmp_path / "empty").mkdir()
    command = [
        sys.executable,
        "-m",
        "graspctl",
        "evaluate",
        str(tmp_path / "empty"),
        "--labels",
        str(dataset),
        "-o",
        str(tmp_path / "r"),
    ]
    run = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert (
        run.returncode == 2
        and "holds no result files" in run.stderr
        and len(run.stderr.strip().splitlines()) == 1
    )


def test_grasps_scored_against_another_datasets_labels_are_an_error(tmp_path):
    """The demo's tabletop and double scenes share capture ids: tabletop grasps against the double
    labels used to score 0 % silently; now it is one line naming both folders, exit 2."""
    demo = Path(__file__).resolve().parents[1] / "graspctl" / "data" / "demo"
    grasps = tmp_path / "grasps"

    def graspctl(*args):
        command = [sys.executable, "-m", "graspctl", *map(str, args)]
        return subprocess.run(command, capture_output=True, text=True, timeout=300)

    assert graspctl("plan", demo / "tabletop", "--gt-detections", "-o", grasps, "-q").returncode == 0
    wrong = graspctl("evaluate", grasps, "--labels", demo / "double", "-o", tmp_path / "wrong")
    assert wrong.returncode == 2 and "Traceback" not in wrong.stderr
    (line,) = wrong.stderr.strip().splitlines()
    assert "tabletop" in line and "double" in line and "planned on" in line
    right = graspctl("evaluate", grasps, "--labels", demo / "tabletop", "-o", tmp_path / "right")
    assert right.returncode == 0, right.stderr
