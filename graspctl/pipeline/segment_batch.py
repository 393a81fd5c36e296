"""Segmentation over a whole capture source: one detection file per capture, failures reported."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

from graspctl.core.capture import Capture
from graspctl.io.atomic import output_folder
from graspctl.io.detections_json import DetectionSet, detections_path, read_detections, write_detections
from graspctl.io.request import request_record
from graspctl.pipeline.batch import BatchResult, run_into_folder
from graspctl.pipeline.segmentation import SegmentOptions, segment

DETECTOR_NAME = "segment"


@dataclass(frozen=True)
class SegmentTask:
    options: SegmentOptions
    out: Path
    request: dict

    def __call__(self, capture: Capture) -> Path:
        result = segment(capture, self.options)
        return write_detections(
            self.out,
            DetectionSet(capture.id, DETECTOR_NAME, result.detections, result.timing_s, self.request),
        )


def segment_source(
    source: str | Path,
    out: str | Path,
    options: SegmentOptions,
    on_capture: Callable[[str], None] | None = None,
    jobs: int = 1,
    resume: bool = False,
    executor: Executor | None = None,
) -> BatchResult:
    out = Path(out)
    output_folder(out)
    request = request_record(stage="segment", options=asdict(options), source=Path(source).resolve())
    task = SegmentTask(options, out, request)
    output_of = partial(detections_path, out)
    return run_into_folder(
        source, task, out, output_of, read_detections, request, on_capture, jobs, resume, executor
    )
