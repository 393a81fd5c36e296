"""A voxel grid in the gripper frame that tells, for any point, which workspace spheres and support
regions hold it: bit 10 f + s for sphere s of finger f, bit 10 F + r for support region r. The metrics
of millions of candidates then cost one lookup per object point (2.5 mm voxels: a point within half a
voxel of a sphere's or region's surface may be counted on the wrong side)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspctl.pipeline.spheres.hand_model import HandModel

VOXEL_M = 0.0025
SPHERE_BITS = 10  # one per workspace sphere of a finger (n_sp <= 10)
POPCOUNT = np.array([bin(v).count("1") for v in range(1 << SPHERE_BITS)], dtype=np.int64)


@dataclass(frozen=True)
class MetricGrid:
    origin: np.ndarray
    shape: tuple[int, int, int]
    masks: np.ndarray  # (X * Y * Z,) int64
    fingers: int
    regions: int

    def lookup(self, points: np.ndarray, shifts: np.ndarray) -> np.ndarray:
        """The masks (N, M) of points (M, 3) moved by -shifts (N, 3), in the gripper frame; 0 off the grid.

        Indices are taken as unsigned, so one comparison per axis rejects both sides of the grid."""
        scale = np.float32(1.0 / VOXEL_M)
        base = ((points - self.origin) * scale).astype(np.float32)
        index = (
            np.floor(base[None] - (shifts * scale).astype(np.float32)[:, None])
            .astype(np.int64)
            .view(np.uint64)
        )
        nx, ny, nz = (np.uint64(v) for v in self.shape)
        x, y, z = index[..., 0], index[..., 1], index[..., 2]
        inside = (x < nx) & (y < ny) & (z < nz)
        flat = np.where(inside, (x * ny + y) * nz + z, np.uint64(0))
        return np.where(inside, self.masks[flat], 0)

    def counts(self, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """From candidates' point masks (N, M): n_o^f and n_sp^f (N, F), and points per support region
        (N, R)."""
        on_finger, spheres = [], []
        for finger in range(self.fingers):
            bits = (masks >> (SPHERE_BITS * finger)) & ((1 << SPHERE_BITS) - 1)
            on_finger.append(np.count_nonzero(bits, axis=1))
            spheres.append(POPCOUNT[np.bitwise_or.reduce(bits, axis=1)])
        base = SPHERE_BITS * self.fingers
        regions = [np.count_nonzero(masks & (np.int64(1) << (base + r)), axis=1) for r in range(self.regions)]
        return np.stack(on_finger, axis=1), np.stack(spheres, axis=1), np.stack(regions, axis=1)


def build_metric_grid(model: HandModel, power: float) -> MetricGrid:
    fingers, count = model.sphere_centres.shape[:2]
    if count > SPHERE_BITS or SPHERE_BITS * fingers + len(model.support) > 63:
        raise ValueError("too many workspace spheres or support regions for one 64-bit mask")
    low = np.minimum(
        (model.sphere_centres - model.sphere_radii[..., None]).reshape(-1, 3).min(axis=0),
        (model.support.offsets - model.support.semi_axes).min(axis=0),
    )
    high = np.maximum(
        (model.sphere_centres + model.sphere_radii[..., None]).reshape(-1, 3).max(axis=0),
        (model.support.offsets + model.support.semi_axes).max(axis=0),
    )
    shape = tuple(int(v) for v in np.ceil((high - low) / VOXEL_M) + 1)
    centres = low + (np.indices(shape).reshape(3, -1).T + 0.5) * VOXEL_M
    masks = np.zeros(len(centres), np.int64)
    for finger in range(fingers):
        for sphere in range(count):
            d2 = np.sum((centres - model.sphere_centres[finger, sphere]) ** 2, axis=1)
            masks[d2 < model.sphere_radii[finger, sphere] ** 2] |= np.int64(1) << (
                SPHERE_BITS * finger + sphere
            )
    inside = model.support.inside(centres, power)
    for region in range(len(model.support)):
        masks[inside[region]] |= np.int64(1) << (SPHERE_BITS * fingers + region)
    return MetricGrid(low, shape, masks, fingers, len(model.support))
