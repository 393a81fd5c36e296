"""Segmentation over a whole capture source: one detection file per capture, failures reported."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from graspctl.core.capture import Capture
from graspctl.io.atomic import output_folder
from graspctl.io.detections_json import DetectionSet, detections_path, read_detections, write_detections
from graspctl.io.request import request_record
from graspctl.pipeline.batch import BatchResult, run_into_folder
from graspctl.pipeline.instances.options import NetSegmentOptions
from graspctl.pipeline.segmentation import SegmentOptions, segment

if TYPE_CHECKING:
    from graspctl.pipeline.instances.segmenter import NetSegmenter

DETECTOR_NAME = "segment"
NET_DETECTOR_NAME = "segment-net"


@dataclass
class SegmentTask:
    """Segments one capture into its detection file: the geometric module, or with `net` options the
    learned segmenter (loaded once per process, on its first capture)."""

    options: SegmentOptions
    out: Path
    request: dict
    net: NetSegmentOptions | None = None
    _segmenter: NetSegmenter | None = field(default=None, init=False, repr=False, compare=False)

    def __call__(self, capture: Capture) -> Path:
        if self.net is None:
            result, detector = segment(capture, self.options), DETECTOR_NAME
        else:
            result, detector = self.segmenter().segment(capture, self.options), NET_DETECTOR_NAME
        return write_detections(
            self.out, DetectionSet(capture.id, detector, result.detections, result.timing_s, self.request)
        )

    def segmenter(self) -> NetSegmenter:
        if self._segmenter is None:
            from graspctl.pipeline.instances.segmenter import NetSegmenter  # loads PyTorch: only when asked

            self._segmenter = NetSegmenter(self.net)
        return self._segmenter

    def __getstate__(self) -> dict:
        """Sent to worker processes without the loaded network (each loads its own)."""
        return self.__dict__ | {"_segmenter": None}


def segment_source(
    source: str | Path,
    out: str | Path,
    options: SegmentOptions,
    on_capture: Callable[[str], None] | None = None,
    jobs: int = 1,
    resume: bool = False,
    executor: Executor | None = None,
    net: NetSegmentOptions | None = None,
) -> BatchResult:
    """Segment every capture of `source` into `out`, geometrically or, with `net`, by the learned
    segmenter (whose masks feed the same cuboid fitting)."""
    out = Path(out)
    recorded = asdict(options) | ({"method": "net", "net": net.to_dict()} if net else {"method": "geometric"})
    request = request_record(stage="segment", options=recorded, source=Path(source).resolve())
    task = SegmentTask(options, out, request, net)
    if net is not None:
        from graspctl.pipeline.instances.segmenter import read_segmenter_checkpoint

        # a bad checkpoint is an input error before any capture, not one per capture; the network itself
        # is built in the process that runs it (a forked worker cannot run one its parent has run)
        read_segmenter_checkpoint(net)
    output_folder(out)
    output_of = partial(detections_path, out)
    return run_into_folder(
        source, task, out, output_of, read_detections, request, on_capture, jobs, resume, executor
    )
