"""`graspctl evaluate`: match result files to ground truth by capture id and build the report.

Result kinds found in the results folder (searched recursively): detections (`*.detections.json`),
registrations (`registration.json` folders of `register-views`) and grasps (`*.grasps.json`).
Each kind contributes its rows; planners add theirs as they land.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from graspctl.core.capture import Capture
from graspctl.core.detection import Detection
from graspctl.errors import InputError
from graspctl.io.dataset import DatasetSource, GroundTruth
from graspctl.io.detections_json import SUFFIX as DETECTIONS_SUFFIX
from graspctl.io.detections_json import read_detections
from graspctl.io.grasp_json import GRASPS_SUFFIX, read_grasps
from graspctl.io.registration_json import FILE as REGISTRATION_FILE
from graspctl.io.source_base import every_capture
from graspctl.io.sources import open_captures
from graspctl.reports.calibration import calibration_seconds
from graspctl.reports.detection_metrics import CaptureResult, MatchOptions, evaluate_capture
from graspctl.reports.grasp_checks import CheckOptions
from graspctl.reports.grasp_metrics import score_grasps
from graspctl.reports.overlays import best_and_worst
from graspctl.reports.physics_checks import PhysicsOptions
from graspctl.reports.plots import summary_figures
from graspctl.reports.points_truth import measured_rest
from graspctl.reports.pose_metrics import ADD_S_GOOD_M, POSE_MIN_VISIBLE, pose_error
from graspctl.reports.registration_metrics import score_registration
from graspctl.reports.report import Report
from graspctl.reports.views_truth import SCENARIO as VIEWS_SCENARIO
from graspctl.reports.views_truth import holds_view_sets, view_set_truth


@dataclass(frozen=True)
class EvaluateOptions:
    match: MatchOptions = field(default_factory=MatchOptions)
    checks: CheckOptions = field(default_factory=CheckOptions)
    figures: bool = True  # plots and overlays for report.html
    jobs: int = 1  # processes checking grasp files
    physics: PhysicsOptions | None = None  # execute grasps in simulation too (`physics_metrics`)


@dataclass
class Truth:
    scenario: str
    by_capture: dict[str, GroundTruth]
    mesh_root: Path | None  # where the labels' mesh references resolve
    notes: list[str] = field(default_factory=list)  # what could not be made ground truth


def load_ground_truth(path: str | Path) -> Truth:
    """Ground truth by capture id from a labelled dataset, any labelled source, or a folder of three-view
    sets (their registered measured surface, `views_truth`)."""
    if holds_view_sets(path):
        by_capture, notes = view_set_truth(path)
        if not by_capture:
            raise InputError(path, "holds no three-view set that registers")
        return Truth(VIEWS_SCENARIO, by_capture, None, notes)
    source = open_captures(path)
    try:
        if isinstance(source, DatasetSource):
            truth = Truth(source.scenario, {g.capture_id: g for g in source.ground_truth()}, source.path)
        else:
            labelled = {c.id: _ground_truth(c) for c in every_capture(source) if c.labels}
            truth = Truth(source.format, labelled, None)
    finally:
        source.close()
    if not truth.by_capture:
        raise InputError(path, "holds no labelled captures")
    return truth


def _ground_truth(capture: Capture) -> GroundTruth:
    """A real capture's labels; when they are points, also the measured rest of its scene."""
    labels = capture.labels
    if labels is None:
        raise InputError(Path(capture.source_path or capture.id), f"capture {capture.id} has no labels")
    rest = (
        measured_rest(capture, labels, capture.instance_mask)
        if labels.ground_truth_kind == "points"
        else None
    )
    return GroundTruth(
        capture.id, labels, capture.instance_mask, rest, capture.intrinsics, capture.workspace_mask
    )


def evaluate(results: str | Path, labels: str | Path, options: EvaluateOptions = EvaluateOptions()) -> Report:
    results = Path(results)
    if not results.exists():
        raise InputError(results, "no such file or folder")
    truth = load_ground_truth(labels)
    report = Report(rows=[], inputs={"results": str(results), "labels": str(labels)})
    report.calibration_s = calibration_seconds()
    report.notes += truth.notes
    detection_files = sorted(results.rglob(f"*{DETECTIONS_SUFFIX}")) if results.is_dir() else [results]
    detection_files = [f for f in detection_files if f.name.endswith(DETECTIONS_SUFFIX)]
    if detection_files:
        _detections(report, detection_files, truth, options.match)
    registration_files = sorted(results.rglob(REGISTRATION_FILE)) if results.is_dir() else []
    if registration_files:
        _registrations(report, registration_files, truth)
    grasp_files = sorted(results.rglob(f"*{GRASPS_SUFFIX}")) if results.is_dir() else [results]
    grasp_files = [f for f in grasp_files if f.name.endswith(GRASPS_SUFFIX)]
    grasp_files = _planned_on(grasp_files, Path(labels), results, report)
    if grasp_files:
        scores = score_grasps(grasp_files, truth, options.checks, jobs=options.jobs, physics=options.physics)
        report.rows += scores.rows
        report.tables |= {"grasp_captures": scores.captures, "grasp_objects": scores.objects}
        if scores.physics is not None:
            report.tables["physics_captures"] = scores.physics
            if options.figures and options.physics is not None and len(scores.physics):
                _filmstrips(report, scores.physics, truth, options.physics)
        report.notes += scores.notes
    if not report.rows:
        raise InputError(results, "holds no result files this graspctl can evaluate")
    if options.figures:
        report.figures |= summary_figures(report)
        if (
            "grasp_captures" in report.tables
            and len(report.tables["grasp_captures"])
            and truth.scenario != VIEWS_SCENARIO  # unorganised clouds: no image to draw grasps on
        ):
            report.figures |= best_and_worst(report.tables["grasp_captures"], Path(labels))
    return report


