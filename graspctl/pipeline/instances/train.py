"""Training InstanceNet on labelled `graspctl synth` datasets: every visible object of a capture is a
region for the mask head (msc-net's loss, `mask_loss`), with left-right mirroring and, for a share of
the images, the colour channels blanked so that one network also serves depth-only input. Seeds are
fixed; a checkpoint is written after every epoch and `resume` continues from it."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from graspctl.core.capture import Capture
from graspctl.errors import InputError
from graspctl.pipeline.instances.model import SCHEMA, InstanceNet, instance_regions
from graspctl.pipeline.instances.options import NetSegmentOptions
from graspctl.pipeline.instances.samples import InstanceSample, label_source
from graspctl.pipeline.msc.net.checkpoint import SCHEMA as MSC_SCHEMA
from graspctl.pipeline.msc.net.checkpoint import read_checkpoint, resolve_device, save_checkpoint
from graspctl.pipeline.msc.net.model import NetConfig
from graspctl.pipeline.msc.net.targets import mask_loss
from graspctl.pipeline.msc.net.train import (
    Progress,
    cached_samples,
    one_cycle_optimiser,
    seed_everything,
    shuffled_batches,
    take_step,
)

COLOUR_CHANNELS = 3  # the first channels of `network_input`


@dataclass(frozen=True)
class SegmentTrainOptions:
    epochs: int = 16
    batch_size: int = 8
    learning_rate: float = 0.002
    validation_share: float = 0.05
    colour_dropout: float = 0.3  # share of training images shown without colour (depth-only input)
    zoom_share: float = 0.4  # share of training images shown nearer, as a window of ...
    min_zoom: float = 0.6  # ... at least this share of the image's height and width
    seed: int = 0
    device: str = "auto"

    def to_dict(self) -> dict:
        return asdict(self)


def train_segmenter(
    datasets: list[Path],
    checkpoint: Path,
    options: SegmentTrainOptions = SegmentTrainOptions(),
    resume: bool = False,
    progress: Progress | None = None,
    config: NetConfig | None = None,
    start_from: Path | None = None,
) -> list[dict]:
    """Train and write `checkpoint` on the pooled captures of `datasets`; the history of epochs
    (training loss, validation loss and instance recall) is returned and kept in the checkpoint.
    `start_from` (an msc-net or segmenter checkpoint) gives the initial backbone, neck and mask head,
    and the configuration: msc-net's surfaces are a head start on objects."""
    progress = progress or Progress()
    config = config or NetConfig()
    seed_everything(options.seed)
    device = resolve_device(options.device)
    initial = None
    if start_from is not None and not (resume and checkpoint.is_file()):
        initial = read_checkpoint(start_from, (SCHEMA, MSC_SCHEMA), start_from, "segment")
        config = NetConfig.from_dict(initial["config"])
    samples = _samples([Path(d) for d in datasets], checkpoint, config, progress)
    order = np.random.default_rng(options.seed).permutation(len(samples))
    held = max(1, round(len(samples) * options.validation_share))
    validation = [samples[i] for i in order[:held]]
    training = [samples[i] for i in order[held:]]
    if not training:
        raise InputError(datasets[0], "too few captures to train on (need at least two)")
    model = InstanceNet(config).to(device)
    if initial is not None:
        shared = model.state_dict().keys()
        model.load_state_dict({k: v for k, v in initial["state"].items() if k in shared})
    state: dict[str, Any] = {"epoch": 0, "history": [], "optimizer": None}
    if resume and checkpoint.is_file():
        saved = read_checkpoint(checkpoint, SCHEMA, checkpoint, "segment")
        model = InstanceNet(NetConfig.from_dict(saved["config"])).to(device)
        model.load_state_dict(saved["state"])
        state = {k: saved.get(k, state[k]) for k in state}
        if saved.get("finished"):
            return state["history"]
    meta = {"train_options": options.to_dict(), "dataset": ", ".join(str(d) for d in datasets)}
    steps_per_epoch = (len(training) + options.batch_size - 1) // options.batch_size
    optimizer, schedule = one_cycle_optimiser(
        model.parameters(), options.learning_rate, steps_per_epoch * max(options.epochs, 1), state
    )
    for epoch in range(state["epoch"], options.epochs):
        rng = np.random.default_rng(options.seed * 1000 + epoch)
        model.train()
        losses = []
        for step, batch in enumerate(shuffled_batches(len(training), options.batch_size, rng)):
            chosen = [_augmented(training[i], options, rng) for i in batch]
            images = torch.stack([s.image.float() for s in chosen])
            blank = torch.from_numpy(rng.random(len(chosen)) < options.colour_dropout)
            images[blank, :COLOUR_CHANNELS] = 0.0
            prototypes, outputs = model(images.to(device))
            loss, _ = mask_loss(
                prototypes.cpu(), [o.cpu() for o in outputs], [s.regions() for s in chosen], rng
            )
            losses.append(take_step(loss, optimizer, schedule))
            progress.on_step("segment", step + 1, steps_per_epoch)
        record = {"stage": "segment", "epoch": epoch + 1, "train_loss": float(np.mean(losses))}
        record |= validate(model, validation, device)
        state["history"].append(record)
        state["epoch"] = epoch + 1
        progress.on_epoch(record)
        resumable = {"optimizer": optimizer.state_dict(), "schedule": schedule.state_dict()}
        extra = {"epoch": epoch + 1, "history": state["history"], "optimizer": resumable}
        save_checkpoint(checkpoint, model, meta | extra, SCHEMA)
    save_checkpoint(checkpoint, model.cpu(), meta | {"history": state["history"], "finished": True}, SCHEMA)
    return state["history"]


