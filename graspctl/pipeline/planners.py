"""The planners graspctl offers, one registry entry each: its name, options type, how it is built,
whether it plans per capture or per registered view set, and whether it takes detections. The CLI and
the batch code ask the registry instead of testing names, so a new planner is one new entry.

`planner_options` turns `--param KEY=VALUE` settings into a planner's options dataclass, parsing each
value by the field's own type (bool, int, float, str, `X | None`, `tuple[X, ...]`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from types import UnionType
from typing import Any, Union, get_args, get_origin, get_type_hints

from graspctl.errors import InputError
from graspctl.grippers.spec import GripperSpec
from graspctl.pipeline.msc.footprint import FootprintOptions, FootprintPlanner
from graspctl.pipeline.msc.geometric import MscOptions, MscPlanner
from graspctl.pipeline.msc.net.options import NetOptions
from graspctl.pipeline.msc.single_cup import SingleCupOptions, SingleCupPlanner
from graspctl.pipeline.multimodal import MultimodalOptions, MultimodalPlanner
from graspctl.pipeline.spheres.search import SpheresOptions

PER_CAPTURE = "capture"
PER_VIEW_SET = "view set"


@dataclass(frozen=True)
class PlannerEntry:
    """One planner: `build(gripper, options, mesh_root)` makes it (`mesh_root`: where detection or
    label files name their meshes, for planners that refine on models); `per` is PER_CAPTURE (RGB-D
    captures) or PER_VIEW_SET (registered three-view clouds); `detections`: whether it plans from
    detections (files or ground truth) rather than from the depth image alone."""

    name: str
    options: type
    build: Callable[[GripperSpec, Any, Path | None], Any]
    per: str
    detections: bool

    @property
    def unit(self) -> str:
        """What the planner's batch counts: "captures" or "view sets"."""
        return f"{self.per}s" if self.per == PER_VIEW_SET else "captures"


def _spheres(gripper: GripperSpec, options: SpheresOptions, _mesh_root: Path | None) -> Any:
    from graspctl.pipeline.spheres.planner import SpheresPlanner

    return SpheresPlanner(gripper, options)


# builders are module functions, not lambdas: `--jobs` sends them to worker processes
def _msc(gripper: GripperSpec, options: MscOptions, _mesh_root: Path | None) -> Any:
    return MscPlanner(gripper, options)


def _single_cup(gripper: GripperSpec, options: SingleCupOptions, _mesh_root: Path | None) -> Any:
    return SingleCupPlanner(gripper, options)


def _footprint(gripper: GripperSpec, options: FootprintOptions, _mesh_root: Path | None) -> Any:
    return FootprintPlanner(gripper, options)


def _msc_net(gripper: GripperSpec, options: NetOptions, _mesh_root: Path | None) -> Any:
    """Imported when used: loading PyTorch takes longer than most plans."""
    from graspctl.pipeline.msc.net.planner import NetPlanner

    return NetPlanner(gripper, options)


PLANNERS: dict[str, PlannerEntry] = {
    entry.name: entry
    for entry in (
        PlannerEntry("multimodal", MultimodalOptions, MultimodalPlanner, PER_CAPTURE, detections=True),
        PlannerEntry("spheres", SpheresOptions, _spheres, PER_VIEW_SET, detections=False),
        PlannerEntry("msc", MscOptions, _msc, PER_CAPTURE, detections=True),
        PlannerEntry("msc-single", SingleCupOptions, _single_cup, PER_CAPTURE, detections=False),
        PlannerEntry("msc-footprint", FootprintOptions, _footprint, PER_CAPTURE, detections=False),
        PlannerEntry("msc-net", NetOptions, _msc_net, PER_CAPTURE, detections=False),
    )
}


def planner_entry(name: str) -> PlannerEntry:
    """The registry entry of `name`, or an InputError listing the planners there are."""
    if name not in PLANNERS:
        raise InputError(Path(name), f"unknown planner; choose one of {', '.join(PLANNERS)}")
    return PLANNERS[name]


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

    parsers: dict[type, Callable[[str], object]] = {
        bool: boolean,
        int: number(int, "a whole number"),
        float: number(float, "a number"),
        str: str,
    }
    return parsers.get(kind)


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


def planner_options(planner: str, params: dict[str, str]) -> Any:
    """The options of `planner` from `key=value` settings, naming an unknown key, or a value that is not
    of the field's type or out of its range, in one line. A field that is itself options (the
    multimodal planner's `grasp_weights`) is set field by field: `grasp_weights.smaller_side=0`."""
    kind = planner_entry(planner).options
    parsers = _settable(kind)
    values: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, text in params.items():
        parse = parsers.get(key)
        if parse is None:
            raise InputError(Path(f"--param {key}"), f"not a {planner} option ({', '.join(sorted(parsers))})")
        try:
            value = parse(str(text))
        except ValueError as err:
            raise InputError(Path(f"--param {key}"), f"{text!r} is not {err}") from None
        head, _, field_name = key.partition(".")
        if field_name:
            nested.setdefault(head, {})[field_name] = value
        else:
            values[key] = value
    types = get_type_hints(kind)
    try:
        for head, settings in nested.items():
            values[head] = types[head](**settings)
        return kind(**values)
    except ValueError as err:
        raise InputError(Path("--param"), str(err)) from None


def _settable(kind: type) -> dict[str, Callable[[str], object]]:
    """The `--param` keys of an options dataclass and how each value is read: its scalar, optional and
    tuple fields by name, and the fields of a dataclass-typed field as `field.name`."""
    types = get_type_hints(kind)
    parsers: dict[str, Callable[[str], object]] = {}
    for f in fields(kind):
        hint = types[f.name]
        parse = _parser(hint)
        if parse is not None:
            parsers[f.name] = parse
        elif isinstance(hint, type) and is_dataclass(hint):
            inner = get_type_hints(hint)
            for g in fields(hint):
                inner_parse = _parser(inner[g.name])
                if inner_parse is not None:
                    parsers[f"{f.name}.{g.name}"] = inner_parse
    return parsers
