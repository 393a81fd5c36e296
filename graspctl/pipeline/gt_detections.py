"""Detections built from ground truth: a perfect detector, for isolating planner errors."""

from __future__ import annotations

import numpy as np

from graspctl.core.detection import Detection
from graspctl.core.labels import SceneLabels

MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".gltf", ".glb")


def detections_from_labels(labels: SceneLabels, instance_mask: np.ndarray | None = None) -> list[Detection]:
    """One detection per labelled object, with its labelled cuboid, pose, mesh, material and mask.

    A label whose model is a point file (YCB-Video's points.xyz) gives a cuboid-only detection."""
    detections = []
    for obj in labels.objects:
        if obj.cuboid is None:
            raise ValueError(f"object {obj.object_id} has no cuboid in its labels")
        mask = None
        if instance_mask is not None and obj.instance_id is not None:
            mask = instance_mask == obj.instance_id
        mesh = obj.mesh if obj.mesh and obj.mesh.lower().endswith(MESH_SUFFIXES) else None
        detections.append(
            Detection(obj.object_id, obj.class_name, obj.cuboid, obj.metallic, obj.pose, mesh, mask)
        )
    return detections
