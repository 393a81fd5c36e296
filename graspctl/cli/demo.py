"""`graspctl demo`: the whole pipeline on the bundled demo datasets."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def demo_command(
    out: Annotated[
        Path, typer.Option("-o", "--out", help="Folder for detections, grasps and reports.")
    ] = Path("out/demo"),
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Only the final summary.")] = False,
) -> None:
    """Segment, plan and evaluate the bundled demo scenes; print where the grasps and reports are.

    Example: graspctl demo -o out/demo
    """
    from graspctl.reports.demo import run_demo  # the whole stack, imported only for this command

    result = run_demo(out, on_step=None if quiet else lambda step: typer.echo(step))
    typer.echo("")
    for scene, summary in result.summaries.items():
        for row in (r for r in summary.rows if r["kind"] == "grasps"):
            typer.echo(
                f"{scene:12s} {row['planner']:10s} {row['gripper']:8s} {row['detections'] or '-':13s} "
                f"success {row['success_rate']:.0%}  "
                f"median {row['time_median_s']:.3f} s"
            )
    typer.echo("")
    for scene, folders in result.grasps.items():
        typer.echo(f"grasp JSON ({scene}): {', '.join(str(f) for f in folders)}")
    for scene, folder in result.reports.items():
        typer.echo(f"HTML report ({scene}): {folder / 'report.html'}")
