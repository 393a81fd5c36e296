"""Training MultipleCupSuctionNet on a labelled `msc-bin` dataset, in the paper's two steps: the
surface-mask detector first (backbone, neck and mask head), then the grasp head on the frozen network's
surface feature maps. Labels come from the geometric planner; seeds are fixed; a checkpoint is written
after every epoch and `resume` continues from it."""

from __future__ import annotations

import random
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np
import torch

from graspctl.core.capture import Capture
from graspctl.errors import InputError
from graspctl.grippers.spec import GripperSpec
from graspctl.io.atomic import atomic_path
from graspctl.io.source_base import every_capture
from graspctl.io.sources import open_captures
from graspctl.pipeline.msc.cups import CupLayout
from graspctl.pipeline.msc.geometric import MscOptions, MscPlanner
from graspctl.pipeline.msc.homography import feature_scale
from graspctl.pipeline.msc.net.checkpoint import read_checkpoint, resolve_device, save_checkpoint
from graspctl.pipeline.msc.net.model import MultipleCupSuctionNet, NetConfig, surface_grids, warp_features
from graspctl.pipeline.msc.net.rotated_iou import rotated_iou
from graspctl.pipeline.msc.net.samples import Sample, label_source
from graspctl.pipeline.msc.net.targets import decode_grasps, grasp_box_in_window, grasp_loss, mask_loss
from graspctl.pipeline.workers import usable_cores

STAGES = ("mask", "grasp")


class Plain(Protocol):
    def to_plain(self) -> dict: ...


PlainSample = TypeVar("PlainSample", bound=Plain)  # a training sample that caches as plain data


@dataclass(frozen=True)
class TrainOptions:
    mask_epochs: int = 24
    grasp_epochs: int = 30
    batch_size: int = 8  # images per step (mask stage)
    surface_batch: int = 64  # surfaces per step (grasp stage)
    learning_rate: float = 0.002
    validation_share: float = 0.1
    seed: int = 0
    device: str = "auto"

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Progress:
    """What the caller is told after every step and epoch."""

    on_step: Callable[[str, int, int], None] = lambda stage, step, steps: None
    on_epoch: Callable[[dict], None] = lambda record: None
    on_label: Callable[[str], None] = lambda capture: None


