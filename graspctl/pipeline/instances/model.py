"""InstanceNet: MultipleCupSuctionNet's backbone, neck and mask head without its grasp head. Each
detected region is one object, whatever its class."""

from __future__ import annotations

import torch
from torch import nn

from graspctl.pipeline.instances.options import NetSegmentOptions
from graspctl.pipeline.msc.net.model import Backbone, MaskHead, Neck, NetConfig
from graspctl.pipeline.msc.net.regions import Regions, decode_regions

SCHEMA = "graspctl.segment-net/1"


class InstanceNet(nn.Module):
    """The network's input is `network_input`'s RGB-D image (colour, relative depth, normals); of
    `NetConfig` it uses the input size, widths, neck, prototypes and normals."""

    def __init__(self, config: NetConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or NetConfig()
        self.backbone = Backbone(config.widths, config.in_channels)
        self.neck = Neck(config.widths, config.neck)
        self.mask_head = MaskHead(config.neck, config.prototypes)

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Prototypes (B, k, H / 4, W / 4) and per level (B, 1 + 4 + k, H / s, W / s) for the strides
        s of `LEVELS`, from images (B, channels, H, W)."""
        features = self.neck(*self.backbone(image))
        prototypes, outputs = self.mask_head(features)
        return prototypes, outputs


def instance_regions(
    prototypes: torch.Tensor, outputs: list[torch.Tensor], options: NetSegmentOptions
) -> Regions:
    """The object regions of one image from InstanceNet's prototypes (k, h, w) and per-level head
    outputs, decoded with the thresholds `segment --method net` uses (training's validation too)."""
    return decode_regions(
        prototypes.cpu(),
        [out.cpu() for out in outputs],
        options.score_threshold,
        options.nms_iou,
        options.max_instances,
    )
