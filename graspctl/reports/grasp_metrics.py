"""Scoring grasp files against ground truth: whether each capture's chosen grasp (rank 0) succeeds,
which modality it uses (the columns of the multimodal paper's Table I), planning times, and the same
per object (each object's first grasp in the ranking, as a pick-everything sequence would use it).
`object_coverage` (labelled visible objects with a valid grasp) is what compares grippers: the paper's
Panda and Schmalz results count the objects each could pick."""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import pandas as pd

from graspctl.core.grasp import MODALITIES, Grasp, GraspPlan
from graspctl.errors import InputError
from graspctl.grippers.registry import load_gripper
from graspctl.grippers.spec import GripperSpec
from graspctl.io.dataset import GroundTruth
from graspctl.io.failures import read_failures
from graspctl.io.grasp_json import read_grasps
from graspctl.pipeline.workers import forked_pool
from graspctl.reports.grasp_checks import (
    MESHES_READ,
    CheckOptions,
    GroundTruthScene,
    TruthScene,
    Verdict,
    check_grasp,
)
from graspctl.reports.physics_checks import PhysicsOptions
from graspctl.reports.physics_metrics import simulate_file, summary_fields
from graspctl.reports.points_truth import PointsGroundTruthScene
from graspctl.reports.pose_truth import check_by_pose

if TYPE_CHECKING:
    from graspctl.reports.evaluate import Truth

MIN_VISIBLE = 0.1  # objects less visible than this are not expected to be picked


GroupKey = tuple[str, str, str]  # planner, gripper, detections: what one summary row covers


class FileToScore(NamedTuple):
    """One grasp file, read, with what checking it needs (`physics`: the simulation's options, None
    when the grasps are not executed)."""

    path: Path
    plan: GraspPlan
    ground: GroundTruth
    mesh_root: Path | None
    gripper: GripperSpec
    options: CheckOptions
    physics: PhysicsOptions | None = None


class ScoredFile(NamedTuple):
    """One grasp file's verdicts: the row of its capture (its rank-0 grasp), one row per object (each
    object's first grasp in the ranking) and, executed in simulation, one row per simulated grasp."""

    key: GroupKey
    capture_row: dict[str, Any]
    object_rows: list[dict[str, Any]]
    physics_rows: list[dict[str, Any]]
    notes: list[str]


@dataclass
class GraspScores:
    """What scoring grasp files gives a report: one summary row per planner x gripper x detections,
    the per-capture and per-object tables, and notes on files left out or scored as failures."""

    rows: list[dict[str, Any]]
    captures: pd.DataFrame
    objects: pd.DataFrame
    notes: list[str] = field(default_factory=list)
    physics: pd.DataFrame | None = None  # one row per simulated grasp, when grasps were executed


def score_file(item: FileToScore) -> ScoredFile:
    """One grasp file against its capture's ground truth."""
    plan = item.plan
    judge, kind, volume = _judge(item, plan.capture)
    detections = str(plan.planner_params.get("detections", "-"))
    row: dict[str, Any] = {
        "capture": plan.capture,
        "planner": plan.planner,
        "gripper": plan.gripper,
        "file": str(item.path),
    }
    row |= {"detections": detections, "time_s": plan.timing_s.get("total")}
    row["ground_truth"] = kind
    row["labelled_objects"] = sum(
        o.visible_fraction is None or o.visible_fraction >= MIN_VISIBLE for o in item.ground.labels.objects
    )
    if plan.best is None:
        capture_row = row | {
            "modality": None,
            "valid": False,
            "reason": "no feasible grasp",
            "score": float("nan"),
        }
    else:
        verdict = judge(plan.best)
        capture_row = (
            row
            | {"modality": plan.best.modality, "valid": verdict.valid, "reason": verdict.reason}
            | {"target": verdict.target, "object_id": plan.best.object_id, "score": plan.best.score}
            | {"off_target": verdict.off_target}
            | verdict.details
        )
    capture_row |= volume
    picked: set[str] = set()
    seen: set[str] = set()
    object_rows = []
    for grasp in plan.grasps:
        if grasp.object_id in seen:
            continue
        seen.add(grasp.object_id)
        verdict = judge(grasp)
        if verdict.valid and verdict.target:
            picked |= set(verdict.target.split("+"))
        object_rows.append(
            row
            | {"object_id": grasp.object_id, "object_class": grasp.object_class, "modality": grasp.modality}
            | {"valid": verdict.valid, "reason": verdict.reason, "target": verdict.target}
        )
    capture_row["objects_picked"] = len(picked)
    physics_rows, notes = ([], []) if item.physics is None else simulate_file(item, judge, row)
    if physics_rows:  # the first is the rank-0 grasp's (or the capture's without a grasp)
        capture_row |= {k: v for k, v in physics_rows[0].items() if k.startswith("physics_")}
    return ScoredFile((plan.planner, plan.gripper, detections), capture_row, object_rows, physics_rows, notes)


