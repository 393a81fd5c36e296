"""`graspctl demo`: the whole job on the bundled demo datasets — segment, plan with every planner and
gripper that fits the scene (multimodal from ground-truth and from segmented detections; the four
multi-cup planners on the multi-cup bin; spheres on the three-view scenes), evaluate, and write the
reports."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

from graspctl.grippers.registry import load_gripper
from graspctl.pipeline.planning import GROUND_TRUTH, PlanRequest, plan_source
from graspctl.pipeline.segment_batch import segment_source
from graspctl.pipeline.segmentation import SegmentOptions
from graspctl.reports.evaluate import evaluate
from graspctl.reports.hand_pictures import draw_planned_object
from graspctl.reports.report import Report, write_report

DEMO_ROOT = Path(__file__).resolve().parents[1] / "data" / "demo"
# which grippers each scene is planned for: the hybrid everywhere, the single-modality grippers on the
# tabletop scenes of the paper's gripper comparison
SCENES = {
    "tabletop": ("hcg", "panda", "schmalz"),
    "dense": ("hcg",),
    "bin": ("hcg",),
    "double": ("hcg",),
    "metallic": ("hcg",),
}
THREE_VIEW_SCENES = {"single-3view": ("panda", "allegro")}  # the spheres planner's registered objects
MULTI_CUP_SCENES = {"msc-bin": ("msc", "msc-net", "msc-single", "msc-footprint")}  # msc4 gripper


@dataclass
class DemoResult:
    reports: dict[str, Path] = field(default_factory=dict)  # scene -> report folder
    grasps: dict[str, list[Path]] = field(default_factory=dict)  # scene -> grasp folders
    summaries: dict[str, Report] = field(default_factory=dict)


def run_demo(out: str | Path, on_step: Callable[[str], None] | None = None) -> DemoResult:
    out = Path(out)
    result = DemoResult()
    step = on_step or (lambda _message: None)
    for scene, grippers in SCENES.items():
        data, folder = DEMO_ROOT / scene, out / scene
        step(f"{scene}: segment")
        segment_source(data, folder / "detections", SegmentOptions())
        runs = []
        for gripper in grippers:
            spec = load_gripper(gripper)
            step(f"{scene}: plan multimodal / {gripper}")
            runs.append(folder / f"grasps-{gripper}-ground-truth")
            plan_source(data, PlanRequest("multimodal", spec, GROUND_TRUTH), runs[-1])
            if gripper == "hcg":
                runs.append(folder / f"grasps-{gripper}-segment")
                plan_source(data, PlanRequest("multimodal", spec, folder / "detections"), runs[-1])
        _evaluate(result, scene, data, folder, runs, step)
    for scene, planners in MULTI_CUP_SCENES.items():
        data, folder = DEMO_ROOT / scene, out / scene
        runs = []
        for planner in planners:
            step(f"{scene}: plan {planner} / msc4")
            runs.append(folder / f"grasps-{planner}")
            plan_source(data, PlanRequest(planner, load_gripper("msc4"), GROUND_TRUTH), runs[-1])
        _evaluate(result, scene, data, folder, runs, step)
    for scene, grippers in THREE_VIEW_SCENES.items():
        data, folder = DEMO_ROOT / scene, out / scene
        runs = []
        for gripper in grippers:
            step(f"{scene}: register and plan spheres / {gripper}")
            runs.append(folder / f"grasps-{gripper}")
            plan_source(
                data,
                PlanRequest("spheres", load_gripper(gripper)),
                runs[-1],
                on_object=partial(draw_planned_object, runs[-1], gripper),
            )
        _evaluate(result, scene, data, folder, runs, step)
    return result


def _evaluate(
    result: DemoResult, scene: str, data: Path, folder: Path, runs: list[Path], step: Callable[[str], None]
) -> None:
    """One report per scene over everything planned and detected in its folder."""
    step(f"{scene}: evaluate")
    report = evaluate(folder, data)
    result.reports[scene] = write_report(folder / "report", report)
    result.grasps[scene] = runs
    result.summaries[scene] = report
