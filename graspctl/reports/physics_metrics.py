"""Executing a grasp file's grasps in simulation (`evaluate --physics`): the rows of
`physics_captures.csv` (one per simulated grasp: its geometric verdict beside its physical one, the
failing phase and cause) and the summary fields of the report's rows.

Only captures whose labels give meshes (or cuboids) are simulated; a capture labelled by points or poses
gets a note. The physical success rate counts the same captures as the geometric one: a capture without
a grasp, or one that failed to plan, is a physical failure too. Left out of `physics_n`: a grasp whose
gripper and modality have no simulated tool (named in the notes), and a capture whose labelled scene
does not stand in simulation (its target moves as the scene settles, before the tool moves; counted in
`physics_unstable_scenes`), since it tests the labels, not the grasp.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from graspctl.core.grasp import Grasp
from graspctl.grippers.simulation import UNSTABLE
from graspctl.io.dataset import GroundTruth
from graspctl.reports.grasp_checks import MESHES_READ, Verdict
from graspctl.reports.physical_scene import PhysicalScene, physical_scene
from graspctl.reports.physics_checks import NOT_SIMULATED, simulate_grasp

if TYPE_CHECKING:
    from pathlib import Path

    from graspctl.reports.grasp_metrics import FileToScore

NO_GRASP = "no feasible grasp"

_LAST: list[tuple[GroundTruth, PhysicalScene]] = []  # the scene built last, per process


def scene_for(ground: GroundTruth, mesh_root: Path | None) -> PhysicalScene:
    """The capture's physical scene; the one built last is kept, for the capture's other files."""
    if _LAST and _LAST[0][0] is ground:
        return _LAST[0][1]
    scene = physical_scene(ground.labels, mesh_root, MESHES_READ)
    _LAST[:] = [(ground, scene)]
    return scene


def simulate_file(
    item: FileToScore, judge: Callable[[Grasp], Verdict], row: dict[str, Any]
) -> tuple[list[dict[str, Any]], list[str]]:
    """The file's rank-0 grasp (every grasp with `every_grasp`) executed on its capture's labelled
    objects: one row each (the file's `row` fields, the grasp, its geometric and physical verdicts), and
    notes on what could not be simulated."""
    assert item.physics is not None
    plan = item.plan
    kind = item.ground.labels.ground_truth_kind
    if kind != "mesh":
        return [], [f"{item.path}: capture {plan.capture}'s labels give {kind}, not meshes; not simulated"]
    if plan.best is None:
        return [row | {"rank": None, "physics_valid": False, "physics_cause": NO_GRASP}], []
    try:
        scene = scene_for(item.ground, item.mesh_root)
    except ValueError as err:
        return [], [f"{item.path}: capture {plan.capture} cannot be simulated ({err})"]
    names = {o.name for o in scene.objects}
    rows, notes = [], []
    for grasp in plan.grasps if item.physics.every_grasp else plan.grasps[:1]:
        verdict = judge(grasp)
        targets = [t for t in (verdict.target or "").split("+") if t in names]
        seed = f"{plan.capture}|{plan.planner}|{plan.gripper}|{grasp.rank}"
        physical = simulate_grasp(grasp, item.gripper, scene, targets, item.physics, seed)
        if physical.cause == NOT_SIMULATED:
            notes.append(f"{item.path}: {grasp.modality} grasps of gripper {plan.gripper} are not simulated")
        rows.append(
            row
            | {"rank": grasp.rank, "object_id": grasp.object_id, "modality": grasp.modality}
            | {"score": grasp.score}
            | {"target": verdict.target, "valid": verdict.valid, "reason": verdict.reason}
            | physical.fields()
        )
    return rows, list(dict.fromkeys(notes))


def summary_fields(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """A report row's physics fields from its capture rows: success rate and count, how often the two
    verdicts disagree, and the commonest cause of failure."""
    counted, unstable = [], 0
    for r in rows:
        if r.get("physics_cause") == UNSTABLE:  # the labelled scene does not stand: no test of a grasp
            unstable += 1
        elif r.get("physics_valid") is not None:
            counted.append(r)
        elif r.get("modality") is None and "physics_cause" not in r:  # failed to plan
            counted.append(r | {"physics_valid": False, "physics_cause": NO_GRASP})
    causes = Counter(str(r["physics_cause"]) for r in counted if not r["physics_valid"])
    return {
        "physics_n": len(counted),
        "physics_success_rate": (
            sum(bool(r["physics_valid"]) for r in counted) / len(counted) if counted else float("nan")
        ),
        "geometric_valid_physics_fail": sum(bool(r["valid"]) and not r["physics_valid"] for r in counted),
        "geometric_invalid_physics_ok": sum(not r["valid"] and bool(r["physics_valid"]) for r in counted),
        "physics_main_failure": causes.most_common(1)[0][0] if causes else None,
        "physics_unstable_scenes": unstable,
    }
