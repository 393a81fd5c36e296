"""Regression gating: a report compared with a baseline report row by row.

Rows match on kind, planner, gripper, scenario and detections. A row regresses when one of its rates
(`GATED_RATES`: the success rate, for a baseline evaluated with `--physics` its physical success rate,
a detector's instance recall, a pose estimator's share within 1 cm) fell by more than `max_drop`, its
median time grew beyond `max_slowdown` times the baseline's, or it is missing altogether. Times are
compared in units of the calibration workload each report timed on its
own machine (`calibration_s`), so that a machine busy with something else, slower at both, does not
look like a slower planner (a machine that looks faster is compared in seconds); a report without one
is compared in seconds. A median under `min_time_s`
counts as that long: a 40 ms plan of two captures varies by 2x from run to run on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from graspctl.core.option_checks import non_negative, positive
from graspctl.errors import InputError
from graspctl.io.jsonfile import read_json_object
from graspctl.reports.report import SCHEMA

KEY_FIELDS = ("kind", "planner", "gripper", "scenario", "detections")
# the rates a row may not lose: grasp success (geometric, physical), detection recall by 3-D IoU and by
# mask IoU (instance segmentation), and the share of poses within ADD-S 1 cm
GATED_RATES = ("success_rate", "physics_success_rate", "instance_recall", "pose_within_1cm_rate")


@dataclass(frozen=True)
class GateOptions:
    max_drop: float = 0.02
    max_slowdown: float = 1.5
    min_time_s: float = 0.1  # medians shorter than this are compared as this: below it a run's noise rules

    def __post_init__(self) -> None:
        non_negative("max_drop", self.max_drop)
        positive("max_slowdown", self.max_slowdown)
        non_negative("min_time_s", self.min_time_s)


def _key(row: dict) -> tuple:
    return tuple(row.get(k) for k in KEY_FIELDS)


def _name(row: dict) -> str:
    return " / ".join(str(row.get(k)) for k in KEY_FIELDS if row.get(k) is not None)


def regressions(report: dict, baseline: dict, options: GateOptions) -> list[str]:
    """One line per regressed row (empty when the report holds up against the baseline)."""
    current = {_key(r): r for r in report["rows"]}
    scale = speed_scale(report, baseline)
    found = []
    for old in baseline["rows"]:
        new = current.get(_key(old))
        if new is None:
            found.append(f"{_name(old)}: missing from the report")
            continue
        for rate in GATED_RATES:
            before, after = old.get(rate), new.get(rate)
            if _number(before) and not (_number(after) and after >= before - options.max_drop):
                shown = after if not _number(after) else round(after, 3)
                found.append(f"{_name(old)}: {rate.replace('_', ' ')} {before:.3f} -> {shown}")
        slow, fast = new.get("time_median_s"), old.get("time_median_s")
        if fast and slow is not None and slow > max(fast, options.min_time_s) * scale * options.max_slowdown:
            machine = f", the machine x{scale:.2f}" if scale != 1.0 else ""
            found.append(
                f"{_name(old)}: median time {fast:.3f} s -> {slow:.3f} s (x{slow / fast:.2f}{machine})"
            )
    return found


def speed_scale(report: dict, baseline: dict) -> float:
    """How much slower this report's machine ran the calibration workload than the baseline's: 1.0
    when either report lacks it, and never below 1.0. The workload is timed when the report is made,
    not when the plans were, so a calibration taken in a quiet moment after busy planning would make
    the machine look faster than it planned; it may excuse a slower machine, never convict a planner
    on a faster one."""
    now, then = report.get("calibration_s"), baseline.get("calibration_s")
    if not now or not then:
        return 1.0
    return max(1.0, float(now) / float(then))


def read_baseline(path: str | Path) -> dict:
    """A baseline report, refused with an `InputError` naming the first field a gate would trip on."""
    data = read_json_object(path, SCHEMA)
    rows = data.get("rows")
    if not isinstance(rows, list):
        raise InputError(path, "a report must hold a list of rows")
    for index, row in enumerate(rows):
        if not isinstance(row, dict):
            raise InputError(path, f"rows[{index}] is not an object")
        for key in KEY_FIELDS:
            if not isinstance(row.get(key), str | None):
                raise InputError(path, f"rows[{index}].{key} is not a string")
        for key in ("success_rate", "time_median_s", "physics_success_rate"):
            if not _number_or_none(row.get(key)):
                raise InputError(path, f"rows[{index}].{key} is {row.get(key)!r}, not a number")
    if not _number_or_none(data.get("calibration_s")) or (data.get("calibration_s") or 1) <= 0:
        raise InputError(path, f"calibration_s is {data.get('calibration_s')!r}, not a positive number")
    return data


def _number(value: object) -> bool:
    """A finite number (a rate of nothing, NaN, gates nothing)."""
    return _number_or_none(value) and value is not None


def _number_or_none(value: object) -> bool:
    return value is None or (
        isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    )