def _augmented(
    sample: InstanceSample, options: SegmentTrainOptions, rng: np.random.Generator
) -> InstanceSample:
    """The sample mirrored (half the time) and, for `zoom_share` of them, seen nearer (a window of
    `min_zoom` to all of the image, enlarged): real cameras stand nearer their objects than the
    synthetic ones do, or farther."""
    if rng.random() < 0.5:
        sample = sample.mirrored()
    if rng.random() < options.zoom_share:
        sample = sample.zoomed(rng.uniform(options.min_zoom, 1.0), (rng.random(), rng.random()))
    return sample


@torch.no_grad()
def validate(model: InstanceNet, samples: list[InstanceSample], device: str) -> dict:
    """Loss and instance recall (the share of labelled objects that a detected region covers with IoU
    >= 0.5, at the mask head's resolution) on held-out samples."""
    model.eval()
    found_at = NetSegmentOptions()  # the thresholds `segment --method net` decodes with
    rng = np.random.default_rng(0)
    losses, found, total = [], 0, 0
    for sample in samples:
        prototypes, outputs = model(sample.image.float()[None].to(device))
        loss, _ = mask_loss(prototypes.cpu(), [o.cpu() for o in outputs], [sample.regions()], rng)
        losses.append(float(loss))
        regions = instance_regions(prototypes[0], [o[0] for o in outputs], found_at)
        masks = regions.probabilities > found_at.mask_probability
        for k in range(len(sample.boxes)):
            true = sample.region_map == k + 1
            total += 1
            if len(masks):
                ious = (masks & true).sum(axis=(1, 2)) / np.maximum((masks | true).sum(axis=(1, 2)), 1)
                found += bool(ious.max() >= 0.5)
    return {"validation_loss": float(np.mean(losses)), "instance_recall": found / max(total, 1)}


def _samples(
    datasets: list[Path], checkpoint: Path, config: NetConfig, progress: Progress
) -> list[InstanceSample]:
    """Labelled samples of every dataset, cached beside the checkpoint."""
    key = {"datasets": [str(d.resolve()) for d in datasets], "config": config.to_dict()}

    def label(captures: Iterator[Capture]) -> list[InstanceSample]:
        return label_source(captures, config, progress.on_label)

    return cached_samples(datasets, checkpoint, key, label, InstanceSample.from_plain)
