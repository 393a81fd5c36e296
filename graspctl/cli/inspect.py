"""`graspctl inspect`: what a capture source or point-cloud file holds."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from graspctl.io.bag_source import BagOptions
from graspctl.io.sources import SourceSummary, describe


def inspect(
    path: Annotated[
        Path,
        typer.Argument(help="Capture folder, .bag, ROS 2 bag folder, .mcap, dataset folder, .pcd or .ply."),
    ],
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON for scripts.")] = False,
    color_topic: Annotated[str | None, typer.Option(help="Colour image topic (bags).")] = None,
    depth_topic: Annotated[str | None, typer.Option(help="Depth image topic (bags).")] = None,
    info_topic: Annotated[str | None, typer.Option(help="CameraInfo topic (bags).")] = None,
    tolerance: Annotated[float, typer.Option(help="Colour/depth pairing tolerance in seconds.")] = 0.02,
) -> None:
    """Summarise an input: format, topics and counts, paired captures, resolution, intrinsics, depth range.

    Example: graspctl inspect recording.bag --json
    """
    options = BagOptions(color_topic, depth_topic, info_topic, tolerance)
    summary = describe(path, options)
    if as_json:
        typer.echo(json.dumps(summary.to_dict(), indent=1))
    else:
        _print(summary)


def _print(summary: SourceSummary) -> None:
    console = Console()
    console.print(f"[bold]{summary.path}[/bold]", soft_wrap=True)
    table = Table(show_header=False)
    table.add_row("format", summary.format)
    if summary.captures is not None:
        table.add_row("captures", str(summary.captures))
    if summary.unpaired is not None:
        table.add_row(
            "unpaired frames", f"colour {summary.unpaired['color']}, depth {summary.unpaired['depth']}"
        )
    if summary.resolution:
        table.add_row("resolution", f"{summary.resolution[0]}x{summary.resolution[1]}")
    if summary.intrinsics:
        K = summary.intrinsics["K"]
        table.add_row("intrinsics", f"fx {K[0][0]:.3f}  fy {K[1][1]:.3f}  cx {K[0][2]:.3f}  cy {K[1][2]:.3f}")
    if summary.depth_range_m:
        table.add_row("depth range", f"{summary.depth_range_m[0]:.3f} - {summary.depth_range_m[1]:.3f} m")
    if summary.depth_pitch:
        table.add_row("depth grid", _depth_grid(summary.depth_pitch))
    if summary.captures:
        table.add_row("world pose", "yes" if summary.world_pose else "no")
        table.add_row("labels", f"yes ({summary.labelled_objects} objects)" if summary.labels else "no")
    for note in summary.notes:
        table.add_row("note", note)
    console.print(table)
    if summary.topics:
        topics = Table("topic", "type", "messages", title="topics", title_justify="left")
        for topic in summary.topics:
            topics.add_row(topic["name"], topic["type"], str(topic["count"]))
        console.print(topics)
    if summary.point_clouds:
        keys = list(dict.fromkeys(k for c in summary.point_clouds for k in c))
        clouds = Table(*keys, title="point clouds", title_justify="left")
        console.width = max(console.width, 120)
        for cloud in summary.point_clouds:
            clouds.add_row(*[_cell(cloud.get(k)) for k in keys])
        console.print(clouds)


def _depth_grid(pitch: list[float]) -> str:
    if pitch == [1.0, 1.0]:
        return "one reading per pixel"
    return (
        f"each reading repeated over {pitch[0]:.2f} x {pitch[1]:.2f} pixels (registered to a finer image;"
        " segment and plan work on one pixel per reading)"
    )


def _cell(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.3f}"
    if isinstance(value, list):
        return " ".join(_cell(v) for v in value)
    return "" if value is None else str(value)
