"""`graspctl evaluate`: score results against ground truth and write the report."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.table import Table

from graspctl.cli.outcome import options_named

if TYPE_CHECKING:
    from graspctl.reports.report import Report


def evaluate_command(
    results: Annotated[Path, typer.Argument(help="Folder of result files (detections, grasps...).")],
    labels: Annotated[
        Path, typer.Option("--labels", help="Labelled dataset (from graspctl synth) or source.")
    ],
    out: Annotated[Path, typer.Option("-o", "--out", help="Report folder: report.json, report.md, CSV.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print report.json to stdout.")] = False,
    min_iou: Annotated[float, typer.Option(help="3-D IoU above which a detection finds an object.")] = 0.25,
    min_visible: Annotated[
        float, typer.Option(help="Objects less visible than this are not expected.")
    ] = 0.1,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Processes checking grasp files.")] = 1,
    baseline: Annotated[
        Path | None, typer.Option(help="A report.json to gate against: exit 1 when a row regressed.")
    ] = None,
    max_drop: Annotated[float, typer.Option(help="Largest tolerated fall in success rate.")] = 0.02,
    max_slowdown: Annotated[float, typer.Option(help="Largest tolerated growth of the median time.")] = 1.5,
    physics: Annotated[
        bool, typer.Option("--physics", help="Also execute each rank-0 grasp in simulation (MuJoCo).")
    ] = False,
    physics_trials: Annotated[
        int, typer.Option(min=1, help="Executions per grasp, all but the first at a slightly moved pose.")
    ] = 1,
    physics_all: Annotated[
        bool, typer.Option("--physics-all", help="With --physics, execute every grasp of a file.")
    ] = False,
) -> None:
    """Match results to labels by capture id and report accuracy and timing.

    Example: graspctl evaluate out/grasps --labels data/tabletop -o out/report --baseline base/report.json
    (add --physics to execute the grasps in MuJoCo as well: physics_captures.csv gives each one's end)
    """
    # the reports stack (pandas, matplotlib) is imported here, so that other commands start without it
    from graspctl.reports.detection_metrics import MatchOptions
    from graspctl.reports.evaluate import EvaluateOptions, evaluate
    from graspctl.reports.gate import GateOptions, read_baseline, regressions
    from graspctl.reports.physics_checks import PhysicsOptions
    from graspctl.reports.report import write_report

    previous = read_baseline(baseline) if baseline is not None else None
    with options_named("evaluate"):
        gate, match = GateOptions(max_drop, max_slowdown), MatchOptions(min_iou, min_visible)
        simulation = PhysicsOptions(physics_trials, physics_all) if physics else None
    report = evaluate(results, labels, EvaluateOptions(match, jobs=jobs, physics=simulation))
    folder = write_report(out, report)
    if as_json:
        typer.echo(json.dumps(report.to_dict(), indent=1))
    else:
        _print(report, folder)
    if previous is not None:
        found = regressions(report.to_dict(), previous, gate)
        for line in found:
            typer.echo(f"graspctl: regression: {line}", err=True)
        if found:
            raise typer.Exit(1)
        typer.echo(f"no regression against {baseline}", err=as_json)


def _print(report: Report, folder: Path) -> None:
    from graspctl.reports.html import row_title as _title

    console = Console()
    for kind in dict.fromkeys(r["kind"] for r in report.rows):
        rows = [r for r in report.rows if r["kind"] == kind]
        table = Table("metric", *[_title(r) for r in rows], title=kind)
        for key in [k for k in rows[0] if k not in ("kind", "planner", "gripper", "scenario")]:
            table.add_row(key, *[_cell(r.get(key)) for r in rows])
        console.print(table)
    for note in report.notes:
        console.print(f"note: {note}")
    console.print(f"report written to {folder} (open {folder / 'report.html'})")


def _cell(value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return "-" if value != value else f"{value:.4g}"
    return str(value)
