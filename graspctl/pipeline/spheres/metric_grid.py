"""A voxel grid in the gripper frame that tells, for any point, which workspace spheres and support
regions hold it: in `masks` bit 10 f + s for sphere s of finger f, in `flags` bit f for any sphere of
finger f and bit F + r for support region r. The metrics of millions of candidates then cost one lookup
per object point (2.5 mm voxels: a point within half a voxel of a sphere's or region's surface may be
counted on the wrong side)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspctl.pipeline.spheres.hand_model import HandModel
from graspctl.pipeline.spheres.special_ellipsoid import SpecialEllipsoids

VOXEL_M = 0.0025
CHUNK = 64  # candidates per lookup: their (CHUNK, M) temporaries stay in the processor's cache
SPHERE_BITS = 10  # one per workspace sphere of a finger (n_sp <= 10)
POPCOUNT = np.array([bin(v).count("1") for v in range(1 << SPHERE_BITS)], dtype=np.int64)


@dataclass(frozen=True)
class MetricGrid:
    origin: np.ndarray
    shape: tuple[int, int, int]  # including an empty margin one voxel wide all round
    masks: np.ndarray  # (X * Y * Z,) int64
    flags: np.ndarray  # (X * Y * Z,) uint16: bit f in some sphere of finger f, bit F + r in region r
    fingers: int
    regions: int
    flag_bits: np.ndarray  # (2^(F + R), F + R) float: the bits of every flag value, as 0 or 1

    def voxels(self, points: np.ndarray, shifts: np.ndarray) -> np.ndarray:
        """Flat voxel indices (N, M) intp of points (M, 3) moved by -shifts (N, 3), in the gripper frame.
        A point off the grid is clamped into the grid's empty margin, so it counts for nothing.

        In float32 (flat indices stay far below 2^24, so they are exact), one axis at a time so that
        the (N, M) temporaries stay few; intp at the end, because numpy converts any other index type
        anew on every lookup and `counts` makes two."""
        scale = np.float32(1.0 / VOXEL_M)
        base = ((points - self.origin) * scale).astype(np.float32)
        moved = (shifts * scale).astype(np.float32)
        flat = np.zeros((len(shifts), len(points)), np.float32)
        strides = (self.shape[1] * self.shape[2], self.shape[2], 1)
        for axis, (size, stride) in enumerate(zip(self.shape, strides, strict=True)):
            index = base[None, :, axis] - moved[:, axis, None]
            np.floor(index, out=index)
            np.clip(index, 0, size - 1, out=index)
            index *= np.float32(stride)
            flat += index
        return flat.astype(np.intp)

    def tally(self, points: np.ndarray, shifts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`counts` for the candidates' shifts, CHUNK candidates at a time."""
        parts = [
            self.counts(self.voxels(points, shifts[s : s + CHUNK])) for s in range(0, len(shifts), CHUNK)
        ]
        a, b, c = (np.concatenate(part) for part in zip(*parts, strict=True))
        return a, b, c

    def counts(self, voxels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """From candidates' point voxels (N, M): n_o^f and n_sp^f (N, F), and points per support region
        (N, R). The points per finger and region count one flag bit each (a histogram of each
        candidate's flag values, times each value's bits); a finger's active spheres are the bits of
        its field in the union of the points' masks."""
        flags = self.flags[voxels]
        values = int(flags.max(initial=0)) + 1
        rows = np.arange(len(voxels))[:, None] * values
        histogram = np.bincount((rows + flags).ravel(), minlength=len(voxels) * values)
        per_bit = np.rint(histogram.reshape(len(voxels), values) @ self.flag_bits[:values]).astype(np.int64)
        touched = np.bitwise_or.reduce(self.masks[voxels], axis=1)
        fields = (touched[:, None] >> (SPHERE_BITS * np.arange(self.fingers))) & ((1 << SPHERE_BITS) - 1)
        return per_bit[:, : self.fingers], POPCOUNT[fields], per_bit[:, self.fingers :]


def build_metric_grid(model: HandModel, power: float) -> MetricGrid:
    fingers, count = model.sphere_centres.shape[:2]
    support = model.support
    regions = len(support)
    if count > SPHERE_BITS or SPHERE_BITS * fingers > 63 or fingers + regions > 16:
        raise ValueError("too many fingers, workspace spheres or support regions for the grid's bit masks")
    # each shape's axis-aligned bounding box: a sphere's centre +- radius, a region's box turned
    sphere_reach = np.repeat(model.sphere_radii[..., None], 3, axis=2).reshape(-1, 3)
    region_reach = np.einsum("nij,nj->ni", np.abs(support.rotations), support.semi_axes)
    centres = np.concatenate([model.sphere_centres.reshape(-1, 3), support.offsets])
    reach = np.concatenate([sphere_reach, region_reach])
    # one empty voxel beyond every shape's box on each side: the margin where off-grid points land
    low, high = (centres - reach).min(axis=0) - VOXEL_M, (centres + reach).max(axis=0) + VOXEL_M
    nx, ny, nz = (int(v) for v in np.ceil((high - low) / VOXEL_M) + 1)
    shape = (nx, ny, nz)
    masks = np.zeros(int(np.prod(shape)), np.int64)
    flags = np.zeros(len(masks), np.uint16)
    for shape_index, (centre, half) in enumerate(zip(centres, reach, strict=True)):
        # only the voxels of the shape's bounding box can hold its inside
        first = np.clip(np.floor((centre - half - low) / VOXEL_M).astype(int), 0, None)
        last = np.minimum(np.ceil((centre + half - low) / VOXEL_M).astype(int) + 1, shape)
        cells = np.stack(
            np.meshgrid(*(np.arange(a, b) for a, b in zip(first, last, strict=True)), indexing="ij"), -1
        ).reshape(-1, 3)
        points = low + (cells + 0.5) * VOXEL_M
        flat = np.ravel_multi_index(cells.T, shape)
        if shape_index < fingers * count:
            finger, sphere = divmod(shape_index, count)
            within = flat[np.sum((points - centre) ** 2, axis=1) < model.sphere_radii[finger, sphere] ** 2]
            masks[within] |= np.int64(1) << (SPHERE_BITS * finger + sphere)
            flags[within] |= np.uint16(1 << finger)
        else:
            region = shape_index - fingers * count
            one = SpecialEllipsoids(
                support.offsets[region], support.semi_axes[region], support.rotations[region]
            )
            flags[flat[one.inside(points, power)[0]]] |= np.uint16(1 << (fingers + region))
    flag_bits = ((np.arange(1 << (fingers + regions))[:, None] >> np.arange(fingers + regions)) & 1).astype(
        float
    )
    return MetricGrid(low, shape, masks, flags, fingers, regions, flag_bits)
