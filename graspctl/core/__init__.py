"""Core data model shared by every stage (see DESIGN.md, "Data model")."""

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.cuboid import Cuboid
from graspctl.core.detection import Detection
from graspctl.core.grasp import Grasp, GraspPlan
from graspctl.core.labels import ObjectLabel, PlanarPatch, SceneLabels
from graspctl.core.pointcloud import PointCloud

__all__ = [
    "CameraIntrinsics",
    "Capture",
    "Cuboid",
    "Detection",
    "Grasp",
    "GraspPlan",
    "ObjectLabel",
    "PlanarPatch",
    "PointCloud",
    "SceneLabels",
]
