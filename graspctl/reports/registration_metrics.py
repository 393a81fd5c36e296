"""Registration results against labels: rotation and translation error of every view's pose in the
reference view, and the mean distance of the object cloud to the labelled mesh."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspctl.core.transforms import invert
from graspctl.io.jsonfile import read_json_object
from graspctl.io.mesh_files import read_mesh_ply
from graspctl.io.pointcloud_files import read_ply
from graspctl.io.registration_json import SCHEMA


@dataclass
class ViewError:
    result: str
    view: str
    reference: bool
    rotation_deg: float
    translation_m: float


@dataclass
class RegistrationScore:
    result: str
    views: list[ViewError]
    cloud_to_mesh_m: float | None
    time_s: float | None


def score_registration(path: Path, truth: dict, mesh_root: Path | None) -> RegistrationScore | None:
    """None when the views of the result have no labels (then the result is not scored)."""
    data = read_json_object(path, SCHEMA)
    ids = [v["id"] for v in data["views"]]
    if not all(i in truth for i in ids):
        return None
    reference = data["reference_view"]
    # one labelled object seen from every view: its poses give the true camera motion
    pose = [truth[i].labels.objects[0].pose for i in ids]
    errors = []
    for k, view in enumerate(data["views"]):
        true = pose[reference] @ invert(pose[k])  # view k into the reference view
        error = invert(true) @ np.asarray(view["T_ref_view"])
        angle = np.degrees(np.arccos(np.clip((np.trace(error[:3, :3]) - 1) / 2, -1, 1)))
        errors.append(
            ViewError(
                str(path.parent),
                view["id"],
                k == reference,
                float(angle),
                float(np.linalg.norm(error[:3, 3])),
            )
        )
    distance = None
    label = truth[ids[reference]].labels.objects[0]
    if mesh_root is not None and label.mesh:
        import open3d as o3d

        vertices, triangles = read_mesh_ply(mesh_root / label.mesh)
        scene = o3d.t.geometry.RaycastingScene()
        moved = vertices @ label.pose[:3, :3].T + label.pose[:3, 3]
        scene.add_triangles(moved.astype(np.float32), triangles.astype(np.uint32))
        cloud = read_ply(path.parent / data["clouds"]["object"][0])
        distance = float(
            scene.compute_distance(o3d.core.Tensor(cloud.points.astype(np.float32))).numpy().mean()
        )
    return RegistrationScore(str(path.parent), errors, distance, data.get("timing_s", {}).get("total"))