def _planned_on(files: list[Path], labels: Path, results: Path, report: Report) -> list[Path]:
    """The grasp files planned on the labelled source. A file that records another source by its
    absolute path (the capture ids of two synthetic datasets agree: 000000, 000001...) is left out with
    a note; when every file does, the request is an error naming both folders, not a report of 0 %."""
    root = labels.resolve()
    kept, elsewhere = [], set()
    for path in files:
        source = read_grasps(path).source_path
        if source is None or not Path(source).is_absolute():  # relative to a working folder not known here
            kept.append(path)
            continue
        planned = Path(source).resolve()
        if planned == root or root in planned.parents or planned in root.parents:
            kept.append(path)
        else:
            elsewhere.add(str(planned))
            report.notes.append(f"{path}: planned on {planned}, not on {root}; not scored")
    if files and not kept:
        raise InputError(results, f"the grasps were planned on {', '.join(sorted(elsewhere))}, not on {root}")
    return kept


def _detections(report: Report, files: list[Path], all_truth: Truth, match: MatchOptions) -> None:
    truth, scenario = all_truth.by_capture, all_truth.scenario
    by_detector: dict[str, list[tuple[CaptureResult, float | None]]] = defaultdict(list)
    meshes: dict = {}
    for path in files:
        result = read_detections(path)
        ground = truth.get(result.capture)
        if ground is None:
            report.notes.append(f"{path}: capture {result.capture} has no labels; not scored")
            continue
        if ground.labels.ground_truth_kind == "pose":
            report.notes.append(
                f"{path}: capture {result.capture}'s labels give poses only (no mask, cuboid or points); "
                "detections not scored"
            )
            continue
        scored = evaluate_capture(
            result.capture, result.detections, ground.labels, ground.instance_mask, match
        )
        _score_poses(scored, result.detections, ground, path.parent, all_truth.mesh_root, meshes)
        by_detector[result.detector].append((scored, result.timing_s.get("total")))
    objects = []
    for detector, runs in sorted(by_detector.items()):
        captures = [s for s, _ in runs]
        times = np.array([t for _, t in runs if t is not None], dtype=float)
        found = [o for c in captures for o in c.objects if o.expected and o.detection is not None]
        matched = sum(c.matched for c in captures)
        missed = sum(c.missed for c in captures)
        spurious = sum(c.spurious for c in captures)
        masks = [o.mask_iou for o in found if o.mask_iou is not None]
        expected = [o for c in captures for o in c.objects if o.expected and o.instance_iou is not None]
        instance = [o.instance_iou for o in expected if o.instance_iou]
        material = [o.metallic_correct for o in found if o.metallic_correct is not None]
        report.rows.append(
            {
                "kind": "detections",
                "planner": detector,
                "gripper": None,
                "scenario": scenario,
                "n": len(captures),
                "success_rate": matched / (matched + missed) if matched + missed else float("nan"),
                "time_median_s": float(np.median(times)) if times.size else float("nan"),
                "time_p95_s": float(np.percentile(times, 95)) if times.size else float("nan"),
                "iou3d_mean": float(np.mean([o.iou3d for o in found])) if found else float("nan"),
                "corner_error_mean_m": float(np.mean([o.corner_error_m for o in found]))
                if found
                else float("nan"),
                "mask_iou_mean": float(np.mean(masks)) if masks else float("nan"),
                "metallic_accuracy": float(np.mean(material)) if material else float("nan"),
                "matched": matched,
                "missed": missed,
                "spurious": spurious,
                "precision": matched / (matched + spurious) if matched + spurious else float("nan"),
                "recall": matched / (matched + missed) if matched + missed else float("nan"),
                # instance segmentation (masks matched on mask IoU alone, at MatchOptions.min_mask_iou)
                "instance_recall": len(instance) / len(expected) if expected else float("nan"),
                "instance_mask_iou": float(np.mean(instance)) if instance else float("nan"),
                "captures_without_result": len(set(truth) - {c.capture for c in captures}),
            }
            | _pose_fields(captures)
        )
        objects += [
            asdict(o) | {"detector": detector, "scenario": scenario} for c in captures for o in c.objects
        ]
    report.tables["detection_objects"] = pd.DataFrame(objects)


