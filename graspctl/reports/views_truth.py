"""Ground truth for three-view sets that publish no labels (the spheres paper's real captures): each set
registered from its own poses (or read from a `register-views` output folder), its object kept at full
resolution and its table plane, as ground truth of kind "points". It is the measured surface alone,
never the planner's model of it: the planner searched 500 of these points, and grasps are checked
against all of them (about one per 2 mm) and the table. The object's underside, which no camera saw, is
not in it (`points_partial`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.errors import CaptureFailure
from graspctl.io.dataset import GroundTruth
from graspctl.io.registration_json import FILE as REGISTRATION_FILE
from graspctl.io.threeview import find_sets

SCENARIO = "three-view"


def holds_view_sets(path: str | Path) -> bool:
    """Whether `path` is a folder of three-view sets (`NAME_0.pcd`.. with `NAME_tf.txt`) or of
    `register-views` outputs."""
    path = Path(path)
    if not path.is_dir():
        return False
    return (
        bool(find_sets(path))
        or (path / REGISTRATION_FILE).exists()
        or any(path.glob(f"*/{REGISTRATION_FILE}"))
    )


def view_set_truth(path: str | Path) -> tuple[dict[str, GroundTruth], list[str]]:
    """Ground truth by capture id (each set's reference view, as the spheres planner names its plans)
    for every set that registers, and a note for each that does not."""
    from graspctl.pipeline.spheres.planner import object_clouds

    truth, notes = {}, []
    for cloud in object_clouds(path):
        if isinstance(cloud, CaptureFailure):
            notes.append(
                f"{path}: set {cloud.capture_id} gives no ground truth ({cloud.error.problem}); not scored"
            )
            continue
        points = cloud.dense_points if cloud.dense_points is not None else cloud.points
        label = ObjectLabel(
            object_id=cloud.name,
            class_name=cloud.name,
            pose=np.eye(4),
            points=np.asarray(points, dtype=float),
            points_partial=True,
        )
        plane = None if cloud.table_plane is None else np.asarray(cloud.table_plane, dtype=float)
        capture = cloud.reference_id or cloud.name
        truth[capture] = GroundTruth(capture, SceneLabels([label], table_plane=plane), None)
    return truth, notes
