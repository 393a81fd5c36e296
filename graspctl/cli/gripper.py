"""`graspctl gripper list` and `graspctl gripper show`: the grippers graspctl knows and what they are."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from graspctl.grippers.registry import builtin_names, load_gripper
from graspctl.grippers.spec import GripperSpec

app = typer.Typer(help="Gripper specifications: list the built-ins, show one.", no_args_is_help=True)


@app.command("list")
def list_grippers() -> None:
    """The built-in grippers.

    Example: graspctl gripper list
    """
    table = Table("name", "kind", "max opening (m)", "cups", "magnet", "kinematics")
    for name in builtin_names():
        spec = load_gripper(name)
        table.add_row(
            name,
            spec.kind,
            f"{spec.max_opening_m:g}",
            str(len(spec.cup_diameters_m)),
            "yes" if spec.magnet else "no",
            Path(spec.urdf).name if spec.urdf else "-",
        )
    Console().print(table)


@app.command("show")
def show(
    name: Annotated[str, typer.Argument(help="A built-in name or the path of a gripper YAML.")],
    png: Annotated[
        Path | None, typer.Option("--png", help="Write a picture of the collision geometry.")
    ] = None,
    spheres: Annotated[
        bool,
        typer.Option(
            "--spheres",
            help="The spheres planner's model instead: cloud, special ellipsoids, support regions and "
            "workspace spheres (listed, and drawn with --png).",
        ),
    ] = False,
) -> None:
    """Parameters, joints with limits, fingertip positions at the neutral configuration.

    Examples: graspctl gripper show panda --png panda.png; graspctl gripper show allegro --spheres --png a.png
    """
    spec = load_gripper(name)
    console = Console()
    table = Table("parameter", "value", title=f"{spec.name} ({spec.source})", title_justify="left")
    for field in (
        "kind",
        "max_opening_m",
        "finger_width_m",
        "fingertip_size_m",
        "affordance_depth_m",
        "cup_diameters_m",
        "cup_force_n",
        "magnet",
        "payload_kg",
        "hand_outline_m",
        "urdf",
        "base_frame",
    ):
        table.add_row(field, str(getattr(spec, field)))
    if spec.cup_layout is not None:
        table.add_row("cup_layout", str(spec.cup_layout.tolist()))
    console.print(table)
    if spec.urdf:
        from graspctl.grippers.kinematics import GripperKinematics

        kinematics = GripperKinematics(spec)
        joints = Table("joint", "lower", "upper", title="joints", title_justify="left")
        for joint, low, high in zip(kinematics.joint_names, kinematics.lower, kinematics.upper, strict=True):
            joints.add_row(joint, f"{low:.3f}", f"{high:.3f}")
        console.print(joints)
        tips = Table(
            "fingertip",
            "x",
            "y",
            "z",
            title="fingertips at the neutral configuration (base frame)",
            title_justify="left",
        )
        for frame, pose in kinematics.forward(kinematics.neutral).items():
            tips.add_row(frame, *[f"{v:.4f}" for v in pose[:3, 3]])
        console.print(tips)
        console.print(f"opening at neutral: {kinematics.opening(kinematics.neutral):.4f} m")
    if spheres:
        _show_spheres_model(spec, png, console)
    elif png is not None:
        from graspctl.grippers.drawing import draw

        console.print(f"wrote {draw(spec, png)}")


def _show_spheres_model(spec: GripperSpec, png: Path | None, console: Console) -> None:
    from graspctl.errors import InputError
    from graspctl.pipeline.spheres.hand_model import hand_model_for

    if not spec.urdf:
        raise InputError(Path(spec.source or spec.name), "the spheres model needs a URDF gripper")
    model = hand_model_for(spec)
    table = Table("part", "count", "detail", title="spheres planner model", title_justify="left")
    table.add_row("gripper cloud", str(len(model.cloud)), "points at the pre-grasp configuration")
    table.add_row("special ellipsoids", str(len(model.ellipsoids)), "palm slabs and fingers")
    where = "the jaws' inner faces" if spec.kind == "parallel" else "the palm's face, in quarters"
    table.add_row("support regions", str(len(model.support)), where)
    for finger, radii in enumerate(model.sphere_radii):
        detail = f"radii {radii.min() * 1000:.0f}-{radii.max() * 1000:.0f} mm"
        table.add_row(f"finger {finger} workspace spheres", str(len(radii)), detail)
    console.print(table)
    if png is not None:
        from graspctl.reports.hand_pictures import draw_hand_model

        console.print(f"wrote {draw_hand_model(model, png)}")
