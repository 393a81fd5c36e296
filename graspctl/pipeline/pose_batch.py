"""Pose estimation over a whole capture source: the detections of each capture in (from `segment` or
any detector), the same detections with class, model, pose and pose score out, one file per capture;
the models used are copied into the output folder, so that the planners find them there."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import asdict
from functools import partial
from pathlib import Path

from graspctl.core.capture import Capture
from graspctl.errors import InputError
from graspctl.io.atomic import output_folder
from graspctl.io.detections_json import DetectionSet, detections_path, read_detections, write_detections
from graspctl.io.mesh_files import write_mesh_ply
from graspctl.io.request import request_record
from graspctl.pipeline.batch import BatchResult, run_into_folder
from graspctl.pipeline.pose_estimation import ModelLibrary, PoseOptions, estimate_poses
from graspctl.pipeline.workers import usable_cores
from graspctl.synth.catalog import mesh_file_name

DETECTOR_NAME = "estimate-poses"
MODELS_FOLDER = "models"  # inside the output folder: the models the detections name


class PoseTask:
    """Estimates one capture's poses and writes its detection file; picklable, and each worker process
    prepares the model library once."""

    def __init__(
        self, detections: Path, out: Path, library: ModelLibrary, request: dict, threads: int = 1
    ) -> None:
        self.detections, self.out, self.library, self.request = detections, out, library, request
        self.threads = threads
        self.mesh_names = {name: f"{MODELS_FOLDER}/{mesh_file_name(name)}" for name in library.models}

    def __call__(self, capture: Capture) -> Path:
        found = read_detections(detections_path(self.detections, capture.id))
        result = estimate_poses(
            capture, found.detections, self.library, mesh_names=self.mesh_names, threads=self.threads
        )
        timing = {"segment": found.timing_s.get("total", 0.0), "poses": result.timing_s["total"]}
        return write_detections(
            self.out, DetectionSet(capture.id, DETECTOR_NAME, result.detections, timing, self.request)
        )


def detection_threads(jobs: int) -> int:
    """Threads per capture: the cores this process may run on, shared by `jobs` worker processes."""
    return max(1, usable_cores() // max(jobs, 1))


def estimate_source(
    source: str | Path,
    detections: str | Path,
    models: list[Path],
    out: str | Path,
    options: PoseOptions,
    on_capture: Callable[[str], None] | None = None,
    jobs: int = 1,
    resume: bool = False,
    executor: Executor | None = None,
) -> BatchResult:
    """Estimate the poses of every capture's detections (`<capture>.detections.json` in `detections`)
    against the meshes in `models`, and write the results and the models into `out`."""
    detections, out = Path(detections), Path(out)
    if not detections.is_dir():
        raise InputError(detections, "detections folder not found")
    library = ModelLibrary(models, options)
    output_folder(out / MODELS_FOLDER)
    request = request_record(
        stage="estimate-poses",
        options=asdict(options),
        source=Path(source).resolve(),
        detections=detections.resolve(),
        models=sorted(str(Path(m).resolve()) for m in models),
    )
    task = PoseTask(detections, out, library, request, detection_threads(jobs))
    for name, model in library.models.items():
        write_mesh_ply(out / task.mesh_names[name], model.vertices, model.triangles)
    output_of = partial(detections_path, out)
    return run_into_folder(
        source, task, out, output_of, read_detections, request, on_capture, jobs, resume, executor
    )
