"""Special ellipsoids (paper 002, eqs. 1-2): |x - x0|^l / a^l + |y - y0|^l / b^l + |z - z0|^l / c^l < 1.

With a large power l the shape approaches the box of half extents (a, b, c), so a few of them wrap a
gripper's links, the palm, a support region or the table. The paper prints the z term with power 2; the
text says every term has power l (a cuboid needs it), and that is what is implemented.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

DEFAULT_POWER = 10.0


@dataclass(frozen=True)
class SpecialEllipsoids:
    """n special ellipsoids in one frame: offsets (n, 3), semi-axes (n, 3), rotations (n, 3, 3) whose
    columns are each ellipsoid's axes."""

    offsets: np.ndarray
    semi_axes: np.ndarray
    rotations: np.ndarray

    def __post_init__(self) -> None:
        offsets = np.asarray(self.offsets, dtype=float).reshape(-1, 3)
        semi = np.asarray(self.semi_axes, dtype=float).reshape(-1, 3)
        rotations = np.asarray(self.rotations, dtype=float).reshape(-1, 3, 3)
        if not (len(offsets) == len(semi) == len(rotations)) or np.any(semi <= 0):
            raise ValueError("special ellipsoids need matching offsets, positive semi-axes and rotations")
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "semi_axes", semi)
        object.__setattr__(self, "rotations", rotations)

    def __len__(self) -> int:
        return len(self.offsets)

    @classmethod
    def axis_aligned(cls, offsets: npt.ArrayLike, semi_axes: npt.ArrayLike) -> SpecialEllipsoids:
        centres = np.asarray(offsets, dtype=float).reshape(-1, 3)
        return cls(
            centres, np.asarray(semi_axes, dtype=float), np.repeat(np.eye(3)[None], len(centres), axis=0)
        )

    def values(self, points: np.ndarray, power: float = DEFAULT_POWER) -> np.ndarray:
        """EvalSE for every ellipsoid and point: (n, m); below 1 inside, 1 on the surface."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        local = np.einsum("nij,nmi->nmj", self.rotations, points[None] - self.offsets[:, None])
        return np.sum(np.abs(local / self.semi_axes[:, None]) ** power, axis=2)

    def inside(self, points: np.ndarray, power: float = DEFAULT_POWER) -> np.ndarray:
        """(n, m) bool: point j inside ellipsoid i."""
        return self.values(points, power) < 1.0

    def surface_points(self, count: int = 400, power: float = DEFAULT_POWER) -> np.ndarray:
        """Points (n, count, 3) on each surface: evenly spread directions from each centre, scaled to
        where the power-l sum reaches 1 (for pictures)."""
        index = np.arange(count) + 0.5
        polar = np.arccos(1 - 2 * index / count)
        azimuth = np.pi * (1 + 5**0.5) * index
        directions = np.column_stack(
            [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)]
        )
        scaled = np.abs(directions[None] / self.semi_axes[:, None]) ** power
        local = directions[None] * scaled.sum(axis=2, keepdims=True) ** (-1.0 / power)
        return np.einsum("nij,nkj->nki", self.rotations, local) + self.offsets[:, None]

    def transformed(self, transform: np.ndarray) -> SpecialEllipsoids:
        """The same ellipsoids after a rigid motion (4x4) of their frame."""
        rotation, translation = transform[:3, :3], transform[:3, 3]
        return SpecialEllipsoids(
            self.offsets @ rotation.T + translation,
            self.semi_axes,
            np.einsum("ij,njk->nik", rotation, self.rotations),
        )


def enclosing(
    points: np.ndarray, rotation: np.ndarray | None = None, power: float = DEFAULT_POWER
) -> SpecialEllipsoids:
    """The smallest special ellipsoid with the given axes (default: the frame's) around `points`: the
    points' box in those axes, its semi-axes grown by one common factor until every point is inside."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    rotation = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
    local = points @ rotation
    low, high = local.min(axis=0), local.max(axis=0)
    centre = (low + high) / 2
    half = np.maximum((high - low) / 2, 1e-4)
    worst = np.max(np.sum(np.abs((local - centre) / half) ** power, axis=1))
    scale = max(1.0, float(worst)) ** (1.0 / power) * (1 + 1e-9)
    return SpecialEllipsoids(rotation @ centre, half * scale, rotation[None])
