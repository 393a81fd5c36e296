"""Intersection over union of rotated boxes (u, v, w, h, theta), differentiable in torch: the
intersection polygon is built from the corners of each box inside the other and the crossings of
their edges, ordered by angle about its centroid, and measured by the shoelace formula."""

from __future__ import annotations

import torch


def box_corners(boxes: torch.Tensor) -> torch.Tensor:
    """Corners (N, 4, 2), counter-clockwise, of boxes (N, 5)."""
    u, v, w, h, theta = boxes.unbind(-1)
    c, s = torch.cos(theta), torch.sin(theta)
    signs = torch.tensor([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]], dtype=boxes.dtype)
    dx = signs[:, 0] * w[:, None]
    dy = signs[:, 1] * h[:, None]
    x = u[:, None] + c[:, None] * dx - s[:, None] * dy
    y = v[:, None] + s[:, None] * dx + c[:, None] * dy
    return torch.stack([x, y], dim=-1)


def _inside(points: torch.Tensor, corners: torch.Tensor) -> torch.Tensor:
    """Which points (N, P, 2) lie inside the convex quadrilaterals (N, 4, 2) (on the edge counts)."""
    edges = corners.roll(-1, dims=1) - corners  # (N, 4, 2)
    rel = points[:, :, None, :] - corners[:, None, :, :]  # (N, P, 4, 2)
    cross = edges[:, None, :, 0] * rel[..., 1] - edges[:, None, :, 1] * rel[..., 0]
    return (cross >= -1e-6).all(dim=-1) | (cross <= 1e-6).all(dim=-1)


def _crossings(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Crossing points (N, 16, 2) of every edge of a with every edge of b, and which exist."""
    p, r = a[:, :, None, :], (a.roll(-1, dims=1) - a)[:, :, None, :]
    q, s = b[:, None, :, :], (b.roll(-1, dims=1) - b)[:, None, :, :]
    denominator = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    qp = q - p
    t = (qp[..., 0] * s[..., 1] - qp[..., 1] * s[..., 0]) / (denominator + 1e-12)
    k = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / (denominator + 1e-12)
    exists = (denominator.abs() > 1e-9) & (t >= 0) & (t <= 1) & (k >= 0) & (k <= 1)
    points = p + t[..., None] * r
    return points.reshape(len(a), 16, 2), exists.reshape(len(a), 16)


def rotated_iou(first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """IoU (N,) of pairs of rotated boxes (N, 5)."""
    a, b = box_corners(first), box_corners(second)
    crossing, crossing_ok = _crossings(a, b)
    points = torch.cat([a, b, crossing], dim=1)  # (N, 24, 2)
    valid = torch.cat([_inside(a, b), _inside(b, a), crossing_ok], dim=1)
    count = valid.sum(dim=1, keepdim=True).clamp(min=1)
    centroid = (points * valid[..., None]).sum(dim=1, keepdim=True) / count[..., None]
    rel = points - centroid
    angle = torch.atan2(rel[..., 1], rel[..., 0])
    angle = torch.where(valid, angle, torch.full_like(angle, 10.0))
    order = angle.argsort(dim=1)
    ordered = torch.gather(rel, 1, order[..., None].expand(-1, -1, 2))
    ordered_valid = torch.gather(valid, 1, order)
    # invalid points repeat the first one: they add no area
    ordered = torch.where(ordered_valid[..., None], ordered, ordered[:, :1])
    following = ordered.roll(-1, dims=1)
    cross = ordered[..., 0] * following[..., 1] - ordered[..., 1] * following[..., 0]
    intersection = 0.5 * cross.sum(dim=1).abs() * (valid.sum(dim=1) >= 3)
    area_a = first[:, 2] * first[:, 3]
    area_b = second[:, 2] * second[:, 3]
    return intersection / (area_a + area_b - intersection + 1e-9)


def rotated_iou_loss(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """1 - RIoU, plus the squared centre distance over the squared diagonal of the target box (as in
    DIoU) so that boxes that do not overlap yet still pull together; mean over pairs."""
    iou = rotated_iou(predicted, target)
    distance = ((predicted[:, :2] - target[:, :2]) ** 2).sum(dim=1)
    diagonal = (target[:, 2] ** 2 + target[:, 3] ** 2).clamp(min=1e-9)
    return (1 - iou + distance / diagonal).mean()