def _score_poses(
    scored: CaptureResult,
    detections: list[Detection],
    ground: GroundTruth,
    folder: Path,
    mesh_root: Path | None,
    meshes: dict,
) -> None:
    """ADD-S and class of each matched detection that carries a pose estimate, into its object's result."""
    labels = {o.object_id: o for o in ground.labels.objects}
    for result in scored.objects:
        if result.detection is None:
            continue
        detection = detections[result.detection]
        if detection.pose is None or detection.mesh is None or detection.pose_score is None:
            continue  # the labels' own poses, or none: nothing was estimated
        obj = labels[result.object_id]
        if obj.pose is None:
            continue
        result.adds_m = pose_error(detection, obj, folder, mesh_root, meshes)
        result.class_correct = detection.class_name == obj.class_name or obj.class_name.endswith(
            "_" + detection.class_name
        )


def _pose_fields(captures: list[CaptureResult]) -> dict:
    """The pose columns of a detections row, when the detector estimated poses: of the objects at least
    `POSE_MIN_VISIBLE` visible that have a labelled pose, the share whose matched detection's pose lies
    within `ADD_S_GOOD_M` (ADD-S; a missed object counts as wrong), the median ADD-S and the share of
    estimates that name the right class."""
    judged = [
        o
        for c in captures
        for o in c.objects
        if o.expected and (o.visible_fraction is None or o.visible_fraction >= POSE_MIN_VISIBLE)
    ]
    posed = [o for o in judged if o.adds_m is not None]
    if not posed:
        return {}
    errors = np.array([o.adds_m for o in posed], dtype=float)
    return {
        "pose_n": len(judged),
        "pose_within_1cm_rate": float((errors < ADD_S_GOOD_M).sum() / len(judged)),
        "adds_median_m": float(np.median(errors)),
        "pose_class_accuracy": float(np.mean([bool(o.class_correct) for o in posed])),
    }


def _registrations(report: Report, files: list[Path], truth: Truth) -> None:
    scores = []
    for path in files:
        score = score_registration(path, truth.by_capture, truth.mesh_root)
        if score is None:
            report.notes.append(f"{path}: its views have no labels; not scored")
        else:
            scores.append(score)
    if not scores:
        return
    views = [v for s in scores for v in s.views]
    moved = [v for v in views if not v.reference]  # the reference view is the identity by construction
    rotation = np.array([v.rotation_deg for v in moved] or [0.0])
    translation = np.array([v.translation_m for v in moved] or [0.0])
    distances = [s.cloud_to_mesh_m for s in scores if s.cloud_to_mesh_m is not None]
    times = np.array([s.time_s for s in scores if s.time_s is not None], dtype=float)
    good = [all(v.rotation_deg < 1.0 and v.translation_m < 0.003 for v in s.views) for s in scores]
    report.rows.append(
        {
            "kind": "registration",
            "planner": "register-views",
            "gripper": None,
            "scenario": truth.scenario,
            "n": len(scores),
            "success_rate": float(np.mean(good)),  # every view within 1 degree and 3 mm
            "time_median_s": float(np.median(times)) if times.size else float("nan"),
            "time_p95_s": float(np.percentile(times, 95)) if times.size else float("nan"),
            "rotation_error_median_deg": float(np.median(rotation)),
            "rotation_error_max_deg": float(rotation.max()),
            "translation_error_median_m": float(np.median(translation)),
            "translation_error_max_m": float(translation.max()),
            "cloud_to_mesh_mean_m": float(np.mean(distances)) if distances else float("nan"),
        }
    )
    report.tables["registration_views"] = pd.DataFrame([asdict(v) for v in views])


def _filmstrips(report: Report, table: pd.DataFrame, truth: Truth, options: PhysicsOptions) -> None:
    """The best and worst simulated captures' filmstrips, or a note on why none could be drawn."""
    from graspctl.reports.physics_film import choose, filmstrip
    from graspctl.reports.physics_metrics import scene_for

    for name, row in choose(table).items():
        scene = scene_for(truth.by_capture[str(row["capture"])], truth.mesh_root)
        targets = [t for t in str(row["target"]).split("+") if t in {o.name for o in scene.objects}]
        if not targets:
            continue
        try:
            png = filmstrip(row, scene, targets, options)
        except RuntimeError as err:
            report.notes.append(f"filmstrips not drawn: {err}")
            return
        if png is not None:
            report.figures[f"filmstrip_{name}"] = png
