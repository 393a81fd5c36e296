"""`graspctl segment`: object cuboids, masks and materials for every capture of a source."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from graspctl.cli.progress import progress_bar
from graspctl.io.detections_json import DetectionSet, write_detections
from graspctl.pipeline.batch import count_captures, run_per_capture
from graspctl.pipeline.segmentation import SegmentOptions, segment


def segment_command(
    source: Annotated[Path, typer.Argument(help="Any capture source (folder, bag, MCAP, dataset).")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder for <capture>.detections.json files.")],
    min_height: Annotated[
        float, typer.Option(help="Height above the table that counts as object (m).")
    ] = 0.0022,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Find the objects of tabletop and bin scenes: table plane, instances, cuboids, flat tops, metal.

    Example: graspctl segment data/tabletop -o out/detections
    """
    options = SegmentOptions(min_height_m=min_height)
    out.mkdir(parents=True, exist_ok=True)

    def process(capture):
        result = segment(capture, options)
        return write_detections(out, DetectionSet(capture.id, "segment", result.detections, result.timing_s))

    total = count_captures(source)
    with progress_bar("segment", total, quiet) as advance:
        result = run_per_capture(source, process, on_capture=advance)
    for capture, reason in result.failed:
        typer.echo(f"graspctl: capture {capture} of {source} failed: {reason}", err=True)
    if not quiet:
        typer.echo(f"wrote {len(result.written)} detection files to {out}")
