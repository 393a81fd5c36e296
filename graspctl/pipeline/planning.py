"""Planning over a whole capture source: detections in (from files or ground truth), grasp files out,
one per capture; a capture that fails is reported and the rest go on."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from types import UnionType
from typing import Union, get_args, get_origin, get_type_hints

from graspctl.core.capture import Capture
from graspctl.errors import CaptureFailure, InputError
from graspctl.grippers.spec import GripperSpec
from graspctl.io.atomic import output_folder
from graspctl.io.dataset import DatasetSource
from graspctl.io.detections_json import detections_path, read_detections
from graspctl.io.grasp_json import read_grasps, write_grasps
from graspctl.io.names import named_file
from graspctl.io.request import request_record
from graspctl.io.sources import open_captures
from graspctl.pipeline.batch import BatchResult, finished_when_valid, run_per_capture, write_failures
from graspctl.pipeline.gt_detections import detections_from_labels
from graspctl.pipeline.msc.footprint import FootprintOptions, FootprintPlanner
from graspctl.pipeline.msc.geometric import MscOptions, MscPlanner
from graspctl.pipeline.msc.net.options import NetOptions
from graspctl.pipeline.msc.single_cup import SingleCupOptions, SingleCupPlanner
from graspctl.pipeline.multimodal import MultimodalOptions, MultimodalPlanner
from graspctl.pipeline.spheres.search import SpheresOptions


def _net_planner(gripper: GripperSpec, options: NetOptions):
    """msc-net's planner, imported when it is used: loading PyTorch takes longer than most plans."""
    from graspctl.pipeline.msc.net.planner import NetPlanner

    return NetPlanner(gripper, options)


# planner name: (options type, planner type); spheres plans registered view sets, not captures
PLANNER_TYPES = {
    "multimodal": (MultimodalOptions, MultimodalPlanner),
    "spheres": (SpheresOptions, None),
    "msc": (MscOptions, MscPlanner),
    "msc-single": (SingleCupOptions, SingleCupPlanner),
    "msc-footprint": (FootprintOptions, FootprintPlanner),
    "msc-net": (NetOptions, _net_planner),
}
PLANNERS = tuple(PLANNER_TYPES)
DEPTH_ONLY = ("msc-single", "msc-footprint", "msc-net")  # planners that take no detections
GRASPS_SUFFIX = ".grasps.json"
GROUND_TRUTH = "ground_truth"


@dataclass(frozen=True)
class PlanRequest:
    """What to plan with: `detections` is a folder of detection files, or GROUND_TRUTH for the labels."""

    planner: str
    gripper: GripperSpec
    detections: str | Path = GROUND_TRUTH
    params: dict = field(default_factory=dict)


def grasps_path(folder: str | Path, capture: str) -> Path:
    return named_file(folder, capture, GRASPS_SUFFIX)


def _scalar(kind: type) -> Callable[[str], object] | None:
    """A parser of `--param` text into `kind`, raising ValueError("<what was expected>")."""

    def boolean(text: str) -> bool:
        if text.lower() not in ("true", "false", "1", "0"):
            raise ValueError("true or false")
        return text.lower() in ("true", "1")

    def number(convert: type, what: str) -> Callable[[str], object]:
        def parse(text: str) -> object:
            try:
                return convert(text)
            except ValueError:
                raise ValueError(what) from None

        return parse

    return {
        bool: boolean,
        int: number(int, "a whole number"),
        float: number(float, "a number"),
        str: str,
    }.get(kind)


def _parser(hint: object) -> Callable[[str], object] | None:
    """How `--param` text becomes a value of an options field of type `hint` (None: not settable so):
    scalars, `X | None` ("none" for None) and `tuple[X, ...]` (comma-separated)."""
    args = get_args(hint)
    if get_origin(hint) in (Union, UnionType) and type(None) in args:
        inner = _parser(next(a for a in args if a is not type(None)))
        if inner is None:
            return None
        return lambda text: None if text.lower() == "none" else inner(text)
    if get_origin(hint) is tuple and len(args) == 2 and args[1] is Ellipsis:
        item = _scalar(args[0])
        if item is None:
            return None
        return lambda text: tuple(item(v.strip()) for v in text.split(",") if v.strip())
    return _scalar(hint) if isinstance(hint, type) else None


