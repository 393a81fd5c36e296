"""`graspctl synth`: labelled synthetic RGB-D datasets."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from graspctl.cli.progress import progress_bar
from graspctl.synth.generate import FORMATS, SynthOptions, d435_color, write_dataset
from graspctl.synth.presets import PRESETS
from graspctl.synth.render import DepthNoise


def synth(
    preset: Annotated[str, typer.Option(help=f"Scene kind: {', '.join(PRESETS)}.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Dataset folder to write (replaced atomically).")],
    count: Annotated[int, typer.Option(help="Number of scenes.")] = 10,
    seed: Annotated[int, typer.Option(help="Seed; the same seed gives identical files.")] = 0,
    fmt: Annotated[
        str, typer.Option("--format", help=f"Capture container: {', '.join(FORMATS)}.")
    ] = "folder",
    objects: Annotated[str, typer.Option(help="'all' (YCB scans + parametric) or 'parametric'.")] = "all",
    noise: Annotated[bool, typer.Option(help="RealSense-like depth noise and dropouts.")] = True,
    per_scene: Annotated[
        int | None,
        typer.Option(help="Objects per scene (tabletop, dense, bin, msc-bin); default: the preset's."),
    ] = None,
    camera: Annotated[
        str,
        typer.Option(
            help="'preset' (the preset's distribution: tabletop, dense and bin half overhead, half"
            " oblique), 'overhead' (the preset's own overhead cameras) or 'oblique' (25-90 deg above"
            " the table, 0.4-1.2 m)."
        ),
    ] = "preset",
    sensor: Annotated[
        str,
        typer.Option(
            help="'basic' noise, or 'stereo' (also flying pixels, projector shadow, disparity steps)."
        ),
    ] = "basic",
    appearance: Annotated[
        str, typer.Option(help="'fixed' (each class's colour) or 'varied' (random colours, light, texture).")
    ] = "fixed",
    resolution: Annotated[
        str, typer.Option(help="Image size WxH of the simulated D435 colour camera (640x480, 1280x720).")
    ] = "640x480",
    depth_pitch: Annotated[
        float,
        typer.Option(
            help="Depth registered to the colour image: colour pixels each depth reading covers each way"
            " (1.5 for a D435's 848x480 depth aligned to 1280x720 colour; 1: the colour's own grid)."
        ),
    ] = 1.0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Make a labelled dataset of one preset.

    Example: graspctl synth --preset tabletop --count 50 --seed 1 --format mcap -o data/tabletop
    """
    try:
        if sensor not in ("basic", "stereo"):
            raise ValueError(f"unknown sensor {sensor!r}; choose basic or stereo")
        depth_noise = DepthNoise(enabled=noise, stereo=sensor == "stereo", depth_pitch_px=depth_pitch)
        options = SynthOptions(
            preset,
            count,
            seed,
            fmt,
            objects,
            intrinsics=d435_color(*_size(resolution)),
            noise=depth_noise,
            per_scene=per_scene,
            camera=camera,
            appearance=appearance,
        )
    except ValueError as err:
        raise typer.BadParameter(str(err)) from None
    with progress_bar(f"synth {preset}", count, quiet) as advance:
        folder = write_dataset(out, options, on_scene=advance)
    if not quiet:
        typer.echo(f"wrote {count} {preset} scenes to {folder}")


def _size(text: str) -> tuple[int, int]:
    """'WxH' as (width, height)."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"resolution must be WIDTHxHEIGHT, such as 1280x720, not {text!r}")
    return int(parts[0]), int(parts[1])
