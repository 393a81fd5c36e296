"""Detections against labels: matching, 3-D IoU, corner error, mask IoU, matched / missed / spurious."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from graspctl.core.cuboid_metrics import corner_error, iou_3d
from graspctl.core.detection import Detection
from graspctl.core.labels import SceneLabels
from graspctl.core.option_checks import within


@dataclass(frozen=True)
class MatchOptions:
    """`min_iou`: a detection counts as finding an object only above this 3-D IoU. Objects less visible
    than `min_visible` are not expected: missing them is not counted and detecting them is no error."""

    min_iou: float = 0.25
    min_visible: float = 0.1

    def __post_init__(self) -> None:
        within("min_iou", self.min_iou, 0.0, 1.0)
        within("min_visible", self.min_visible, 0.0, 1.0)


@dataclass
class ObjectResult:
    capture: str
    object_id: str
    class_name: str
    visible_fraction: float | None
    expected: bool
    detection: int | None
    iou3d: float
    corner_error_m: float
    mask_iou: float | None
    metallic_correct: bool | None
    adds_m: float | None = None  # ADD-S of the matched detection's estimated pose (`pose_metrics`)
    class_correct: bool | None = None  # whether a pose estimate named the labelled class


@dataclass
class CaptureResult:
    capture: str
    objects: list[ObjectResult]
    spurious: int

    @property
    def matched(self) -> int:
        return sum(o.detection is not None and o.expected for o in self.objects)

    @property
    def missed(self) -> int:
        return sum(o.detection is None and o.expected for o in self.objects)


def evaluate_capture(
    capture: str,
    detections: list[Detection],
    labels: SceneLabels,
    instance_mask: np.ndarray | None,
    options: MatchOptions = MatchOptions(),
) -> CaptureResult:
    """Match detections to labelled objects one-to-one, maximising total 3-D IoU (Hungarian method)."""
    objects = [o for o in labels.objects if o.cuboid is not None]
    boxes = [o.cuboid for o in objects if o.cuboid is not None]
    iou = np.array([[iou_3d(d.cuboid, box) for box in boxes] for d in detections]).reshape(
        len(detections), len(objects)
    )
    rows, cols = linear_sum_assignment(-iou) if iou.size else (np.array([], int), np.array([], int))
    match = {c: r for r, c in zip(rows, cols, strict=True) if iou[r, c] >= options.min_iou}
    results = []
    for index, obj in enumerate(objects):
        expected = obj.visible_fraction is None or obj.visible_fraction >= options.min_visible
        found = match.get(index)
        mask_iou = None
        if found is not None and detections[found].mask is not None and instance_mask is not None:
            mask_iou = _mask_iou(detections[found].mask, instance_mask == obj.instance_id)
        results.append(
            ObjectResult(
                capture=capture,
                object_id=obj.object_id,
                class_name=obj.class_name,
                visible_fraction=obj.visible_fraction,
                expected=expected,
                detection=found,
                iou3d=float(iou[found, index]) if found is not None else 0.0,
                corner_error_m=corner_error(detections[found].cuboid, boxes[index])
                if found is not None
                else np.nan,
                mask_iou=mask_iou,
                metallic_correct=None if found is None else detections[found].metallic == obj.metallic,
            )
        )
    spurious = len(detections) - len(match)
    return CaptureResult(capture, results, spurious)


def _mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 0.0