def planner_options(planner: str, params: dict):
    """Planner options from `key=value` settings, naming an unknown key or a bad value."""
    if planner not in PLANNERS:
        raise InputError(Path(planner), f"unknown planner; choose one of {', '.join(PLANNERS)}")
    kind = PLANNER_TYPES[planner][0]
    types = get_type_hints(kind)
    settable = sorted(f.name for f in fields(kind) if _parser(types[f.name]) is not None)
    values = {}
    for key, text in params.items():
        parse = _parser(types[key]) if key in types else None
        if parse is None:
            raise InputError(Path(f"--param {key}"), f"not a {planner} option ({', '.join(settable)})")
        try:
            values[key] = parse(str(text))
        except ValueError as err:
            raise InputError(Path(f"--param {key}"), f"{text!r} is not {err}") from None
    try:
        return kind(**values)
    except ValueError as err:
        raise InputError(Path("--param"), str(err)) from None


class PlanTask:
    """Plans one capture and writes its grasp file; picklable, so each worker process builds its own
    planner on first use."""

    def __init__(self, request: PlanRequest, out: Path, mesh_root: Path | None, source: Path) -> None:
        self.request, self.out, self.mesh_root, self.source = request, out, mesh_root, source
        self.options = planner_options(request.planner, request.params)
        self._planner = None
        detections = request.detections
        self.record = request_record(
            stage="plan",
            planner=request.planner,
            gripper=asdict(request.gripper),
            options=asdict(self.options),
            detections=None
            if request.planner in DEPTH_ONLY
            else detections
            if str(detections) == GROUND_TRUTH
            else Path(detections).resolve(),
            source=Path(source).resolve(),
        )

    def __getstate__(self) -> dict:
        return self.__dict__ | {"_planner": None}

    def planner(self):
        """The planner, built on first use (in each worker process)."""
        if self._planner is None:
            kind = PLANNER_TYPES[self.request.planner][1]
            gripper = self.request.gripper
            try:
                if kind is MultimodalPlanner:
                    self._planner = kind(gripper, self.options, self.mesh_root)
                else:
                    self._planner = kind(gripper, self.options)
            except ValueError as err:
                raise InputError(Path(gripper.source or gripper.name), str(err)) from None
        return self._planner

    def __call__(self, capture: Capture) -> Path:
        planner = self.planner()
        if self.request.planner in DEPTH_ONLY:
            detections, detector = None, "none"
        elif str(self.request.detections) == GROUND_TRUTH:
            if capture.labels is None:
                raise InputError(self.source, f"capture {capture.id} has no labels for --gt-detections")
            detections, detector = detections_from_labels(capture.labels, capture.instance_mask), GROUND_TRUTH
        else:
            found = read_detections(detections_path(self.request.detections, capture.id))
            detections, detector = found.detections, found.detector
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
    png: bool = False,
) -> BatchResult:
    """Plan every capture of `source` and write `<capture>.grasps.json` files into `out` (and
    `failures.json` when some capture failed). The spheres planner plans per object instead, with
    `png` a picture of each chosen pose beside its grasp file."""
    source, out = Path(source), Path(out)
    if request.planner == "spheres":
        return _plan_objects(source, request, out, on_capture, png)
    opened = open_captures(source)
    mesh_root = opened.path if isinstance(opened, DatasetSource) else None
    opened.close()
    if str(request.detections) != GROUND_TRUTH and request.planner not in DEPTH_ONLY:
        folder = Path(request.detections)
        if not folder.is_dir():
            raise InputError(folder, "detections folder not found")
        mesh_root = folder
    task = PlanTask(request, out, mesh_root, source)
    task.planner()  # a gripper the planner cannot use, or a bad checkpoint, is reported before any capture
    output_folder(out)
    result = run_per_capture(
        source,
        task,
        on_capture=on_capture,
        jobs=jobs,
        finished=finished_when_valid(lambda c: grasps_path(out, c), read_grasps, task.record)
        if resume
        else None,
        executor=executor,
    )
    write_failures(out, result)
    return result


def _plan_objects(source: Path, request: PlanRequest, out: Path, on_capture, png: bool) -> BatchResult:
    """The spheres planner works per object (a registered view set), not per capture."""
    from graspctl.pipeline.spheres.planner import SpheresPlanner, object_clouds

    planner = SpheresPlanner(request.gripper, planner_options("spheres", request.params))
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
        if png and plan.best is not None:
            from graspctl.reports.hand_pictures import draw_hand_grasp

            title = f"{cloud.name} / {request.gripper.name}"
            draw_hand_grasp(
                cloud.points,
                cloud.table_points,
                planner.gripper_points(plan),
                named_file(out, cloud.name, ".png", "view set"),
                title,
            )
        if on_capture:
            on_capture(cloud.name)
    write_failures(out, result)
    return result
