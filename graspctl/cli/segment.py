"""`graspctl segment`: object cuboids, masks and materials for every capture of a source."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from graspctl.cli.outcome import ALLOW_FAILURES_HELP, finish_batch, options_named
from graspctl.cli.progress import progress_bar
from graspctl.errors import InputError
from graspctl.pipeline.batch import cluster_executor, count_captures
from graspctl.pipeline.instances.options import NetSegmentOptions
from graspctl.pipeline.segment_batch import segment_source
from graspctl.pipeline.segmentation import SegmentOptions

METHODS = ("geometric", "net")


def segment_command(
    source: Annotated[Path, typer.Argument(help="Any capture source (folder, bag, MCAP, dataset).")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder for <capture>.detections.json files.")],
    min_height: Annotated[
        float, typer.Option(help="Height above the table that counts as object (m).")
    ] = 0.0022,
    method: Annotated[
        str,
        typer.Option(
            help="geometric (the multimodal paper's module) or net (the learned instance segmenter)."
        ),
    ] = "geometric",
    net_input: Annotated[
        str, typer.Option("--input", help="What the net sees: depth alone (colour ignored), or rgbd.")
    ] = "depth",
    checkpoint: Annotated[
        Path | None, typer.Option(help="Segmenter checkpoint for --method net (default: the shipped one).")
    ] = None,
    workspace: Annotated[
        str | None,
        typer.Option(
            help="x0,y0,z0,x1,y1,z1 (m): keep to the objects with at least half their measured points "
            "inside this box, in the world frame when the capture has one, else the table frame (origin "
            "on the table below the camera, x to the image's right, y away from the camera, z up)."
        ),
    ] = None,
    jobs: Annotated[
        int, typer.Option("--jobs", "-j", min=1, help="Processes segmenting captures in parallel.")
    ] = 1,
    resume: Annotated[
        bool, typer.Option("--resume", help="Keep captures whose detection file already exists and is valid.")
    ] = False,
    cluster: Annotated[
        str | None, typer.Option(help="Dask scheduler address (tcp://host:8786): segment on its workers.")
    ] = None,
    allow_failures: Annotated[bool, typer.Option(help=ALLOW_FAILURES_HELP)] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Find the objects of tabletop and bin scenes: table plane, instances, cuboids, flat tops, metal.

    Example: graspctl segment data/tabletop -o out/detections;
    graspctl segment data/dense --method net -o out/detections
    """
    if method not in METHODS:
        raise InputError(Path(method), f"unknown segmentation method; choose one of {', '.join(METHODS)}")
    with options_named("segment"):
        options = SegmentOptions(min_height_m=min_height, workspace=_box(workspace))
        net = None
        if method == "net":
            net = NetSegmentOptions(
                checkpoint=None if checkpoint is None else str(checkpoint), input=net_input
            )
    with progress_bar("segment", count_captures(source), quiet) as advance:
        executor = cluster_executor(cluster) if cluster else None
        result = segment_source(
            source, out, options, on_capture=advance, jobs=jobs, resume=resume, executor=executor, net=net
        )
    for capture, reason in result.failed:
        typer.echo(f"graspctl: capture {capture} of {source} failed: {reason}", err=True)
    if not quiet:
        kept = f", kept {len(result.kept)} finished" if result.kept else ""
        typer.echo(f"wrote {len(result.written)} detection files to {out}{kept}")
    finish_batch(source, len(result.written) + len(result.kept), len(result.failed), allow_failures)


def _box(text: str | None) -> tuple[float, float, float, float, float, float] | None:
    """`--workspace`'s six comma-separated numbers; a `ValueError` naming the option otherwise."""
    if text is None:
        return None
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise ValueError(f"workspace must be six numbers x0,y0,z0,x1,y1,z1, not {text!r}") from None
    if len(values) != 6:
        raise ValueError(f"workspace must be six numbers x0,y0,z0,x1,y1,z1, not {text!r}")
    x0, y0, z0, x1, y1, z1 = values
    return x0, y0, z0, x1, y1, z1
