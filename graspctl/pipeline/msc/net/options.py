"""The options of `msc-net`, apart from its planner so that reading them does not load PyTorch."""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass

from graspctl.core.option_checks import non_negative, within
from graspctl.pipeline.msc.cups import ACTIVATION_THRESHOLD

DEVICE_PATTERN = re.compile(r"auto|cpu|cuda(:\d+)?")


@dataclass(frozen=True)
class NetOptions:
    checkpoint: str | None = None  # None: the checkpoint that ships with graspctl
    # objectness above which a surface is detected: surfaces seen obliquely score lower (the real
    # mustard bottle's face 0.29); 0.25 against 0.4 took 50 held-out synthetic msc-bin captures from
    # 80 to 86 %, oblique ones from 58 to 72 % and oblique tabletops from 74 to 82 %
    surface_threshold: float = 0.25
    nms_iou: float = 0.5
    max_surfaces: int = 30
    mask_threshold: float = 0.5
    mask_margin_px: int = 2  # cups are activated on the predicted mask shrunk by this much
    grasp_threshold: float = 0.05  # boxes scoring lower are not grasps
    # boxes per surface tried, best first (the paper's robot checks the network's candidates for
    # collisions): on a small surface, a bottle's cap or a brick seen from 0.8 m, the best few often put
    # every cup off its mask; 20 against 5 took a single-object oblique stereo set from 17 to 21 valid
    # of 50 and left 260 held-out bins at 242
    candidates: int = 20
    threshold: float = ACTIVATION_THRESHOLD
    disk_samples: int = 32
    clearance_m: float = 0.005
    height_weight: float = 0.5
    max_grasps: int = 20
    device: str = "auto"  # cpu, cuda, or auto (a GPU when there is one)
    use_instance_mask: bool = False  # only surfaces mostly on the capture's instance mask (a workspace)
    # a surface whose centre lies lower than this above the supporting plane (the dominant plane of the
    # depth: the table or bin floor) is that plane or something beneath it (the table's front edge, the
    # floor), no object's; None keeps every surface
    above_support_m: float | None = 0.01
    # a surface reaching this close to the image border is one the frame cuts: seen only in part, and on
    # real frames mostly the robot's own arm or a bin's rim (0 keeps them)
    border_px: int = 2

    def __post_init__(self) -> None:
        for name in ("surface_threshold", "nms_iou", "mask_threshold", "grasp_threshold", "threshold"):
            within(name, getattr(self, name), 0, 1)
        for name in ("max_surfaces", "candidates", "disk_samples", "max_grasps"):
            within(name, getattr(self, name), 1, 10_000)
        within("mask_margin_px", self.mask_margin_px, 0, 100)
        within("border_px", self.border_px, 0, 100)
        non_negative("clearance_m", self.clearance_m)
        if self.above_support_m is not None:
            non_negative("above_support_m", self.above_support_m)
        non_negative("height_weight", self.height_weight)
        if not DEVICE_PATTERN.fullmatch(str(self.device)):
            raise ValueError(f"device must be auto, cpu, cuda or cuda:N, not {self.device!r}")

    def to_params(self) -> dict:
        return asdict(self)