def train_msc_net(
    dataset: Path | list[Path],
    checkpoint: Path,
    gripper: GripperSpec,
    options: TrainOptions = TrainOptions(),
    resume: bool = False,
    progress: Progress | None = None,
    config: NetConfig | None = None,
    start_from: Path | None = None,
) -> list[dict]:
    """Train and write `checkpoint` on one labelled dataset or several (their captures pooled); the
    history of epochs (losses, validation figures) is returned and kept in the checkpoint. `start_from`
    (a checkpoint) gives the initial weights and configuration: training then adapts that network to
    the datasets instead of starting from random weights."""
    datasets = [Path(d) for d in dataset] if isinstance(dataset, list | tuple) else [Path(dataset)]
    progress = progress or Progress()
    config = config or NetConfig()
    seed_everything(options.seed)
    device = resolve_device(options.device)
    layout = CupLayout.of(gripper)
    samples = _samples(datasets, checkpoint, gripper, config, progress)
    order = np.random.default_rng(options.seed).permutation(len(samples))
    held = max(1, round(len(samples) * options.validation_share))
    validation = [samples[i] for i in order[:held]]
    training = [samples[i] for i in order[held:]]
    if not training:
        raise InputError(datasets[0], "too few captures to train on (need at least two)")
    model = MultipleCupSuctionNet(config).to(device)
    if start_from is not None and not (resume and checkpoint.is_file()):
        initial = read_checkpoint(start_from)
        model = MultipleCupSuctionNet(NetConfig.from_dict(initial["config"])).to(device)
        model.load_state_dict(initial["state"])
    state: dict[str, Any] = {"stage": "mask", "epoch": 0, "history": [], "optimizer": None}
    if resume and checkpoint.is_file():
        saved = read_checkpoint(checkpoint)
        model = MultipleCupSuctionNet(NetConfig.from_dict(saved["config"])).to(device)
        model.load_state_dict(saved["state"])
        state = {k: saved.get(k, state[k]) for k in state}
        if saved.get("finished"):
            return state["history"]
    meta = {
        "gripper": gripper.name,
        "theta_period": layout.symmetry_period(),
        "train_options": options.to_dict(),
        "dataset": ", ".join(str(d) for d in datasets),
    }
    if state["stage"] == "mask":
        _train_masks(model, training, validation, options, state, checkpoint, meta, progress, device)
        state.update(stage="grasp", epoch=0, optimizer=None)
    _train_grasps(model, training, validation, options, state, checkpoint, meta, progress, device, layout)
    save_checkpoint(
        checkpoint, model.cpu(), meta | {"stage": "grasp", "history": state["history"], "finished": True}
    )
    return state["history"]


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002  (libraries that draw from numpy's global generator)
    torch.manual_seed(seed)
    torch.set_num_threads(usable_cores())


def _samples(
    datasets: list[Path], checkpoint: Path, gripper: GripperSpec, config: NetConfig, progress: Progress
) -> list[Sample]:
    """Labelled samples of every dataset, cached beside the checkpoint (labelling runs the geometric
    planner)."""
    named = [str(d.resolve()) for d in datasets]
    key = {
        "dataset": named[0] if len(named) == 1 else named,
        "gripper": gripper.name,
        "config": config.to_dict(),
    }
    planner = MscPlanner(gripper, MscOptions())

    def label(captures: Iterator[Capture]) -> list[Sample]:
        return label_source(captures, planner, config, progress.on_label)

    return cached_samples(datasets, checkpoint, key, label, Sample.from_plain)


def cached_samples(
    datasets: list[Path],
    checkpoint: Path,
    key: dict,
    label: Callable[[Iterator[Capture]], list[PlainSample]],
    from_plain: Callable[[dict], PlainSample],
) -> list[PlainSample]:
    """The training samples of `datasets` (their captures pooled, each labelled by `label`), read from
    the cache beside `checkpoint` when it was made for `key`, else labelled and cached there. The cache
    holds plain data only and is loaded weights-only, so that a planted cache cannot run code; one
    that does not load is labelled again."""
    cache = checkpoint.with_name(checkpoint.name + ".samples.pt")
    if cache.is_file():
        try:
            stored = torch.load(cache, map_location="cpu", weights_only=True)
            if isinstance(stored, dict) and stored.get("key") == key:
                return [from_plain(d) for d in stored["samples"]]
        except Exception:  # torch raises many kinds for a file that is not its archive; a bad entry too
            pass
    samples: list[PlainSample] = []
    for dataset in datasets:
        if not dataset.exists():
            raise InputError(dataset, "dataset not found")
        source = open_captures(dataset)
        try:
            samples += label(every_capture(source))
        except ValueError as err:
            raise InputError(dataset, str(err)) from None
        finally:
            source.close()
    if len(samples) < 2:
        raise InputError(datasets[0], "too few captures to train on (need at least two)")
    with atomic_path(cache) as temporary:
        torch.save({"key": key, "samples": [s.to_plain() for s in samples]}, temporary)
    return samples


def shuffled_batches(count: int, size: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Indices 0..count-1 in `rng`'s order, cut into batches of `size` (the last may be shorter)."""
    order = rng.permutation(count)
    return [order[i : i + size] for i in range(0, count, size)]


def one_cycle_optimiser(
    parameters: Iterable[torch.nn.Parameter], learning_rate: float, total_steps: int, state: dict
) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.OneCycleLR]:
    """AdamW with a one-cycle schedule peaking at `learning_rate`, restored from `state["optimizer"]`
    (a checkpoint's) when resuming."""
    optimizer = torch.optim.AdamW(parameters, lr=learning_rate, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, learning_rate, total_steps=total_steps, pct_start=0.1
    )
    if state["optimizer"] is not None:
        optimizer.load_state_dict(state["optimizer"]["optimizer"])
        schedule.load_state_dict(state["optimizer"]["schedule"])
    return optimizer, schedule


def take_step(
    loss: torch.Tensor, optimizer: torch.optim.Optimizer, schedule: torch.optim.lr_scheduler.LRScheduler
) -> float:
    """One optimisation step on `loss` (gradients, the optimiser, the schedule); the loss's value."""
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    schedule.step()
    return loss.item()


def _end_epoch(
    stage: str,
    epoch: int,
    losses: list[float],
    figures: dict,
    state: dict,
    progress: Progress,
    saving: tuple[Path, MultipleCupSuctionNet, dict],
    optimising: tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.OneCycleLR],
) -> None:
    """Record the epoch, tell the caller, and write the checkpoint that `resume` continues from."""
    checkpoint, model, meta = saving
    optimizer, schedule = optimising
    record = {"stage": stage, "epoch": epoch + 1, "train_loss": float(np.mean(losses))} | figures
    state["history"].append(record)
    state["epoch"] = epoch + 1
    progress.on_epoch(record)
    resumable = {"optimizer": optimizer.state_dict(), "schedule": schedule.state_dict()}
    extra = {"stage": stage, "epoch": epoch + 1, "history": state["history"], "optimizer": resumable}
    save_checkpoint(checkpoint, model, meta | extra)


