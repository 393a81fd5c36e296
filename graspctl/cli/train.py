"""`graspctl train`: train a learned planner on a labelled dataset."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from graspctl.errors import InputError
from graspctl.grippers.registry import load_gripper

if TYPE_CHECKING:
    from graspctl.pipeline.msc.net.train import Progress as TrainProgress

MODELS = ("msc", "segment")


def train_command(
    model: Annotated[
        str,
        typer.Argument(
            help="What to train: msc (MultipleCupSuctionNet) or segment (the instance segmenter)."
        ),
    ],
    dataset: Annotated[
        list[Path], typer.Argument(help="Labelled datasets (graspctl synth --preset msc-bin, tabletop...).")
    ],
    out: Annotated[Path, typer.Option("-o", "--out", help="Checkpoint file to write (after every epoch).")],
    gripper: Annotated[str, typer.Option(help="Multi-cup gripper name or YAML file.")] = "msc4",
    mask_epochs: Annotated[int, typer.Option(min=0, help="Epochs of the surface-mask step.")] = 24,
    epochs: Annotated[int, typer.Option(min=0, help="Epochs of the instance segmenter (segment).")] = 16,
    grasp_epochs: Annotated[int, typer.Option(min=0, help="Epochs of the grasp-head step.")] = 30,
    batch_size: Annotated[int, typer.Option(min=1, help="Images per step of the mask step.")] = 8,
    learning_rate: Annotated[float, typer.Option(min=0.0, help="Peak learning rate (one-cycle).")] = 0.002,
    seed: Annotated[int, typer.Option(help="Seed for the split, the order and the initial weights.")] = 0,
    device: Annotated[str, typer.Option(help="cpu, cuda, or auto (a GPU when there is one).")] = "auto",
    resume: Annotated[bool, typer.Option("--resume", help="Continue from the checkpoint at --out.")] = False,
    start_from: Annotated[
        Path | None, typer.Option(help="Start from this checkpoint's weights (adapt a trained network).")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
) -> None:
    """Train MultipleCupSuctionNet on captures labelled by the geometric msc planner, or the instance
    segmenter on the objects of labelled scenes.

    Example: graspctl synth --preset msc-bin --count 900 --seed 1000 -o data/msc-train;
    graspctl train msc data/msc-train -o msc_net.pt; graspctl train segment data/dense -o segment_net.pt
    """
    from graspctl.pipeline.msc.net.train import (  # loads PyTorch: only when training
        TrainOptions,
        train_msc_net,
    )

    if model not in MODELS:
        raise InputError(Path(model), f"unknown model; choose one of {', '.join(MODELS)}")
    for folder in dataset:
        if not folder.exists():
            raise InputError(folder, "dataset not found")
    if model == "segment":
        settings = {"epochs": epochs, "batch_size": batch_size, "learning_rate": learning_rate, "seed": seed}
        _train_segmenter(dataset, out, settings | {"device": device}, resume, start_from, quiet)
        return
    options = TrainOptions(mask_epochs, grasp_epochs, batch_size, 64, learning_rate, 0.1, seed, device)
    with _progress(quiet) as progress:
        history = train_msc_net(
            dataset, out, load_gripper(gripper), options, resume, progress, start_from=start_from
        )
    if not quiet:
        typer.echo(f"wrote {out} ({len(history)} epochs)")


def _train_segmenter(
    dataset: list[Path],
    out: Path,
    settings: dict,
    resume: bool,
    start_from: Path | None,
    quiet: bool,
) -> None:
    from graspctl.pipeline.instances.train import SegmentTrainOptions, train_segmenter  # loads PyTorch

    options = SegmentTrainOptions(**settings)
    with _progress(quiet) as progress:
        history = train_segmenter(dataset, out, options, resume, progress, start_from=start_from)
    if not quiet:
        typer.echo(f"wrote {out} ({len(history)} epochs)")


@contextmanager
def _progress(quiet: bool) -> Iterator[TrainProgress]:
    """A progress bar for labelling and steps, and a line per epoch with its figures."""
    from graspctl.pipeline.msc.net.train import Progress as TrainProgress

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, disable=quiet) as bar:
        task = bar.add_task("label", total=None)

        def on_step(stage: str, step: int, steps: int) -> None:
            bar.update(task, description=stage, completed=step, total=steps)

        def on_epoch(record: dict) -> None:
            figures = ", ".join(f"{k} {v:.3f}" for k, v in record.items() if isinstance(v, float))
            bar.console.print(f"{record['stage']} epoch {record['epoch']}: {figures}")

        def on_label(capture: str) -> None:
            bar.advance(task)

        yield TrainProgress(on_step, on_epoch, on_label)
