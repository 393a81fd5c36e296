"""The grasp metrics of paper 002 (eqs. 3-7), for many candidate poses at once.

Every input is expressed in the gripper frame of each candidate; the first finger is the thumb (the
Franka gripper's "thumb" is its first finger). The weights and the limiting factor are the paper's
Table I by default and can all be changed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MetricWeights:
    lambdas: tuple[float, float, float, float] = (1000.0, 1.0, 1000.0, 2000.0)  # Table I, both grippers
    delta1: float = 1e-5


def centroid_metric(distances: np.ndarray, weights: MetricWeights = MetricWeights()) -> np.ndarray:
    """Eq. (3): psi1 = 1 / (d_oc + delta1), d_oc from the object centroid to the workspace centroid."""
    return 1.0 / (np.asarray(distances, dtype=float) + weights.delta1)


def points_in_spheres(
    centres: np.ndarray, radii: np.ndarray, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For candidates' object points (N, M, 3) and the fingers' workspace spheres (F, S, 3) / (F, S):
    n_o^f, the object points inside any sphere of finger f, and n_sp^f, the spheres of f holding at least
    one point; both (N, F). NaN points (padding) are never inside."""
    offsets = points[:, None, None, :, :] - centres[None, :, :, None, :]  # (N, F, S, M, 3)
    inside = np.einsum("nfsmk,nfsmk->nfsm", offsets, offsets) < (radii[None, :, :, None] ** 2)
    return inside.any(axis=2).sum(axis=2), inside.any(axis=3).sum(axis=2)


def sphere_metric(points_per_finger: np.ndarray, active_spheres: np.ndarray) -> np.ndarray:
    """Eq. (4): psi2 = sum over fingers of n_o^f * n_sp^f."""
    return np.sum(np.asarray(points_per_finger) * np.asarray(active_spheres), axis=-1).astype(float)


def support_metric(points_per_region: np.ndarray) -> np.ndarray:
    """Eq. (5) with Algorithm 1: psi3 = sum of the points in each support region + xi, xi = i^i for the i
    regions that hold any point (no region touched: no reward)."""
    counts = np.asarray(points_per_region)
    touched = (counts > 0).sum(axis=-1)
    xi = np.where(touched > 0, np.power(touched.astype(float), touched), 0.0)
    return counts.sum(axis=-1) + xi


def encapsulation_metric(
    object_centroids: np.ndarray, finger_centroids: np.ndarray, axes: np.ndarray | None = None
) -> np.ndarray:
    """Eq. (6): 1 when the object centroid lies between the thumb's workspace centroid and every other
    finger's along z (cond 1), 2 when it also lies no further out along x than any of them (cond 2,
    towards the palm), else 0. `finger_centroids` (F, 3), thumb first; `axes` (columns x, y, z) the
    gripper's opposition axes (`HandModel.opposition_axes`), the gripper frame itself by default. The
    paper's cond 2 compares a z with an x for the middle finger; x throughout is meant."""
    axes = np.eye(3) if axes is None else axes
    centroid = np.asarray(object_centroids, dtype=float).reshape(-1, 3) @ axes
    fingers = np.asarray(finger_centroids, dtype=float) @ axes
    thumb, others = fingers[0], fingers[1:]
    between = (centroid[:, 2] > thumb[2]) & np.all(centroid[:, None, 2] < others[None, :, 2], axis=1)
    palm = np.all(centroid[:, None, 0] <= fingers[None, :, 0], axis=1)
    return np.where(between & palm, 2.0, np.where(between, 1.0, 0.0))


def total_metric(psi: np.ndarray, weights: MetricWeights = MetricWeights()) -> np.ndarray:
    """Eq. (7): psi = sum of lambda_i psi_i, for psi (N, 4)."""
    return np.asarray(psi, dtype=float) @ np.asarray(weights.lambdas, dtype=float)
