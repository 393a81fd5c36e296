"""`graspctl register-views`: merge partial views of an object into one cloud, with object and table."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from graspctl.cli.outcome import ALLOW_FAILURES_HELP, finish_batch
from graspctl.errors import CaptureFailure
from graspctl.io.names import named_file
from graspctl.io.registration_json import write_registration
from graspctl.pipeline.registration import RegistrationFailed, RegistrationOptions, register
from graspctl.pipeline.registration_views import view_sets


def register_views(
    source: Annotated[
        Path, typer.Argument(help="A three-view folder (NAME_i.pcd + NAME_tf.txt) or RGB-D captures.")
    ],
    out: Annotated[Path, typer.Option("-o", "--out", help="Output folder; one subfolder per view set.")],
    name: Annotated[str | None, typer.Option(help="Only this set (a three-view NAME or sceneNNNN).")] = None,
    no_poses: Annotated[bool, typer.Option("--no-poses", help="Ignore given poses; align globally.")] = False,
    allow_poor: Annotated[
        bool, typer.Option(help="Keep a poor registration, with a warning in the report.")
    ] = False,
    png: Annotated[
        bool, typer.Option("--png", help="Also write merged.png: each view in its own colour.")
    ] = False,
    allow_failures: Annotated[bool, typer.Option(help=ALLOW_FAILURES_HELP)] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q")] = False,
) -> None:
    """Register three (or more) views, refine them, and extract the object above the table.

    Example: graspctl register-views ../shared/data/sorour-3view --name mug -o out/mug --png
    """
    options = RegistrationOptions()
    failed, written = [], 0
    for views in view_sets(source, use_poses=not no_poses, name=name, skip_failures=True):
        if isinstance(views, CaptureFailure):
            failed.append(f"{views.capture_id}: {views.error.problem}")
            typer.echo(f"graspctl: error: {views.error}", err=True)
            continue
        try:
            result = register(views, options, allow_poor=allow_poor)
        except RegistrationFailed as err:
            failed.append(f"{views.name}: {err}")
            typer.echo(
                f"graspctl: error: {source}: set {views.name}: {err} (--allow-poor keeps it)", err=True
            )
            continue
        folder = named_file(out, views.name, "", "view set")
        write_registration(folder, result, views.view_ids, str(source))
        written += 1
        if png:
            from graspctl.reports.cloud_pictures import draw_views

            draw_views(result, folder / "merged.png")
        for warning in result.warnings:
            typer.echo(f"graspctl: warning: {views.name}: {warning}", err=True)
        if not quiet:
            rmse = ", ".join(
                f"{e.initial_rmse_m * 1e3:.2f}->{e.inlier_rmse_m * 1e3:.2f}" for e in result.edges
            )
            typer.echo(
                f"{views.name}: {len(result.object_cloud)} object points, inlier RMSE mm {rmse} -> {folder}"
            )
    finish_batch(source, written, len(failed), allow_failures, "view sets")