def _judge(item: FileToScore, capture: str) -> tuple[Callable[[Grasp], Verdict], str, dict[str, Any]]:
    """How the file's grasps are judged: the check against its capture's ground truth, the kind of
    that ground truth, and the grasping-volume fields of its capture row."""
    if item.ground.labels.ground_truth_kind == "pose":
        return (lambda grasp: check_by_pose(grasp, item.ground)), "pose", {}
    try:
        scene = ground_truth_scene(item.ground, item.mesh_root)
    except ValueError as err:
        raise InputError(item.path, f"cannot be scored against capture {capture}'s labels: {err}") from None
    return (
        lambda grasp: check_grasp(grasp, scene, item.gripper, item.options),
        scene.kind,
        _volume_fields(scene, item.gripper),
    )


_LAST_SCENE: list[tuple[GroundTruth, Path | None, TruthScene]] = []  # the scene built last, per process


def ground_truth_scene(ground: GroundTruth, mesh_root: Path | None) -> TruthScene:
    """The scene grasps are checked in: meshes at their poses, or, when the dataset publishes points,
    the objects' points and the measured rest of the scene. The scene built last is kept, so the
    grasp files of one capture (one per planner and gripper) share it."""
    if _LAST_SCENE and _LAST_SCENE[0][0] is ground and _LAST_SCENE[0][1] == mesh_root:
        return _LAST_SCENE[0][2]
    scene: TruthScene
    if ground.labels.ground_truth_kind == "points":
        scene = PointsGroundTruthScene(ground.labels, ground.rest_points)
    else:
        scene = GroundTruthScene(ground.labels, mesh_root, MESHES_READ)
    _LAST_SCENE[:] = [(ground, mesh_root, scene)]
    return scene


def _volume_fields(scene: TruthScene, gripper: GripperSpec) -> dict:
    """For a scene of one object (the spheres paper's protocol): its narrowest width and whether it is
    within the gripper's grasping volume (at most the gripper's span)."""
    span = grasp_span_m(gripper)
    if span is None or len(scene.labels.objects) != 1:
        return {}
    width = scene.narrowest_width(scene.labels.objects[0].object_id)
    return {"narrowest_width_m": width, "within_volume": width <= span}


def grasp_span_m(gripper: GripperSpec) -> float | None:
    """The widest object the gripper can close around: a jaw gripper's opening, a hand's reach between
    thumb and fingers (its spheres model); None for suction and magnetic tools."""
    if gripper.kind == "parallel":
        return gripper.max_opening_m
    if gripper.kind == "hand" and gripper.urdf is not None:
        from graspctl.pipeline.spheres.hand_model import hand_model_for

        return hand_model_for(gripper).span_m
    return None


def score_grasps(
    files: list[Path],
    truth: Truth,
    options: CheckOptions | None = None,
    grippers: dict[str, GripperSpec] | None = None,
    jobs: int = 1,
    physics: PhysicsOptions | None = None,
) -> GraspScores:
    """Score grasp files against `truth`: one summary row per planner x gripper x detections, with
    per-capture and per-object tables; with `jobs` > 1 the files are checked in that many processes
    (the same rows). A capture that failed to plan (its folder's failures file) counts as a failure.
    With `physics`, each file's rank-0 grasp (every grasp, with `physics.every_grasp`) is also executed
    in simulation (`physics_metrics`)."""
    grippers = dict(grippers or {})
    work, notes = files_to_score(files, truth, options or CheckOptions(), grippers)
    work = [item._replace(physics=physics) for item in work]
    # checked capture by capture, so that the files of one capture share its ground-truth scene
    by_capture = sorted(range(len(work)), key=lambda k: work[k].plan.capture)
    if jobs > 1 and len(work) > 1:
        with forked_pool(jobs) as pool:
            results = list(pool.map(score_file, [work[k] for k in by_capture]))
    else:
        results = [score_file(work[k]) for k in by_capture]
    scored = [result for _, result in sorted(zip(by_capture, results, strict=True))]
    groups: dict[GroupKey, list[dict[str, Any]]] = defaultdict(list)
    folders: dict[Path, GroupKey] = {}
    object_rows, physics_rows = [], []
    for item, result in zip(work, scored, strict=True):
        folders[item.path.parent] = result.key
        groups[result.key].append(result.capture_row)
        object_rows += result.object_rows
        physics_rows += result.physics_rows
        notes += result.notes
    for folder, key in folders.items():
        failed, failed_notes = failure_rows(folder, key, truth, grippers[key[1]])
        groups[key] += failed
        notes += failed_notes
    objects = pd.DataFrame(object_rows)
    keys = sorted(groups)
    rows = [summary_row(key, groups[key], objects, truth.scenario) for key in keys]
    if physics is not None:
        for row, key in zip(rows, keys, strict=True):
            row |= summary_fields(groups[key])
    captures = pd.DataFrame([row for key in keys for row in groups[key]])
    return GraspScores(
        rows, captures, objects, notes, pd.DataFrame(physics_rows) if physics is not None else None
    )


