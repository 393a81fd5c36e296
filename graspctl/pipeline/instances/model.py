"""InstanceNet: MultipleCupSuctionNet's backbone, neck and mask head without its grasp head. Each
detected region is one object, whatever its class."""

from __future__ import annotations

import torch
from torch import nn

from graspctl.pipeline.msc.net.model import Backbone, MaskHead, Neck, NetConfig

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
