"""Planning over a whole capture source: detections in (from files or ground truth), grasp files out,
one per capture; a capture that fails is reported and the rest go on."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from graspctl.core.capture import Capture
from graspctl.core.depth_grid import at_reading_centres, depth_grid, on_depth_grid
from graspctl.errors import CaptureFailure, InputError
from graspctl.grippers.spec import GripperSpec
from graspctl.io.atomic import output_folder
from graspctl.io.dataset import DatasetSource
from graspctl.io.detections_json import detections_path, read_detections
from graspctl.io.failures import write_failures
from graspctl.io.grasp_json import grasps_path, read_grasps, write_grasps
from graspctl.io.request import request_record
from graspctl.io.sources import open_captures
from graspctl.pipeline.batch import BatchResult, run_into_folder
from graspctl.pipeline.gt_detections import detections_from_labels
from graspctl.pipeline.planners import PER_VIEW_SET, planner_entry, planner_options

GROUND_TRUTH = "ground_truth"


@dataclass(frozen=True)
class PlanRequest:
    """What to plan with: `detections` is a folder of detection files, or GROUND_TRUTH for the labels."""

    planner: str
    gripper: GripperSpec
    detections: str | Path = GROUND_TRUTH
    params: dict = field(default_factory=dict)


class PlanTask:
    """Plans one capture and writes its grasp file; picklable, so each worker process builds its own
    planner on first use."""

    def __init__(self, request: PlanRequest, out: Path, mesh_root: Path | None, source: Path) -> None:
        self.request, self.out, self.mesh_root, self.source = request, out, mesh_root, source
        self.entry = planner_entry(request.planner)
        self.options = planner_options(request.planner, request.params)
        self._planner = None
        detections = request.detections
        self.record = request_record(
            stage="plan",
            planner=request.planner,
            gripper=asdict(request.gripper),
            options=asdict(self.options),
            detections=None
            if not self.entry.detections
            else detections
            if str(detections) == GROUND_TRUTH
            else Path(detections).resolve(),
            source=Path(source).resolve(),
        )

    def __getstate__(self) -> dict:
        return self.__dict__ | {"_planner": None}

    def planner(self) -> Any:
        """The planner, built on first use (in each worker process)."""
        if self._planner is None:
            gripper = self.request.gripper
            try:
                self._planner = self.entry.build(gripper, self.options, self.mesh_root)
            except ValueError as err:
                raise InputError(Path(gripper.source or gripper.name), str(err)) from None
        return self._planner

    def __call__(self, capture: Capture) -> Path:
        planner = self.planner()
        # on the depth sensor's own grid (`core.depth_grid`), as `segment` works: one pixel per reading
        image_shape = capture.depth.shape
        grid = depth_grid(capture.depth)
        if grid is not None:
            capture = on_depth_grid(capture, grid)
        if not self.entry.detections:
            detections, detector = None, "none"
        elif str(self.request.detections) == GROUND_TRUTH:
            if capture.labels is None:
                raise InputError(self.source, f"capture {capture.id} has no labels for --gt-detections")
            detections, detector = detections_from_labels(capture.labels, capture.instance_mask), GROUND_TRUTH
        else:
            found = read_detections(detections_path(self.request.detections, capture.id))
            detections, detector = found.detections, found.detector
            if grid is not None:  # a mask of another size is the planner's to report
                detections = [
                    replace(d, mask=at_reading_centres(d.mask, grid))
                    if d.mask is not None and d.mask.shape == image_shape
                    else d
                    for d in detections
                ]
        plan = planner.plan(capture, detections)
        plan.planner_params["detections"] = detector
        plan.request = self.record
        path = grasps_path(self.out, capture.id)
        write_grasps(path, plan)
        return path


def plan_source(
    source: str | Path,
    request: PlanRequest,
    out: str | Path,
    on_capture: Callable[[str], None] | None = None,
    jobs: int = 1,
    resume: bool = False,
    executor: Executor | None = None,
    on_object: Callable[[PlannedObject], object] | None = None,
) -> BatchResult:
    """Plan every capture of `source` and write `<capture>.grasps.json` files into `out` (and
    `failures.json` when some capture failed). The spheres planner plans per object instead, and hands
    each object it found a grasp for to `on_object`."""
    source, out = Path(source), Path(out)
    entry = planner_entry(request.planner)
    if entry.per == PER_VIEW_SET:
        return _plan_objects(source, request, out, on_capture, on_object)
    opened = open_captures(source)
    mesh_root = opened.path if isinstance(opened, DatasetSource) else None
    opened.close()
    if str(request.detections) != GROUND_TRUTH and entry.detections:
        folder = Path(request.detections)
        if not folder.is_dir():
            raise InputError(folder, "detections folder not found")
        mesh_root = folder
    task = PlanTask(request, out, mesh_root, source)
    task.planner()  # a gripper the planner cannot use, or a bad checkpoint, is reported before any capture
    output_folder(out)
    output_of = partial(grasps_path, out)
    return run_into_folder(
        source, task, out, output_of, read_grasps, task.record, on_capture, jobs, resume, executor
    )


@dataclass(frozen=True)
class PlannedObject:
    """A view set whose plan found a grasp, for a caller that draws it (`plan --png`)."""

    name: str
    points: np.ndarray  # (n, 3) float: the registered object cloud
    table_points: np.ndarray  # (m, 3) float: the table around it
    gripper_points: np.ndarray  # (k, 3) float: the gripper's surface at the chosen pose


def _plan_objects(
    source: Path,
    request: PlanRequest,
    out: Path,
    on_capture: Callable[[str], None] | None,
    on_object: Callable[[PlannedObject], object] | None,
) -> BatchResult:
    """A view-set planner (spheres) plans per object, a registered view set, not per capture."""
    from graspctl.pipeline.spheres.planner import object_clouds

    entry = planner_entry(request.planner)
    planner = entry.build(request.gripper, planner_options(request.planner, request.params), None)
    output_folder(out)
    result = BatchResult()
    for cloud in object_clouds(source):
        if isinstance(cloud, CaptureFailure):  # a set that does not read or register: named, the others go on
            result.failed.append((cloud.capture_id, str(cloud.error).splitlines()[0]))
            if on_capture:
                on_capture(cloud.capture_id)
            continue
        path = grasps_path(out, cloud.name)
        plan = planner.plan(cloud)
        write_grasps(path, plan)
        result.written.append(path)
        gripper_points = planner.gripper_points(plan) if on_object is not None else None
        if on_object is not None and gripper_points is not None:
            table = cloud.table_points if cloud.table_points is not None else np.zeros((0, 3))
            on_object(PlannedObject(cloud.name, cloud.points, table, gripper_points))
        if on_capture:
            on_capture(cloud.name)
    write_failures(out, result.failed)
    return result
