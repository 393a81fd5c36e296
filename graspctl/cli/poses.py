"""`graspctl estimate-poses`: class and 6-D pose of every detection from a folder of known models."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from graspctl.cli.outcome import ALLOW_FAILURES_HELP, finish_batch, options_named
from graspctl.cli.progress import progress_bar
from graspctl.pipeline.batch import cluster_executor, count_captures
from graspctl.pipeline.pose_batch import estimate_source
from graspctl.pipeline.pose_estimation import PoseOptions


def estimate_poses_command(
    source: Annotated[Path, typer.Argument(help="The capture source the detections were made on.")],
    models: Annotated[
        list[Path],
        typer.Option(
            "--models",
            help="Folder of mesh files (PLY, OBJ, STL, OFF; named by file) or of YCB object folders; "
            "may be given more than once.",
        ),
    ],
    detections: Annotated[
        Path, typer.Option("--detections", help="Folder of <capture>.detections.json files (segment's).")
    ],
    out: Annotated[
        Path, typer.Option("-o", "--out", help="Folder for the detections with poses, and their models.")
    ],
    min_score: Annotated[
        float, typer.Option(help="Verification score below which a detection gets no model (0-1).")
    ] = PoseOptions.min_score,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Processes working in parallel.")] = 1,
    resume: Annotated[
        bool, typer.Option("--resume", help="Keep captures whose output file already exists and is valid.")
    ] = False,
    cluster: Annotated[
        str | None, typer.Option(help="Dask scheduler address (tcp://host:8786): work on its workers.")
    ] = None,
    allow_failures: Annotated[bool, typer.Option(help=ALLOW_FAILURES_HELP)] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Give each detection the known model that explains its depth best, with its pose and score; the
    planners then take their CAD path on it.

    Example: graspctl estimate-poses data/bin --models meshes/ --detections out/det -o out/poses
    """
    with options_named("estimate-poses"):
        options = PoseOptions(min_score=min_score)
    with progress_bar("estimate-poses", count_captures(source), quiet) as advance:
        executor = cluster_executor(cluster) if cluster else None
        result = estimate_source(
            source, detections, models, out, options, advance, jobs=jobs, resume=resume, executor=executor
        )
    for capture, reason in result.failed:
        typer.echo(f"graspctl: capture {capture} of {source} failed: {reason}", err=True)
    if not quiet:
        kept = f", kept {len(result.kept)} finished" if result.kept else ""
        typer.echo(f"wrote {len(result.written)} detection files with poses to {out}{kept}")
    finish_batch(source, len(result.written) + len(result.kept), len(result.failed), allow_failures)
