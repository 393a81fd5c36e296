"""Orientation samples for the search (paper 002): the paper's grid of equal steps about x, y and z, with
the repeats it contains removed, or as many rotations spread uniformly over SO(3)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def grid_rotations(steps_per_axis: int) -> np.ndarray:
    """R = Rz Ry Rx for every triple of angles k * 360 / steps (steps^3 triples), duplicates removed.

    The paper's 64 samples (90-degree steps) hold 24 distinct rotations, its 5832 (20-degree steps) 2916:
    different angle triples reach the same rotation (Rx(180) Ry(180) = Rz(180), ...)."""
    angles = np.arange(steps_per_axis) * 2 * np.pi / steps_per_axis
    triples = np.array(np.meshgrid(angles, angles, angles, indexing="ij")).reshape(3, -1).T
    matrices = Rotation.from_euler("ZYX", triples[:, ::-1]).as_matrix()  # intrinsic: Rz(c) Ry(b) Rx(a)
    _, first = np.unique(np.round(matrices.reshape(len(matrices), 9), 6), axis=0, return_index=True)
    return matrices[np.sort(first)]


def uniform_rotations(count: int, seed: int = 0) -> np.ndarray:
    """`count` rotations drawn uniformly over SO(3) (Haar measure), reproducibly."""
    return Rotation.random(count, random_state=np.random.default_rng(seed)).as_matrix()