def _train_masks(
    model: MultipleCupSuctionNet,
    training: list[Sample],
    validation: list[Sample],
    options: TrainOptions,
    state: dict,
    checkpoint: Path,
    meta: dict,
    progress: Progress,
    device: str,
) -> None:
    """Step one: the surface-mask detector."""
    if options.mask_epochs == 0:
        return
    parameters = [p for name, p in model.named_parameters() if not name.startswith("grasp_head")]
    steps_per_epoch = (len(training) + options.batch_size - 1) // options.batch_size
    optimizer, schedule = one_cycle_optimiser(
        parameters, options.learning_rate, steps_per_epoch * options.mask_epochs, state
    )
    for epoch in range(state["epoch"], options.mask_epochs):
        rng = np.random.default_rng(options.seed * 1000 + epoch)
        model.train()
        losses = []
        for step, batch in enumerate(shuffled_batches(len(training), options.batch_size, rng)):
            chosen = [training[i] for i in batch]
            images = torch.stack([s.image.float() for s in chosen]).to(device)
            (prototypes, outputs), _ = model(images)
            loss, _ = mask_loss(
                prototypes.cpu(), [o.cpu() for o in outputs], [s.regions() for s in chosen], rng
            )
            losses.append(take_step(loss, optimizer, schedule))
            progress.on_step("mask", step + 1, steps_per_epoch)
        figures = validate_masks(model, validation, device)
        _end_epoch(
            "mask", epoch, losses, figures, state, progress, (checkpoint, model, meta), (optimizer, schedule)
        )


@torch.no_grad()
def validate_masks(model: MultipleCupSuctionNet, samples: list[Sample], device: str) -> dict:
    """Loss and surface recall (share of labelled surfaces that a detected mask covers with IoU >= 0.5)
    on held-out samples."""
    from graspctl.pipeline.msc.net.options import NetOptions
    from graspctl.pipeline.msc.net.planner import detect_masks

    model.eval()
    rng = np.random.default_rng(0)
    losses, found, total = [], 0, 0
    for sample in samples:
        (prototypes, outputs), _ = model(sample.image.float()[None].to(device))
        loss, _ = mask_loss(prototypes.cpu(), [o.cpu() for o in outputs], [sample.regions()], rng)
        losses.append(float(loss))
        masks = detect_masks(
            prototypes[0].cpu(), [o[0].cpu() for o in outputs], sample.surface_map.shape, NetOptions()
        )
        truth = [sample.surface_map == k + 1 for k in range(len(sample.surfaces))]
        for true in truth:
            if not true.any():
                continue
            total += 1
            ious = [(true & m).sum() / max((true | m).sum(), 1) for m, _ in masks]
            found += bool(ious) and max(ious) >= 0.5
    return {"validation_loss": float(np.mean(losses)), "surface_recall": found / max(total, 1)}


