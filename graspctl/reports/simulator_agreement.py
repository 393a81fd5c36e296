"""How far graspctl's simulation agrees with another simulator's grasp labels: ACRONYM's Panda grasps,
labelled by NVIDIA FleX, run through `grippers.simulation.shake` on the same mesh, mass and friction.

ACRONYM's gripper frame closes its fingers along x; the Panda's `panda_hand` frame, which graspctl
poses, closes them along y, with the same origin and approach (z): a grasp's pose in graspctl is
ACRONYM's turned a quarter about z (`ACRONYM_TO_HAND`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspctl.grippers.closing import closing_model
from graspctl.grippers.registry import load_gripper
from graspctl.grippers.simulation import ShakeOptions, SimObject, shake
from graspctl.io.datasets.acronym import AcronymGrasps, read_acronym
from graspctl.io.mesh_files import read_mesh
from graspctl.pipeline.workers import forked_pool
from graspctl.reports.physical_scene import convex_parts

ACRONYM_TO_HAND = np.array(
    [[0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]]
)


@dataclass
class Agreement:
    """Our verdicts against the labels: accuracy, balanced accuracy (the mean of the two classes'
    recalls), the confusion counts and one row per grasp."""

    n: int
    accuracy: float
    balanced_accuracy: float
    confusion: dict[str, int]
    rows: list[dict[str, Any]] = field(default_factory=list)


_JOB: dict[str, Any] = {}  # what the worker processes share: the grasps and the object


def acronym_agreement(
    path: str | Path, indices: list[int] | None = None, jobs: int = 1, options: ShakeOptions | None = None
) -> Agreement:
    """Run the file's grasps (or those at `indices`) through the shake test and compare."""
    grasps = read_acronym(path)
    vertices, triangles = read_mesh(grasps.mesh)
    vertices = vertices * grasps.scale
    obj = SimObject("object", convex_parts(vertices, triangles), np.eye(4), grasps.mass_kg, grasps.friction)
    chosen = list(range(len(grasps.transforms))) if indices is None else list(indices)
    _JOB.update(grasps=grasps, object=obj, options=options or ShakeOptions())
    if jobs > 1 and len(chosen) > 1:
        with forked_pool(jobs) as pool:
            rows = list(pool.map(_one, chosen, chunksize=8))
    else:
        rows = [_one(k) for k in chosen]
    return agreement(rows)


def _one(index: int) -> dict[str, Any]:
    grasps: AcronymGrasps = _JOB["grasps"]
    model = closing_model(load_gripper(grasps.gripper))
    end = shake(model, grasps.transforms[index] @ ACRONYM_TO_HAND, _JOB["object"], _JOB["options"])
    return {
        "grasp": index,
        "label": bool(grasps.success[index]),
        "ours": end.held,
        "phase": end.phase,
        "cause": end.cause,
        "slip_m": end.slip_m,
    }


def agreement(rows: list[dict[str, Any]]) -> Agreement:
    """The agreement of rows with `label` and `ours` (bool) verdicts."""
    label = np.array([r["label"] for r in rows], dtype=bool)
    ours = np.array([r["ours"] for r in rows], dtype=bool)
    confusion = {
        "both_succeed": int((label & ours).sum()),
        "both_fail": int((~label & ~ours).sum()),
        "label_succeeds_ours_fails": int((label & ~ours).sum()),
        "label_fails_ours_succeeds": int((~label & ours).sum()),
    }
    recalls = [float(np.mean(ours[label] == label[label])) if label.any() else float("nan")]
    recalls.append(float(np.mean(ours[~label] == label[~label])) if (~label).any() else float("nan"))
    return Agreement(
        len(rows),
        float(np.mean(label == ours)) if rows else float("nan"),
        float(np.mean(recalls)),
        confusion,
        rows,
    )
