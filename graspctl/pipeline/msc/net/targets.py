"""What each output cell of MultipleCupSuctionNet should predict, and the losses against it.

Surface masks (trained first): each surface is assigned to one level by its size (as YOLO and FCOS
do); cells near its box centre and on its mask are positives for objectness, box (CIoU, as the paper)
and mask (cross entropy of the prototype mix, cropped to the box, as YOLACT). Grasp boxes (trained
second, on frozen features): in each level's surface window, cells within one cell of the box centre
are positives for the score and the rotated-IoU loss."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from graspctl.pipeline.msc.net.model import LEVELS
from graspctl.pipeline.msc.net.rotated_iou import rotated_iou_loss

MASK_STRIDE = 4  # mask targets (and the prototypes) are kept at a quarter of the network input's size

LEVEL_SIZES = (48.0, 112.0)  # surfaces up to this box size (input pixels) go to F3, then F4, else F5
MAX_MASKS = 48  # positives per image whose masks enter the loss


@dataclass(frozen=True)
class RegionTargets:
    """What the mask head learns on one image: the regions it should find (msc-net's surfaces, the
    instance segmenter's objects). region_map : (H / 4, W / 4) int16 of the network input, 0 none,
    k + 1 region k; boxes : (n, 4) float, region k's box (x0, y0, x1, y1) in input pixels."""

    region_map: np.ndarray
    boxes: np.ndarray


def assign_regions(
    target: RegionTargets, shapes: list[tuple[int, int]]
) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """Per level: objectness targets (h, w), target boxes (h, w, 4) and region index (h, w; -1 none)."""
    out = []
    region_map = target.region_map
    sizes = [max(b[2] - b[0], b[3] - b[1]) for b in target.boxes]
    levels = np.searchsorted(LEVEL_SIZES, sizes)
    for level, ((height, width), stride) in enumerate(zip(shapes, LEVELS, strict=True)):
        index = np.full((height, width), -1, dtype=np.int64)
        boxes = np.zeros((height, width, 4), dtype=np.float32)
        area = np.full((height, width), np.inf)
        ys, xs = (np.arange(height) + 0.5) * stride, (np.arange(width) + 0.5) * stride
        map_rows = np.clip((ys / MASK_STRIDE).astype(int), 0, region_map.shape[0] - 1)
        map_cols = np.clip((xs / MASK_STRIDE).astype(int), 0, region_map.shape[1] - 1)
        on = region_map[np.ix_(map_rows, map_cols)]
        for k in np.flatnonzero(levels == level):
            x0, y0, x1, y1 = target.boxes[k]
            cx, cy, w, h = (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0
            near = (np.abs(xs[None] - cx) < max(stride, w / 4)) & (
                np.abs(ys[:, None] - cy) < max(stride, h / 4)
            )
            cells = near & (on == k + 1)
            if not cells.any():
                cells = np.zeros_like(near)
                cells[min(int(cy // stride), height - 1), min(int(cx // stride), width - 1)] = True
            cells &= w * h < area
            index[cells], boxes[cells], area[cells] = k, (x0, y0, x1, y1), w * h
        out.append((torch.from_numpy(index >= 0).float(), torch.from_numpy(boxes), torch.from_numpy(index)))
    return out


def focal_loss(logits: torch.Tensor, target: torch.Tensor, positives: int) -> torch.Tensor:
    """Sigmoid focal loss (gamma 2, alpha 0.25) summed and divided by the number of positives."""
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    weight = (0.25 * target + 0.75 * (1 - target)) * ((1 - p) * target + p * (1 - target)) ** 2
    return (weight * ce).sum() / max(positives, 1)


def ciou_loss(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """1 - CIoU of axis-aligned boxes (N, 4: x0, y0, x1, y1), mean."""
    px0, py0, px1, py1 = predicted.unbind(-1)
    tx0, ty0, tx1, ty1 = target.unbind(-1)
    iw = (torch.min(px1, tx1) - torch.max(px0, tx0)).clamp(min=0)
    ih = (torch.min(py1, ty1) - torch.max(py0, ty0)).clamp(min=0)
    inter = iw * ih
    pw, ph, tw, th = px1 - px0, py1 - py0, tx1 - tx0, ty1 - ty0
    iou = inter / (pw * ph + tw * th - inter + 1e-9)
    cw = torch.max(px1, tx1) - torch.min(px0, tx0)
    ch = torch.max(py1, ty1) - torch.min(py0, ty0)
    rho = ((px0 + px1 - tx0 - tx1) ** 2 + (py0 + py1 - ty0 - ty1) ** 2) / 4
    v = (4 / math.pi**2) * (torch.atan(tw / (th + 1e-9)) - torch.atan(pw / (ph + 1e-9))) ** 2
    alpha = v / (1 - iou + v + 1e-9)
    return (1 - iou + rho / (cw**2 + ch**2 + 1e-9) + alpha.detach() * v).mean()


def decode_boxes(raw: torch.Tensor, stride: int) -> torch.Tensor:
    """Box outputs (..., 4, h, w), log distances in strides, to boxes (..., h, w, 4: x0, y0, x1, y1)."""
    height, width = raw.shape[-2:]
    ys = (torch.arange(height, dtype=raw.dtype) + 0.5) * stride
    xs = (torch.arange(width, dtype=raw.dtype) + 0.5) * stride
    distance = torch.exp(raw.clamp(-4, 6)) * stride
    left, top, right, bottom = distance.unbind(-3)
    return torch.stack([xs - left, ys[:, None] - top, xs + right, ys[:, None] + bottom], dim=-1)


def mask_loss(
    prototypes: torch.Tensor,
    outputs: list[torch.Tensor],
    targets: Sequence[RegionTargets],
    rng: np.random.Generator,
) -> tuple[torch.Tensor, dict[str, float]]:
    """The mask detection loss L_sur = L_bbox + L_obj + L_mask over a batch: prototypes (B, k, h, w)
    and per level (B, 1 + 4 + k, h_l, w_l) outputs of the mask head, one `RegionTargets` per image."""
    k = int(prototypes.shape[1])
    shapes = [(int(o.shape[-2]), int(o.shape[-1])) for o in outputs]
    total_obj = total_box = total_mask = torch.zeros(())
    count = 0
    for b, target in enumerate(targets):
        assigned = assign_regions(target, shapes)
        positives = sum(int(t[0].sum()) for t in assigned)
        picked_coeffs: list[torch.Tensor] = []
        picked_index: list[torch.Tensor] = []
        picked_boxes: list[torch.Tensor] = []
        for level, (objectness, level_boxes, index) in enumerate(assigned):
            out = outputs[level][b]
            total_obj = total_obj + focal_loss(out[0], objectness, positives)
            cells = index >= 0
            if cells.any():
                decoded = decode_boxes(out[1:5], LEVELS[level])[cells]
                total_box = total_box + ciou_loss(decoded, level_boxes[cells]) * cells.sum() / max(
                    positives, 1
                )
                picked_coeffs.append(out[5 : 5 + k].permute(1, 2, 0)[cells])
                picked_index.append(index[cells])
                picked_boxes.append(level_boxes[cells])
        if picked_coeffs:
            coeffs, which, boxes = torch.cat(picked_coeffs), torch.cat(picked_index), torch.cat(picked_boxes)
            if len(which) > MAX_MASKS:
                keep = torch.from_numpy(rng.choice(len(which), MAX_MASKS, replace=False))
                coeffs, which, boxes = coeffs[keep], which[keep], boxes[keep]
            logits = torch.einsum("khw,nk->nhw", prototypes[b], torch.tanh(coeffs))
            truth = torch.from_numpy(target.region_map).long()[None] == (which[:, None, None] + 1)
            crop = _box_crop(boxes / MASK_STRIDE, (int(logits.shape[-2]), int(logits.shape[-1])))
            ce = F.binary_cross_entropy_with_logits(logits, truth.float(), reduction="none")
            total_mask = total_mask + ((ce * crop).sum(dim=(1, 2)) / crop.sum(dim=(1, 2)).clamp(min=1)).mean()
        count += 1
    return (total_obj + total_box + total_mask) / count, {
        "objectness": float(total_obj.detach()) / count,
        "box": float(total_box.detach()) / count,
        "mask": float(total_mask.detach()) / count,
    }


def _box_crop(boxes: torch.Tensor, shape: tuple[int, int]) -> torch.Tensor:
    """(N, h, w) 1 inside each box (x0, y0, x1, y1 in mask cells), 0 outside."""
    height, width = shape
    ys = torch.arange(height, dtype=torch.float32)[None, :, None] + 0.5
    xs = torch.arange(width, dtype=torch.float32)[None, None, :] + 0.5
    x0, y0, x1, y1 = (boxes[:, i, None, None] for i in range(4))
    return ((xs >= x0) & (xs <= x1) & (ys >= y0) & (ys <= y1)).float()


def grasp_box_in_window(box: np.ndarray, scale: float, window: int, period: float) -> np.ndarray:
    """A grasp box (u, v relative to the principal point, w, h in full-resolution surface pixels, theta)
    in the cells of one level's surface window, theta wrapped into (-period / 2, period / 2]."""
    u, v, w, h, theta = box
    theta = (theta + period / 2) % period - period / 2
    centre = (window - 1) / 2
    return np.array([u * scale + centre, v * scale + centre, w * scale, h * scale, theta])


def decode_grasps(
    raw: torch.Tensor, prior: tuple[float, ...], period: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Grasp head outputs (S, 6, n, n) to scores (S, n, n) and boxes (S, n, n, 5) in window cells:
    centre within 1.5 cells of its cell, width and height around the hand outline `prior` (cells),
    theta within the layout's symmetry."""
    n = raw.shape[-1]
    cells = torch.arange(n, dtype=raw.dtype)
    u = cells[None, None, :] + 1.5 * torch.tanh(raw[:, 1])
    v = cells[None, :, None] + 1.5 * torch.tanh(raw[:, 2])
    w = prior[0] * torch.exp(raw[:, 3].clamp(-3, 3))
    h = prior[1] * torch.exp(raw[:, 4].clamp(-3, 3))
    theta = torch.tanh(raw[:, 5]) * period / 2
    return raw[:, 0], torch.stack([u, v, w, h, theta], dim=-1)


def grasp_loss(
    raw_levels: list[torch.Tensor],
    boxes_levels: list[torch.Tensor],
    priors: list[tuple[float, ...]],
    period: float,
) -> tuple[torch.Tensor, dict[str, float]]:
    """L_GP over a batch of surfaces: focal loss on the score and rotated-IoU loss on positives.
    `boxes_levels[l]` is (S, 5) in that level's window cells, NaN rows for surfaces with no grasp."""
    score_total = box_total = torch.zeros(())
    positives = 0
    per_level = []
    for raw, target, prior in zip(raw_levels, boxes_levels, priors, strict=True):
        scores, boxes = decode_grasps(raw, prior, period)
        n = raw.shape[-1]
        cells = torch.arange(n, dtype=torch.float32)
        has = torch.isfinite(target[:, 0])
        tu = torch.nan_to_num(target[:, 0], nan=-100.0)
        tv = torch.nan_to_num(target[:, 1], nan=-100.0)
        near = ((cells[None, None, :] - tu[:, None, None]).abs() <= 1.0) & (
            (cells[None, :, None] - tv[:, None, None]).abs() <= 1.0
        )
        near &= has[:, None, None]
        per_level.append((scores, near))
        positives += int(near.sum())
        if near.any():
            which = near.nonzero()[:, 0]
            box_total = box_total + rotated_iou_loss(boxes[near], target[which]) * int(near.sum())
    for scores, near in per_level:
        score_total = score_total + focal_loss(scores, near.float(), positives)
    box_total = box_total / max(positives, 1)
    return score_total + box_total, {"score": float(score_total.detach()), "rbox": float(box_total.detach())}
