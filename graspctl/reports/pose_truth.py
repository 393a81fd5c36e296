"""Ground truth given as poses alone: a dataset that labels where its objects are but does not ship
their models (a GraspNet-1Billion frame without the object meshes) cannot tell whether fingers close on
an object or a cup seals. What it can tell, and all that is claimed here: whether a grasp is aimed at a
labelled object (its centre within `NEAR_M` of an object's origin) and stays inside the dataset's
workspace mask. Rows scored this way say `ground_truth: pose`, and their verdicts say that contact was
not checked, so they are never read as mesh or points results."""

from __future__ import annotations

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.grasp import Grasp
from graspctl.io.dataset import GroundTruth
from graspctl.reports.grasp_checks import Verdict

NEAR_M = 0.08  # a grasp centre this close to a labelled object's origin is aimed at that object
NOT_CHECKED = "poses only: contact not checked"


def check_by_pose(grasp: Grasp, ground: GroundTruth, near_m: float = NEAR_M) -> Verdict:
    """Whether the grasp's centre lies inside the workspace mask (when the dataset has one) and within
    `near_m` of a labelled object's origin; the target is the nearest object."""
    objects = ground.labels.objects
    if not objects:
        return Verdict(False, "no labelled object")
    mask, intrinsics = ground.workspace_mask, ground.intrinsics
    if mask is not None and intrinsics is not None and not inside_mask(grasp.position, mask, intrinsics):
        return Verdict(False, f"outside the workspace mask ({NOT_CHECKED})")
    origins = np.array([np.asarray(o.pose, dtype=float)[:3, 3] for o in objects])
    distance = np.linalg.norm(origins - np.asarray(grasp.position, dtype=float), axis=1)
    nearest = int(np.argmin(distance))
    name = objects[nearest].object_id
    reason = f"{distance[nearest] * 100:.1f} cm from {name}'s origin ({NOT_CHECKED})"
    if distance[nearest] > near_m:
        return Verdict(False, reason)
    return Verdict(True, reason, name)


def inside_mask(point: np.ndarray, mask: np.ndarray, intrinsics: CameraIntrinsics) -> bool:
    """Whether the camera-frame `point` (3,) projects onto a true pixel of `mask` (h, w) bool; a point
    behind the camera or outside the image is not inside."""
    point = np.asarray(point, dtype=float).reshape(1, 3)
    if point[0, 2] <= 0:
        return False
    pixel = np.floor(intrinsics.project(point)).astype(int)
    if not intrinsics.in_image(pixel)[0] or mask.shape != (intrinsics.height, intrinsics.width):
        return False
    return bool(mask[pixel[0, 1], pixel[0, 0]])