def _surface_features(
    model: MultipleCupSuctionNet, samples: list[Sample], device: str, layout: CupLayout, period: float
) -> tuple[list[torch.Tensor], list[torch.Tensor], list[tuple[float, ...]]]:
    """For every surface of the samples: its warped F3'-F5' (frozen network) and its grasp box in each
    level's window cells (NaN when the planner found no grasp)."""
    config = model.config
    features_out: list[list[torch.Tensor]] = [[] for _ in config.windows]
    boxes_out: list[list[torch.Tensor]] = [[] for _ in config.windows]
    priors: list[tuple[float, ...]] | None = None
    model.eval()
    with torch.no_grad():
        for sample in samples:
            if not sample.surfaces:
                continue
            features = model.features(sample.image.float()[None].to(device))
            scales = [feature_scale(sample.image_shape, tuple(f.shape[-2:])) for f in features]
            views = [sample.view(i, config.d_off_m) for i in range(len(sample.surfaces))]
            grids = [
                torch.stack([surface_grids(v, sample.image_shape, tuple(f.shape[-2:]), n) for v in views]).to(
                    device
                )
                for f, n in zip(features, config.windows, strict=True)
            ]
            for level, warped in enumerate(warp_features(features, grids)):
                features_out[level].append(warped.cpu())
                rows = [
                    grasp_box_in_window(s.grasp, scales[level], config.windows[level], period)
                    if s.grasp is not None
                    else np.full(5, np.nan)
                    for s in sample.surfaces
                ]
                boxes_out[level].append(torch.tensor(np.array(rows), dtype=torch.float32))
            if priors is None:
                focal = (sample.K[0, 0], sample.K[1, 1])
                priors = [
                    tuple(o * f * s / config.d_off_m for o, f in zip(layout.outline, focal, strict=True))
                    for s in scales
                ]
    if priors is None:
        raise ValueError("no training capture holds a surface to learn grasps on")
    return [torch.cat(f) for f in features_out], [torch.cat(b) for b in boxes_out], priors


def _train_grasps(
    model: MultipleCupSuctionNet,
    training: list[Sample],
    validation: list[Sample],
    options: TrainOptions,
    state: dict,
    checkpoint: Path,
    meta: dict,
    progress: Progress,
    device: str,
    layout: CupLayout,
) -> None:
    """Step two: the grasp head on surface feature maps of the frozen network (computed once)."""
    if options.grasp_epochs == 0:
        return
    period = meta["theta_period"]
    for name, parameter in model.named_parameters():
        parameter.requires_grad = name.startswith("grasp_head")
    features, boxes, priors = _surface_features(model, training, device, layout, period)
    held_features, held_boxes, _ = _surface_features(model, validation, device, layout, period)
    head = model.grasp_head
    count = len(features[0])
    steps_per_epoch = (count + options.surface_batch - 1) // options.surface_batch
    optimizer, schedule = one_cycle_optimiser(
        head.parameters(), options.learning_rate, steps_per_epoch * options.grasp_epochs, state
    )
    for epoch in range(state["epoch"], options.grasp_epochs):
        rng = np.random.default_rng(options.seed * 1000 + 500 + epoch)
        head.train()
        losses = []
        for step, batch in enumerate(shuffled_batches(count, options.surface_batch, rng)):
            index = torch.from_numpy(batch)
            raw = [head(f[index].to(device)).cpu() for f in features]
            loss, _ = grasp_loss(raw, [b[index] for b in boxes], priors, period)
            losses.append(take_step(loss, optimizer, schedule))
            progress.on_step("grasp", step + 1, steps_per_epoch)
        figures = validate_grasps(head, held_features, held_boxes, priors, period, device)
        _end_epoch(
            "grasp", epoch, losses, figures, state, progress, (checkpoint, model, meta), (optimizer, schedule)
        )


@torch.no_grad()
def validate_grasps(
    head: torch.nn.Module,
    features: list[torch.Tensor],
    boxes: list[torch.Tensor],
    priors: list[tuple[float, ...]],
    period: float,
    device: str,
) -> dict:
    """Loss and the mean rotated IoU of the best-scoring box (F3' window) against the planner's."""
    head.eval()
    raw = [head(f.to(device)).cpu() for f in features]
    loss, _ = grasp_loss(raw, boxes, priors, period)
    scores, decoded = decode_grasps(raw[0], priors[0], period)
    has = torch.isfinite(boxes[0][:, 0])
    if not has.any():
        return {"validation_loss": float(loss), "grasp_riou": float("nan")}
    best = scores.flatten(1).argmax(dim=1)
    chosen = decoded.flatten(1, 2)[torch.arange(len(best)), best]
    iou = rotated_iou(chosen[has], boxes[0][has])
    return {"validation_loss": float(loss), "grasp_riou": float(iou.mean())}
