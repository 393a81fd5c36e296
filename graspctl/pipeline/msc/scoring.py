"""Whether a multi-cup grasp holds its object (stability) and leaves the others alone (safety), as the
heuristic planner that labels the multi-cup paper's training data judges them."""

from __future__ import annotations

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.physics import GRAVITY_M_S2
from graspctl.pipeline.msc.cups import CupLayout
from graspctl.pipeline.msc.homography import SurfaceView


def stability(
    active: np.ndarray,
    cup_offsets: np.ndarray,
    layout: CupLayout,
    com_offset: np.ndarray,
    mass_kg: float,
    margin: float,
) -> np.ndarray:
    """Per candidate (N,): the active cups' pull against the weight (a share of `margin` times the
    weight, capped at 1) times how much of the torque the weight makes about the cups' centroid the
    cups can resist. Each active cup resists with its force on a lever of its rim plus its distance
    from that centroid; `com_offset` is the centre of mass projected onto the surface (2,)."""
    weight = mass_kg * GRAVITY_M_S2
    count = active.sum(axis=1)
    force = count * layout.force_n
    force_share = np.minimum(1.0, force / (margin * weight))
    safe_count = np.maximum(count, 1)[:, None]
    centroid = (cup_offsets * active[..., None]).sum(axis=1) / safe_count
    lever = np.linalg.norm(com_offset[None] - centroid, axis=1)
    spread = np.linalg.norm(cup_offsets - centroid[:, None], axis=2)
    holding = (layout.force_n * (layout.radius + spread) * active).sum(axis=1)
    torque_share = np.clip(1.0 - weight * lever / np.maximum(holding, 1e-9), 0.0, 1.0)
    return np.where(count > 0, force_share * torque_share, 0.0)


def hand_clear(
    view: SurfaceView,
    centres: np.ndarray,
    thetas: np.ndarray,
    layout: CupLayout,
    grid: np.ndarray,
    intrinsics: CameraIntrinsics,
    stride: int,
    clearance_m: float,
    samples_per_side: int = 7,
) -> np.ndarray:
    """Per candidate (N,): no measured point under the hand's outline stands more than `clearance_m`
    above the surface (towards the gripper); such a point is something the hand would hit."""
    half = np.asarray(layout.outline) / 2
    a, b = np.meshgrid(*(np.linspace(-h, h, samples_per_side) for h in half))
    outline = np.column_stack([a.ravel(), b.ravel()])
    c, s = np.cos(thetas)[:, None], np.sin(thetas)[:, None]
    offsets = np.stack([c * outline[:, 0] - s * outline[:, 1], s * outline[:, 0] + c * outline[:, 1]], -1)
    offsets = offsets + centres[:, None, :]
    points = view.point(offsets.reshape(-1, 2))
    pixels = intrinsics.project(points) / stride
    cols = np.round(pixels[:, 0]).astype(np.int64)
    rows = np.round(pixels[:, 1]).astype(np.int64)
    inside = (cols >= 0) & (cols < grid.shape[1]) & (rows >= 0) & (rows < grid.shape[0])
    height = np.zeros(len(points))
    measured = grid[rows[inside], cols[inside]]
    # a measured point on the outline's line of sight but nearer the gripper stands above the surface
    height[inside] = np.nan_to_num((points[inside] - measured) @ view.approach, nan=0.0)
    return np.asarray((height.reshape(len(centres), -1) <= clearance_m).all(axis=1))
