"""Checks on the CAD model at its detected pose (Fig. 2: grasps "refined using the available CAD
models"). Two-finger: close the fingertips on the model, find where they really touch, and keep the
grasp only when the fingertips get down without touching the model and the contacts are antipodal
within the friction cone. Suction: the cup's rim must lie on the model's surface all round."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

PAD_GRID = 5


@dataclass
class CadContacts:
    ok: np.ndarray  # (N,) bool
    contacts: np.ndarray  # (N, 2, 3): the +binormal finger's contact first
    centres: np.ndarray  # (N, 3) midpoints of the contacts
    openings: np.ndarray  # (N,) contact distance


def close_on_model(
    scene: Any,
    pose: np.ndarray,
    centres: np.ndarray,
    rotations: np.ndarray,
    open_widths: np.ndarray,
    fingertip_size_m: tuple[float, float],
    friction: float,
    descent_m: float = 0.3,
) -> CadContacts:
    """Fingertip pads (length x length, thickness along the binormal) start `open_widths` / 2 either
    side of `centres`; the model is a ray-casting scene in its own frame, `pose` model-to-camera."""
    import open3d as o3d

    n = len(centres)
    length, thickness = fingertip_size_m
    rotation, translation = pose[:3, :3], pose[:3, 3]
    to_model = (lambda p: (p - translation) @ rotation), (lambda d: d @ rotation)
    axis, binormal, approach = rotations[:, :, 0], rotations[:, :, 1], rotations[:, :, 2]
    grid = np.linspace(-0.5, 0.5, PAD_GRID)
    ga, gh = (g.ravel() for g in np.meshgrid(grid * length, grid * length))
    ok = np.ones(n, bool)
    contacts = np.zeros((n, 2, 3))
    cone = np.arctan(friction)
    inward_normals = np.zeros((n, 2, 3))
    for index, side in enumerate((1.0, -1.0)):
        inner = centres + side * (open_widths / 2)[:, None] * binormal
        # on the way down: the fingertip footprint swept along the approach must miss the model
        bottom = inner + side * thickness / 2 * binormal + length / 2 * approach
        footprint = (
            bottom[:, None]
            + ga[None, :, None] * axis[:, None]
            + (gh / length * thickness)[None, :, None] * binormal[:, None]
        )
        start = footprint - descent_m * approach[:, None]
        t_down = _cast(o3d, scene, to_model, start, np.repeat(approach[:, None], len(ga), axis=1))
        ok &= ~np.any(t_down < descent_m, axis=1)
        # closing: pads move towards the centre until they first touch the model
        pads = inner[:, None] + ga[None, :, None] * axis[:, None] + gh[None, :, None] * approach[:, None]
        direction = np.repeat((-side * binormal)[:, None], len(ga), axis=1)
        t, normals = _cast(o3d, scene, to_model, pads, direction, with_normals=True)
        t[t > open_widths[:, None]] = np.inf
        first = t.min(axis=1)
        ok &= np.isfinite(first)
        touching = t <= first[:, None] + 0.001
        weights = touching / np.maximum(touching.sum(axis=1, keepdims=True), 1)
        hit_points = pads + direction * np.where(np.isfinite(t), t, 0.0)[..., None]
        contacts[:, index] = np.einsum("ns,nsk->nk", weights, hit_points)
        normal = np.einsum("ns,nsk->nk", weights, normals @ rotation.T)
        inward_normals[:, index] = -normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    line = contacts[:, 1] - contacts[:, 0]
    distance = np.linalg.norm(line, axis=1)
    unit = line / np.maximum(distance, 1e-12)[:, None]
    first_angle = np.arccos(np.clip(np.einsum("nk,nk->n", unit, inward_normals[:, 0]), -1, 1))
    second_angle = np.arccos(np.clip(np.einsum("nk,nk->n", -unit, inward_normals[:, 1]), -1, 1))
    ok &= (distance > 1e-4) & (first_angle <= cone) & (second_angle <= cone)
    return CadContacts(ok, contacts, contacts.mean(axis=1), distance)


def _cast(
    o3d: Any,
    scene: Any,
    to_model: tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]],
    origins: np.ndarray,
    directions: np.ndarray,
    with_normals: bool = False,
) -> Any:
    to_point, to_direction = to_model
    shape = origins.shape[:2]
    rays = np.concatenate([to_point(origins.reshape(-1, 3)), to_direction(directions.reshape(-1, 3))], axis=1)
    hits = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
    t = hits["t_hit"].numpy().astype(float).reshape(shape)
    if not with_normals:
        return t
    return t, hits["primitive_normals"].numpy().astype(float).reshape(*shape, 3)


def seal_on_model(
    scene: Any,
    pose: np.ndarray,
    centres: np.ndarray,
    rotations: np.ndarray,
    radius: float,
    max_gap_m: float,
    max_tilt_rad: float,
    ring_points: int = 16,
) -> np.ndarray:
    """Whether a cup of `radius` at each centre, tilting to the surface, seals on the model: every rim
    ray meets the model, the rim's points lie within `max_gap_m` of one plane, and the surface normal
    under the centre is within `max_tilt_rad` of the approach."""
    import open3d as o3d

    n = len(centres)
    if n == 0:
        return np.zeros(0, bool)
    rotation, translation = pose[:3, :3], pose[:3, 3]
    to_model = (lambda p: (p - translation) @ rotation), (lambda d: d @ rotation)
    axis, binormal, approach = rotations[:, :, 0], rotations[:, :, 1], rotations[:, :, 2]
    angles = np.arange(ring_points) * 2 * np.pi / ring_points
    offsets = np.concatenate([[[0.0, 0.0]], np.column_stack([np.cos(angles), np.sin(angles)]) * radius])
    points = (
        centres[:, None] + offsets[None, :, :1] * axis[:, None] + offsets[None, :, 1:] * binormal[:, None]
    )
    back = 0.05
    directions = np.repeat(approach[:, None], len(offsets), axis=1)
    t, normals = _cast(o3d, scene, to_model, points - back * directions, directions, with_normals=True)
    ok = np.all(np.isfinite(t) & (t < 2 * back), axis=1)
    rim = (
        points[:, 1:]
        + directions[:, 1:] * (np.where(np.isfinite(t[:, 1:]), t[:, 1:], back) - back)[..., None]
    )
    centred = rim - rim.mean(axis=1, keepdims=True)
    plane_normal = np.linalg.svd(centred, full_matrices=False)[2][:, -1]
    spread = np.ptp(np.einsum("nsk,nk->ns", centred, plane_normal), axis=1)
    surface_normal = normals[:, 0] @ rotation.T
    tilt = np.arccos(np.clip(np.einsum("nk,nk->n", surface_normal, -approach), -1, 1))
    return ok & (spread <= max_gap_m) & (tilt <= max_tilt_rad)
