"""The options of `segment --method net`, apart from the network so that reading them does not load
PyTorch."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from graspctl.core.option_checks import within
from graspctl.pipeline.msc.net.options import DEVICE_PATTERN

INPUTS = ("rgbd", "depth")


@dataclass(frozen=True)
class NetSegmentOptions:
    checkpoint: str | None = None  # None: the checkpoint that ships with graspctl
    # "depth": the colour channels blanked (as in training's colour dropout), or "rgbd". On the real
    # frames of ../shared/data depth alone transfers better (the YCB-Video mug 0.84 mask IoU against 0,
    # Dex-Net's four objects 0.74-0.85 against 0.45-0.77); on synthetic scenes RGB-D finds a few points
    # more of the dense and bin objects
    input: str = "depth"
    score_threshold: float = 0.3  # objectness above which a region is an object
    nms_iou: float = 0.5
    max_instances: int = 60
    # a pixel belongs to the strongest region; it is that object's when the region's probability there
    # exceeds `foreground_probability` on pixels standing above the table, `mask_probability` elsewhere
    # (no depth: holes on the object, or the table seen through a gap)
    foreground_probability: float = 0.3
    mask_probability: float = 0.5
    # the network's instances split and join the geometric module's (`combined_instances`) instead of
    # replacing them
    combine: bool = True
    # a learned mask bleeds across depth steps onto the object below or behind: an instance's cuboid is
    # fitted to the connected parts of its steady pixels holding this share of the largest one's, and to
    # the smaller ones that do not lie a depth step below them (`segmentation.main_parts`); 0: to all
    main_part_share: float = 0.3
    device: str = "auto"

    def __post_init__(self) -> None:
        if self.input not in INPUTS:
            raise ValueError(f"input must be one of {', '.join(INPUTS)}, not {self.input!r}")
        for name in (
            "score_threshold",
            "nms_iou",
            "foreground_probability",
            "mask_probability",
            "main_part_share",
        ):
            within(name, getattr(self, name), 0.0, 1.0)
        within("max_instances", self.max_instances, 1, 1000)
        if not DEVICE_PATTERN.fullmatch(str(self.device)):
            raise ValueError(f"device must be auto, cpu, cuda or cuda:N, not {self.device!r}")

    def to_dict(self) -> dict:
        return asdict(self)
