"""Detection files (`graspctl.detections/1`): one per capture, with the 2-D masks in a PNG beside it.

    <capture>.detections.json   {"schema", "capture", "detector", "timing_s", "detections": [...],
                                 "masks": "<capture>.masks.png" | null}
    <capture>.masks.png         16-bit, pixel value = index of the detection + 1 (0 = none)

This is also the format in which an external pose estimator hands cuboids to the planners.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from graspctl.core.detection import Detection
from graspctl.errors import InputError
from graspctl.io import image_codec
from graspctl.io.atomic import atomic_path, write_text_atomic
from graspctl.io.jsonfile import read_json_object
from graspctl.io.names import check_name, named_file

SCHEMA = "graspctl.detections/1"
SUFFIX = ".detections.json"


@dataclass
class DetectionSet:
    capture: str
    detector: str
    detections: list[Detection]
    timing_s: dict[str, float] = field(default_factory=dict)
    request: dict | None = None  # what produced the detections (`io.request`), recorded for --resume


def detections_path(folder: str | Path, capture: str) -> Path:
    return named_file(folder, capture, SUFFIX)


def write_detections(folder: str | Path, result: DetectionSet) -> Path:
    folder = Path(folder)
    masks_name = None
    masks = [d.mask for d in result.detections if d.mask is not None]
    if masks:
        label = np.zeros(masks[0].shape, np.uint16)
        for index, detection in enumerate(result.detections):
            if detection.mask is not None:
                label[detection.mask & (label == 0)] = index + 1
        masks_name = named_file(folder, result.capture, ".masks.png").name
        with atomic_path(folder / masks_name) as tmp:
            if not cv2.imwrite(str(tmp), label):
                raise OSError(f"cannot write {folder / masks_name}")
    data = {
        "schema": SCHEMA,
        "capture": result.capture,
        "detector": result.detector,
        "timing_s": result.timing_s,
        "detections": [d.to_dict() for d in result.detections],
        "request": result.request,
        "masks": masks_name,
    }
    path = detections_path(folder, result.capture)
    write_text_atomic(path, json.dumps(data, indent=1) + "\n")
    return path


def read_detections(path: str | Path) -> DetectionSet:
    path = Path(path)
    data = read_json_object(path, SCHEMA)
    label = None
    if data.get("masks"):
        masks = path.parent / check_name(str(data["masks"]), path, "the masks file name")
        label = image_codec.load_image(masks, what="mask image")
    try:
        detections = [
            Detection.from_dict(d, None if label is None else label == index + 1)
            for index, d in enumerate(data["detections"])
        ]
        request = data.get("request")
        return DetectionSet(
            str(data["capture"]),
            str(data["detector"]),
            detections,
            dict(data.get("timing_s", {})),
            request if isinstance(request, dict) else None,
        )
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(path, f"bad detection ({err})") from None
