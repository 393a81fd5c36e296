"""`graspctl evaluate`: match result files to ground truth by capture id and build the report.

Result kinds found in the results folder (searched recursively): detections (`*.detections.json`).
Each kind contributes its rows; planners add theirs as they land.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from graspctl.errors import InputError
from graspctl.io.dataset import DatasetSource, GroundTruth
from graspctl.io.detections_json import SUFFIX as DETECTIONS_SUFFIX
from graspctl.io.detections_json import read_detections
from graspctl.io.sources import open_captures
from graspctl.reports.detection_metrics import CaptureResult, MatchOptions, evaluate_capture
from graspctl.reports.report import Report


@dataclass(frozen=True)
class EvaluateOptions:
    match: MatchOptions = field(default_factory=MatchOptions)


def load_ground_truth(path: str | Path) -> tuple[str, dict[str, GroundTruth]]:
    """(scenario name, ground truth by capture id) from a labelled dataset or any labelled source."""
    source = open_captures(path)
    if isinstance(source, DatasetSource):
        truth = {g.capture_id: g for g in source.ground_truth()}
        scenario = source.scenario
        source.close()
    else:
        truth = {c.id: GroundTruth(c.id, c.labels, c.instance_mask) for c in source.captures() if c.labels}
        scenario = source.format
    if not truth:
        raise InputError(path, "holds no labelled captures")
    return scenario, truth


def evaluate(results: str | Path, labels: str | Path, options: EvaluateOptions = EvaluateOptions()) -> Report:
    results = Path(results)
    if not results.exists():
        raise InputError(results, "no such file or folder")
    scenario, truth = load_ground_truth(labels)
    report = Report(rows=[], inputs={"results": str(results), "labels": str(labels)})
    detection_files = sorted(results.rglob(f"*{DETECTIONS_SUFFIX}")) if results.is_dir() else [results]
    if detection_files:
        _detections(report, detection_files, truth, scenario, options.match)
    if not report.rows:
        raise InputError(results, "holds no result files this graspctl can evaluate")
    return report


def _detections(
    report: Report, files: list[Path], truth: dict[str, GroundTruth], scenario: str, match
) -> None:
    by_detector: dict[str, list[tuple[CaptureResult, float | None]]] = defaultdict(list)
    for path in files:
        result = read_detections(path)
        ground = truth.get(result.capture)
        if ground is None:
            report.notes.append(f"{path}: capture {result.capture} has no labels; not scored")
            continue
        scored = evaluate_capture(
            result.capture, result.detections, ground.labels, ground.instance_mask, match
        )
        by_detector[result.detector].append((scored, result.timing_s.get("total")))
    objects = []
    for detector, scored in sorted(by_detector.items()):
        captures = [s for s, _ in scored]
        times = np.array([t for _, t in scored if t is not None], dtype=float)
        found = [o for c in captures for o in c.objects if o.expected and o.detection is not None]
        matched = sum(c.matched for c in captures)
        missed = sum(c.missed for c in captures)
        spurious = sum(c.spurious for c in captures)
        masks = [o.mask_iou for o in found if o.mask_iou is not None]
        material = [o.metallic_correct for o in found]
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
                "captures_without_result": len(set(truth) - {c.capture for c in captures}),
            }
        )
        objects += [
            asdict(o) | {"detector": detector, "scenario": scenario} for c in captures for o in c.objects
        ]
    report.tables["detection_objects"] = pd.DataFrame(objects)
