"""Decoding the YOLACT-style mask head into regions: cells above an objectness threshold, non-maximum
suppression on their boxes, prototypes mixed by each survivor's coefficients and cropped to its box.
msc-net reads surfaces from it, the instance segmenter objects."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from graspctl.pipeline.msc.net.model import LEVELS
from graspctl.pipeline.msc.net.targets import MASK_STRIDE, decode_boxes

PRE_NMS = 200  # the strongest cells that enter non-maximum suppression


@dataclass
class Regions:
    """Regions found on one image, strongest first. probabilities : (n, h, w) float32 at the
    prototypes' resolution (MASK_STRIDE of the network input), 0 outside each region's box;
    boxes : (n, 4) float (x0, y0, x1, y1) in input pixels; scores : (n,) float objectness."""

    probabilities: np.ndarray
    boxes: np.ndarray
    scores: np.ndarray

    def __len__(self) -> int:
        return len(self.scores)


def decode_regions(
    prototypes: torch.Tensor,
    outputs: list[torch.Tensor],
    score_threshold: float,
    nms_iou: float,
    max_regions: int,
) -> Regions:
    """The regions of one image from its prototypes (k, h, w) and per-level head outputs
    (1 + 4 + k, h_l, w_l)."""
    k = int(prototypes.shape[0])
    scores: list[torch.Tensor] = []
    boxes: list[torch.Tensor] = []
    coeffs: list[torch.Tensor] = []
    for level, out in enumerate(outputs):
        level_score = torch.sigmoid(out[0]).flatten()
        passing = level_score > score_threshold
        scores.append(level_score[passing])
        boxes.append(decode_boxes(out[1:5], LEVELS[level]).reshape(-1, 4)[passing])
        coeffs.append(out[5 : 5 + k].reshape(k, -1).T[passing])
    all_scores, all_boxes, all_coeffs = (torch.cat(t).cpu().numpy() for t in (scores, boxes, coeffs))
    strongest = np.argsort(-all_scores)[:PRE_NMS]
    score, box, coeff = all_scores[strongest], all_boxes[strongest], all_coeffs[strongest]
    keep = box_nms(box, score, nms_iou)[:max_regions]
    height, width = int(prototypes.shape[1]), int(prototypes.shape[2])
    if not len(keep):
        return Regions(np.zeros((0, height, width), np.float32), np.zeros((0, 4)), np.zeros(0))
    logits = np.einsum("khw,nk->nhw", prototypes.cpu().numpy(), np.tanh(coeff[keep]))
    probabilities = (1 / (1 + np.exp(-logits))).astype(np.float32)
    rows = np.arange(height)[None, :, None] + 0.5
    cols = np.arange(width)[None, None, :] + 0.5
    cells = box[keep] / MASK_STRIDE
    x0, y0, x1, y1 = (cells[:, i, None, None] for i in range(4))
    inside = (cols >= np.floor(x0)) & (cols <= np.ceil(x1)) & (rows >= np.floor(y0)) & (rows <= np.ceil(y1))
    return Regions(np.where(inside, probabilities, 0.0).astype(np.float32), box[keep], score[keep])


def box_nms(boxes: np.ndarray, scores: np.ndarray, threshold: float) -> np.ndarray:
    """Indices of boxes (n, 4) kept by greedy non-maximum suppression at IoU `threshold`, best first."""
    order = np.argsort(-scores)
    kept = []
    while len(order):
        first, rest = order[0], order[1:]
        kept.append(first)
        x0 = np.maximum(boxes[first, 0], boxes[rest, 0])
        y0 = np.maximum(boxes[first, 1], boxes[rest, 1])
        x1 = np.minimum(boxes[first, 2], boxes[rest, 2])
        y1 = np.minimum(boxes[first, 3], boxes[rest, 3])
        inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
        iou = inter / (_area(boxes[first]) + _area(boxes[rest]) - inter + 1e-9)
        order = rest[iou <= threshold]
    return np.asarray(kept, dtype=np.int64)


def _area(boxes: np.ndarray) -> np.ndarray:
    return (boxes[..., 2] - boxes[..., 0]) * (boxes[..., 3] - boxes[..., 1])
