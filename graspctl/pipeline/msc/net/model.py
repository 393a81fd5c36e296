"""The network of MultipleCupSuctionNet, small enough to train on a CPU: a YOLO-style backbone (P3-P5)
and path-aggregation neck (F3-F5), a YOLACT-style surface-mask head (prototype masks and per-cell
objectness, box and mask coefficients), and the grasp head (three convolution modules) that predicts
rotated boxes on surface feature maps warped by G (eq. 3)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from graspctl.pipeline.msc.homography import SurfaceView

LEVELS = (8, 16, 32)  # strides of F3, F4, F5 on the network's input


@dataclass(frozen=True)
class NetConfig:
    input_size: tuple[int, int] = (240, 320)  # (height, width) the RGB-D image is resized to
    widths: tuple[int, ...] = (16, 32, 64, 96, 128)
    neck: int = 64
    prototypes: int = 16
    windows: tuple[int, ...] = (16, 8, 4)  # surface feature map sizes for F3', F4', F5'
    d_off_m: float = 1.0
    normals: bool = True  # surface normals from depth as three more input channels

    @property
    def in_channels(self) -> int:
        return 7 if self.normals else 4

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> NetConfig:
        values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**values)


def conv(cin: int, cout: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout), nn.SiLU())


class Residual(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(conv(channels, channels // 2, 1), conv(channels // 2, channels, 3))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class Backbone(nn.Module):
    """Strided convolutions with residual blocks; P3, P4, P5 at strides 8, 16, 32."""

    def __init__(self, widths: tuple[int, ...], in_channels: int) -> None:
        super().__init__()
        w = widths
        self.stem = nn.Sequential(conv(in_channels, w[0], 3, 2), conv(w[0], w[1], 3, 2), Residual(w[1]))
        self.p3 = nn.Sequential(conv(w[1], w[2], 3, 2), Residual(w[2]), Residual(w[2]))
        self.p4 = nn.Sequential(conv(w[2], w[3], 3, 2), Residual(w[3]))
        self.p5 = nn.Sequential(conv(w[3], w[4], 3, 2), Residual(w[4]))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        p3 = self.p3(self.stem(x))
        p4 = self.p4(p3)
        return p3, p4, self.p5(p4)


class Neck(nn.Module):
    """Top-down then bottom-up fusion (as YOLO's PAN): each of F3-F5 carries information of all of
    P3-P5."""

    def __init__(self, widths: tuple[int, ...], channels: int) -> None:
        super().__init__()
        self.lateral = nn.ModuleList([conv(w, channels, 1) for w in widths[2:]])
        self.top_down = nn.ModuleList([conv(2 * channels, channels) for _ in range(2)])
        self.down = nn.ModuleList([conv(channels, channels, 3, 2) for _ in range(2)])
        self.bottom_up = nn.ModuleList([conv(2 * channels, channels) for _ in range(2)])

    def forward(
        self, p3: torch.Tensor, p4: torch.Tensor, p5: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        l3, l4, l5 = (lat(p) for lat, p in zip(self.lateral, (p3, p4, p5), strict=True))
        t4 = self.top_down[0](torch.cat([F.interpolate(l5, size=l4.shape[-2:]), l4], 1))
        f3 = self.top_down[1](torch.cat([F.interpolate(t4, size=l3.shape[-2:]), l3], 1))
        f4 = self.bottom_up[0](torch.cat([self.down[0](f3)[..., : t4.shape[-2], : t4.shape[-1]], t4], 1))
        f5 = self.bottom_up[1](torch.cat([self.down[1](f4)[..., : l5.shape[-2], : l5.shape[-1]], l5], 1))
        return f3, f4, f5


class MaskHead(nn.Module):
    """YOLACT-style: prototypes at stride 4 from F3; per cell of F3-F5 an objectness logit, a box
    (distances to its left, top, right, bottom in units of the level's stride, log-space) and
    coefficients that mix the prototypes into the surface's mask."""

    def __init__(self, channels: int, prototypes: int) -> None:
        super().__init__()
        self.protonet = nn.Sequential(
            conv(channels, channels),
            nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
            conv(channels, channels),
            nn.Conv2d(channels, prototypes, 1),
        )
        self.tower = conv(channels, channels)
        self.predict = nn.Conv2d(channels, 1 + 4 + prototypes, 1)

    def forward(self, features: Sequence[torch.Tensor]) -> tuple[torch.Tensor, list[torch.Tensor]]:
        prototypes = self.protonet(features[0])
        outputs = [self.predict(self.tower(f)) for f in features]
        return prototypes, outputs


class GraspHead(nn.Module):
    """Three convolution modules (the first two with batch norm and activation); per cell a score
    logit, the box centre's offset in the cell, log width, log height and the turn theta."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            conv(channels, channels), conv(channels, channels), nn.Conv2d(channels, 6, 1)
        )

    def forward(self, surface_features: torch.Tensor) -> torch.Tensor:
        return self.body(surface_features)


class MultipleCupSuctionNet(nn.Module):
    def __init__(self, config: NetConfig = NetConfig()) -> None:
        super().__init__()
        self.config = config
        self.backbone = Backbone(config.widths, config.in_channels)
        self.neck = Neck(config.widths, config.neck)
        self.mask_head = MaskHead(config.neck, config.prototypes)
        self.grasp_head = GraspHead(config.neck)

    def features(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.neck(*self.backbone(image))

    def forward(
        self, image: torch.Tensor
    ) -> tuple[tuple[torch.Tensor, list[torch.Tensor]], tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
        """Surface-mask outputs and the feature maps F3-F5 for the grasp head."""
        features = self.features(image)
        return self.mask_head(features), features


def surface_grids(
    view: SurfaceView, image_shape: tuple[int, ...], feature_shape: tuple[int, ...], window: int
) -> torch.Tensor:
    """Sampling grid (window, window, 2) for `grid_sample`: for each cell of the surface feature map
    (c2, centred on the principal point), where it comes from in the feature map of the image (c1),
    through the inverse of G at this level's scale (eqs. 3-6), in grid_sample's [-1, 1] units."""
    from graspctl.pipeline.msc.homography import apply_homography, feature_scale

    scale = feature_scale(image_shape, feature_shape)
    to_image = np.linalg.inv(view.pixel_homography(scale))
    centre = np.array([view.K[0, 2], view.K[1, 2]]) * scale
    offsets = np.arange(window) - (window - 1) / 2
    cols, rows = np.meshgrid(offsets + centre[0], offsets + centre[1])
    source = apply_homography(to_image, np.stack([cols, rows], -1))
    height, width = feature_shape
    normalised = np.stack(
        [(source[..., 0] + 0.5) / width * 2 - 1, (source[..., 1] + 0.5) / height * 2 - 1], -1
    )
    return torch.as_tensor(normalised, dtype=torch.float32)


def warp_features(
    features: Sequence[torch.Tensor], grids_per_level: Sequence[torch.Tensor]
) -> list[torch.Tensor]:
    """Surface feature maps F3'-F5' (S, C, window, window) for S surfaces of one image: `features`
    are F3-F5 of that image (1, C, h, w), `grids_per_level` a list (per level) of (S, window, window, 2)."""
    return [
        F.grid_sample(
            f.expand(len(g), -1, -1, -1), g, mode="bilinear", padding_mode="zeros", align_corners=False
        )
        for f, g in zip(features, grids_per_level, strict=True)
    ]
