"""Registration output folders: merged object and table clouds (PLY and PCD) and `registration.json`
(`graspctl.registration/1`: per-view poses in the reference view, fitness and inlier RMSE per view pair
before and after refinement, the table plane, point counts, timings and warnings)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from graspctl.core.registration import RegistrationResult
from graspctl.io.atomic import output_folder, write_text_atomic
from graspctl.io.pointcloud_files import write_pcd, write_ply

SCHEMA = "graspctl.registration/1"
FILE = "registration.json"


def write_registration(
    folder: str | Path, result: RegistrationResult, view_ids: list[str], source: str
) -> Path:
    folder = Path(folder)
    output_folder(folder)
    for name, cloud in (("object", result.object_cloud), ("table", result.table_cloud)):
        write_ply(folder / f"{name}.ply", cloud)
        write_pcd(folder / f"{name}.pcd", cloud)
    clouds = {"object": ["object.ply", "object.pcd"], "table": ["table.ply", "table.pcd"]}
    if result.object_dense is not None:
        write_ply(folder / "object_dense.ply", result.object_dense)
        clouds["object_dense"] = ["object_dense.ply"]
    data = {
        "schema": SCHEMA,
        "name": result.name,
        "source": source,
        "reference_view": result.reference,
        "initial_alignment": result.initial_from,
        "reconciled_by": result.reconciled_by,
        "views": [
            {"id": view_id, "T_ref_view": np.asarray(pose).tolist()}
            for view_id, pose in zip(view_ids, result.T_ref_view, strict=True)
        ],
        "edges": [
            {
                "source": e.source,
                "target": e.target,
                "fitness_initial": e.initial_fitness,
                "inlier_rmse_initial_m": e.initial_rmse_m,
                "fitness": e.fitness,
                "inlier_rmse_m": e.inlier_rmse_m,
            }
            for e in result.edges
        ],
        "table_plane": np.asarray(result.table_plane).tolist(),
        "points": {"object": len(result.object_cloud), "table": len(result.table_cloud)},
        "clouds": clouds,
        "timing_s": result.timing_s,
        "warnings": result.warnings,
    }
    path = folder / FILE
    write_text_atomic(path, json.dumps(data, indent=1) + "\n")
    return path
