"""Detections against labels: matching, 3-D IoU, corner error, mask IoU, matched / missed / spurious."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from graspctl.core.cuboid_metrics import corner_error, iou_3d
from graspctl.core.detection import Detection
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.core.option_checks import within


@dataclass(frozen=True)
class MatchOptions:
    """`min_iou`: a detection counts as finding an object only above this 3-D IoU. Objects less visible
    than `min_visible` are not expected: missing them is not counted and detecting them is no error."""

    min_iou: float = 0.25
    min_visible: float = 0.1
    min_mask_iou: float = 0.5  # instance segmentation: a mask finds an object above this mask IoU

    def __post_init__(self) -> None:
        within("min_iou", self.min_iou, 0.0, 1.0)
        within("min_visible", self.min_visible, 0.0, 1.0)
        within("min_mask_iou", self.min_mask_iou, 0.0, 1.0)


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
    # instance segmentation, matched on masks alone: the mask IoU of the detection matched one-to-one
    # to this object's labelled mask (0.0 when none reaches `min_mask_iou`; None without masks)
    instance_iou: float | None = None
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
    instance_ious = _instance_ious(detections, objects, instance_mask, options.min_mask_iou)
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
                instance_iou=None if instance_ious is None else instance_ious[index],
            )
        )
    spurious = len(detections) - len(match)
    return CaptureResult(capture, results, spurious)


def _instance_ious(
    detections: list[Detection],
    objects: list[ObjectLabel],
    instance_mask: np.ndarray | None,
    min_mask_iou: float,
) -> list[float] | None:
    """Per labelled object, the mask IoU of the detection matched to it one-to-one on mask IoU
    (Hungarian method), 0.0 below `min_mask_iou`; None when the labels or a detection lack masks."""
    if instance_mask is None or any(
        d.mask is None or d.mask.shape != instance_mask.shape for d in detections
    ):
        return None
    ids = np.array([-1 if o.instance_id is None else o.instance_id for o in objects])
    if not len(ids):
        return []
    truth = instance_mask.reshape(-1)
    slot = np.full(int(max(truth.max(), ids.max())) + 2, -1)
    slot[ids[ids >= 0]] = np.flatnonzero(ids >= 0)
    owner = slot[np.where(truth >= 0, truth, -1)]  # (pixels,) index of the object, -1 none
    areas = np.bincount(owner[owner >= 0], minlength=len(objects)).astype(float)
    ious = np.zeros((len(detections), len(objects)))
    for row, detection in enumerate(detections):
        assert detection.mask is not None
        mine = detection.mask.reshape(-1)
        inter = np.bincount(owner[mine & (owner >= 0)], minlength=len(objects)).astype(float)
        union = areas + mine.sum() - inter
        ious[row] = np.where(union > 0, inter / np.maximum(union, 1), 0.0)
    result = [0.0] * len(objects)
    if ious.size:
        for r, c in zip(*linear_sum_assignment(-ious), strict=True):
            if ious[r, c] >= min_mask_iou and ids[c] >= 0:
                result[c] = float(ious[r, c])
    return result


def _mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 0.0