def files_to_score(
    files: list[Path], truth: Truth, options: CheckOptions, grippers: dict[str, GripperSpec]
) -> tuple[list[FileToScore], list[str]]:
    """The files whose capture has labels, each with its gripper (loaded into `grippers` once per
    name), and a note for each file left out."""
    work, notes = [], []
    for path in files:
        plan = read_grasps(path)
        ground = truth.by_capture.get(plan.capture)
        if ground is None:
            notes.append(f"{path}: capture {plan.capture} has no labels; not scored")
            continue
        if plan.gripper not in grippers:
            try:
                grippers[plan.gripper] = load_gripper(plan.gripper)
            except InputError as err:
                raise InputError(path, f"gripper {plan.gripper!r} is not known ({err.problem})") from None
        work.append(FileToScore(path, plan, ground, truth.mesh_root, grippers[plan.gripper], options))
    return work, notes


def failure_rows(
    folder: Path, key: GroupKey, truth: Truth, gripper: GripperSpec
) -> tuple[list[dict[str, Any]], list[str]]:
    """A failed capture row for each capture the folder's failures file names, and a note for each."""
    rows, notes = [], []
    for capture, reason in read_failures(folder).items():
        labels = truth.by_capture.get(capture)
        expected = len(labels.labels.objects) if labels is not None else 0
        volume = (
            _volume_fields(ground_truth_scene(labels, truth.mesh_root), gripper)
            if labels is not None and labels.labels.ground_truth_kind != "pose"
            else {}
        )
        rows.append(
            {"capture": capture, "planner": key[0], "gripper": key[1], "detections": key[2], "file": None}
            | {"time_s": None, "labelled_objects": expected, "objects_picked": 0, "modality": None}
            | {"valid": False, "reason": f"failed: {reason}"}
            | volume
        )
        notes.append(f"{folder}: capture {capture} failed to plan ({reason}); scored as a failure")
    return rows, notes


def summary_row(
    key: GroupKey, rows: list[dict[str, Any]], objects: pd.DataFrame, scenario: str
) -> dict[str, Any]:
    """One report row from one group's capture rows and the per-object table."""
    planner, gripper, detections = key
    times = np.array([r["time_s"] for r in rows if r["time_s"] is not None], dtype=float)
    chosen = Counter(r["modality"] for r in rows if r["modality"])
    mine = (
        objects[
            (objects.planner == planner) & (objects.gripper == gripper) & (objects.detections == detections)
        ]
        if len(objects)
        else objects
    )
    per_object = Counter(mine.modality) if len(mine) else Counter()
    failures = Counter(r["reason"] for r in rows if not r["valid"])
    record = {
        "kind": "grasps",
        "planner": planner,
        "gripper": gripper,
        "scenario": scenario,
        "detections": detections,
        "n": len(rows),
        "success_rate": float(np.mean([r["valid"] for r in rows])),
        "time_median_s": float(np.median(times)) if times.size else float("nan"),
        "time_p95_s": float(np.percentile(times, 95)) if times.size else float("nan"),
        "no_grasp": sum(r["modality"] is None for r in rows),
        "object_success_rate": float(mine.valid.mean()) if len(mine) else float("nan"),
        "objects_planned": len(mine),
        # labelled objects (visible) that have a valid grasp: what a gripper can pick at all
        "object_coverage": sum(r["objects_picked"] for r in rows)
        / max(sum(r["labelled_objects"] for r in rows), 1),
        "main_failure": failures.most_common(1)[0][0] if failures else None,
        "ground_truth": ",".join(sorted({str(r.get("ground_truth", "-")) for r in rows})),
    }
    within = [r["valid"] for r in rows if r.get("within_volume")]
    if any("within_volume" in r for r in rows):  # the paper's robot results count such objects only
        record["n_within_volume"] = len(within)
        record["success_rate_within_volume"] = float(np.mean(within)) if within else float("nan")
    if any("reach_valid" in r for r in rows):  # hand poses: the spheres paper's reach test, beside closing
        reach = [bool(r.get("reach_valid", False)) for r in rows]
        record["reach_success_rate"] = float(np.mean(reach))
        inside = [bool(r.get("reach_valid", False)) for r in rows if r.get("within_volume")]
        if inside:
            record["reach_success_rate_within_volume"] = float(np.mean(inside))
    if chosen.get("multi_cup"):  # the multi-cup paper's motivation: cups on objects not picked
        record["n_multi_cup"] = chosen["multi_cup"]
        record["off_target_rate"] = float(np.mean([bool(r.get("off_target")) for r in rows]))
    record |= {f"n_{m}": chosen.get(m, 0) for m in MODALITIES if m not in ("multi_cup", "hand")}
    record |= {f"objects_{m}": per_object.get(m, 0) for m in MODALITIES if m not in ("multi_cup", "hand")}
    return record
