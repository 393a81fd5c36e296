"""`graspctl plan`: grasps for every capture of a source, one grasp file per capture."""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Annotated

import typer

from graspctl.cli.outcome import ALLOW_FAILURES_HELP, finish_batch
from graspctl.cli.progress import progress_bar
from graspctl.errors import InputError
from graspctl.grippers.registry import load_gripper
from graspctl.io.grasp_json import read_grasps
from graspctl.pipeline.batch import cluster_executor, count_captures
from graspctl.pipeline.planners import PER_CAPTURE, planner_entry
from graspctl.pipeline.planning import GROUND_TRUTH, PlanRequest, plan_source
from graspctl.reports.hand_pictures import draw_planned_object


def plan_command(
    source: Annotated[Path, typer.Argument(help="Any capture source (folder, bag, MCAP, dataset).")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Folder for <capture>.grasps.json files.")],
    planner: Annotated[
        str,
        typer.Option(
            help="multimodal, msc (captures + detections); msc-net, msc-single, msc-footprint (RGB-D "
            "only); spheres (registered view sets)."
        ),
    ] = "multimodal",
    gripper: Annotated[str, typer.Option(help="Built-in gripper name or a gripper YAML file.")] = "hcg",
    detections: Annotated[
        Path | None, typer.Option(help="Folder of <capture>.detections.json (from segment or an estimator).")
    ] = None,
    gt_detections: Annotated[
        bool, typer.Option("--gt-detections", help="Use the labelled objects as detections.")
    ] = False,
    param: Annotated[
        list[str] | None,
        typer.Option(
            "--param", help="Planner option KEY=VALUE (repeatable), e.g. free_share=0.9, checkpoint=net.pt."
        ),
    ] = None,
    jobs: Annotated[
        int, typer.Option("--jobs", "-j", min=1, help="Processes planning captures in parallel.")
    ] = 1,
    resume: Annotated[
        bool, typer.Option("--resume", help="Keep captures whose grasp file already exists and is valid.")
    ] = False,
    cluster: Annotated[
        str | None, typer.Option(help="Dask scheduler address (tcp://host:8786): plan on its workers.")
    ] = None,
    png: Annotated[
        bool, typer.Option("--png", help="spheres: a picture of each object's chosen pose.")
    ] = False,
    require_grasp: Annotated[
        bool, typer.Option("--require-grasp", help="Exit 1 when any capture gets no feasible grasp.")
    ] = False,
    allow_failures: Annotated[bool, typer.Option(help=ALLOW_FAILURES_HELP)] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Plan grasps on each capture from its detections and write grasp JSON (graspctl.grasps/1).

    Examples: graspctl plan data/tabletop --planner multimodal --gripper hcg --gt-detections -o out/grasps;
    graspctl plan data/msc-bin --planner msc-net --gripper msc4 -o out/msc;
    graspctl plan ../shared/data/sorour-3view --planner spheres --gripper panda -o out/spheres
    """
    entry = planner_entry(planner)
    takes_detections = entry.detections
    if takes_detections and (detections is None) == (not gt_detections):
        raise InputError(source, "give exactly one of --detections DIR and --gt-detections")
    if not takes_detections and (detections is not None or gt_detections):
        raise InputError(source, f"the {planner} planner takes no detections")
    params = {}
    for item in param or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise InputError(Path(item), "a --param must look like KEY=VALUE")
        params[key.strip()] = value.strip()
    request = PlanRequest(
        planner,
        load_gripper(gripper),
        GROUND_TRUTH if gt_detections or detections is None else detections,
        params,
    )
    per_capture = entry.per == PER_CAPTURE
    total = count_captures(source) if per_capture else None
    on_object = partial(draw_planned_object, out, request.gripper.name) if png else None
    with progress_bar("plan", total, quiet, unit="captures" if per_capture else "objects") as advance:
        executor = cluster_executor(cluster) if cluster else None
        result = plan_source(
            source, request, out, advance, jobs, resume, executor=executor, on_object=on_object
        )
    for capture, reason in result.failed:
        typer.echo(f"graspctl: capture {capture} of {source} failed: {reason}", err=True)
    empty = [p for p in result.written if read_grasps(p).status != "ok"]
    if not quiet:
        kept = f", kept {len(result.kept)} finished" if result.kept else ""
        typer.echo(
            f"wrote {len(result.written)} grasp files to {out} ({len(empty)} without a feasible grasp{kept})"
        )
    finish_batch(
        source, len(result.written) + len(result.kept), len(result.failed), allow_failures, entry.unit
    )
    if require_grasp and empty:
        raise typer.Exit(1)
