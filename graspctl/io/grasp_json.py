"""Reader and writer for grasp files (`graspctl.grasps/1`), with validation against the contract."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from graspctl.core.grasp import MODALITIES, STATUSES, Grasp, GraspPlan
from graspctl.core.transforms import is_rigid, is_rotation, matrix_from_quat_xyzw, quat_xyzw_from_matrix
from graspctl.errors import InputError
from graspctl.io.atomic import write_text_atomic
from graspctl.io.jsonfile import read_json_object
from graspctl.io.names import named_file

SCHEMA = "graspctl.grasps/1"
GRASPS_SUFFIX = ".grasps.json"


def grasps_path(folder: str | Path, capture: str) -> Path:
    """Where the grasp file of `capture` goes in `folder` (the id checked by `io.names`)."""
    return named_file(folder, capture, GRASPS_SUFFIX)


def grasp_to_dict(grasp: Grasp) -> dict[str, Any]:
    return {
        "rank": grasp.rank,
        "object_id": grasp.object_id,
        "object_class": grasp.object_class,
        "modality": grasp.modality,
        "pose_frame": grasp.pose_frame,
        "position": np.asarray(grasp.position, dtype=float).tolist(),
        "quat_xyzw": quat_xyzw_from_matrix(grasp.rotation).tolist(),
        "rotation": np.asarray(grasp.rotation, dtype=float).tolist(),
        "opening_m": grasp.opening_m,
        "contacts": np.asarray(grasp.contacts, dtype=float).reshape(-1, 3).tolist(),
        "cup_pattern": grasp.cup_pattern,
        "joints": grasp.joints,
        "closed_joints": grasp.closed_joints,
        "contact_fingers": grasp.contact_fingers,
        "score": float(grasp.score),
        "scores": {k: float(v) for k, v in grasp.scores.items()},
    }


def plan_to_dict(plan: GraspPlan) -> dict[str, Any]:
    ranked = [grasp_to_dict(g) | {"rank": i} for i, g in enumerate(plan.grasps)]
    return {
        "schema": SCHEMA,
        "capture": plan.capture,
        "source": {"path": plan.source_path, "index": plan.source_index, "stamp_ns": plan.stamp_ns},
        "planner": {"name": plan.planner, "params": plan.planner_params},
        "gripper": plan.gripper,
        "frame_id": plan.frame_id,
        "T_world_camera": None if plan.T_world_camera is None else np.asarray(plan.T_world_camera).tolist(),
        "timing_s": dict(plan.timing_s),
        "status": plan.status,
        "grasps": ranked,
        "objects": plan.objects,
        "request": plan.request,
    }


def write_grasps(path: str | Path, plan: GraspPlan) -> None:
    """Write atomically; the plan is validated first so that no invalid file is ever produced."""
    data = plan_to_dict(plan)
    validate(data, Path(path))
    write_text_atomic(path, json.dumps(data, indent=1) + "\n")


def read_grasps(path: str | Path) -> GraspPlan:
    path = Path(path)
    data = read_json_object(path)
    validate(data, path)
    return GraspPlan(
        capture=data["capture"],
        planner=data["planner"]["name"],
        planner_params=data["planner"]["params"],
        gripper=data["gripper"],
        grasps=[_grasp_from_dict(g) for g in data["grasps"]],
        status=data["status"],
        source_path=data["source"]["path"],
        source_index=data["source"]["index"],
        stamp_ns=data["source"]["stamp_ns"],
        frame_id=data["frame_id"],
        T_world_camera=None if data["T_world_camera"] is None else np.asarray(data["T_world_camera"]),
        timing_s=data["timing_s"],
        objects=data["objects"],
        request=data.get("request"),
    )


def _grasp_from_dict(data: dict) -> Grasp:
    return Grasp(
        rank=data["rank"],
        object_id=data["object_id"],
        object_class=data["object_class"],
        modality=data["modality"],
        pose_frame=data["pose_frame"],
        position=np.asarray(data["position"], dtype=float),
        rotation=np.asarray(data["rotation"], dtype=float),
        opening_m=data["opening_m"],
        contacts=np.asarray(data["contacts"], dtype=float).reshape(-1, 3),
        cup_pattern=data["cup_pattern"],
        joints=data["joints"],
        closed_joints=data.get("closed_joints"),
        contact_fingers=data.get("contact_fingers"),
        score=data["score"],
        scores=data["scores"],
    )


_TOP_KEYS = {
    "schema": str,
    "capture": str,
    "source": dict,
    "planner": dict,
    "gripper": str,
    "frame_id": str,
    "T_world_camera": (list, type(None)),
    "timing_s": dict,
    "status": str,
    "grasps": list,
    "objects": list,
}
_GRASP_KEYS = {
    "rank": int,
    "object_id": str,
    "object_class": str,
    "modality": str,
    "pose_frame": str,
    "position": list,
    "quat_xyzw": list,
    "rotation": list,
    "opening_m": (float, int, type(None)),
    "contacts": list,
    "cup_pattern": (list, type(None)),
    "joints": (dict, type(None)),
    "score": (float, int),
    "scores": dict,
}


def validate(data: Any, path: Path) -> None:
    """Raise InputError naming the first field that breaks the `graspctl.grasps/1` contract."""

    def fail(problem: str) -> NoReturn:
        raise InputError(path, problem)

    if not isinstance(data, dict):
        fail("a grasp file must hold a JSON object")
    if data.get("schema") != SCHEMA:
        fail(f"unknown schema {data.get('schema')!r}; this graspctl reads {SCHEMA!r}")
    _check_keys(data, _TOP_KEYS, "", fail)
    for key in ("path", "index", "stamp_ns"):
        if key not in data["source"]:
            fail(f"source.{key} is missing")
    for key in ("name", "params"):
        if key not in data["planner"]:
            fail(f"planner.{key} is missing")
    if data["status"] not in STATUSES:
        fail(f"status {data['status']!r} is not one of {', '.join(STATUSES)}")
    if data["T_world_camera"] is not None and not is_rigid(np.asarray(data["T_world_camera"], dtype=float)):
        fail("T_world_camera is not a rigid 4x4 transform")
    if data["status"] == "ok" and not data["grasps"]:
        fail("status is 'ok' but there are no grasps")
    for i, grasp in enumerate(data["grasps"]):
        where = f"grasps[{i}]"
        if not isinstance(grasp, dict):
            fail(f"{where} is not an object")
        _check_keys(grasp, _GRASP_KEYS, where + ".", fail)
        if grasp["rank"] != i:
            fail(f"{where}.rank is {grasp['rank']}; grasps must be listed best first with rank = index")
        if grasp["modality"] not in MODALITIES:
            fail(f"{where}.modality {grasp['modality']!r} is not one of {', '.join(MODALITIES)}")
        position = np.asarray(grasp["position"], dtype=float)
        if position.shape != (3,) or not np.isfinite(position).all():
            fail(f"{where}.position must be 3 finite numbers")
        rotation = np.asarray(grasp["rotation"], dtype=float)
        if not is_rotation(rotation, tol=1e-4):
            fail(f"{where}.rotation is not a right-handed rotation matrix")
        quat = np.asarray(grasp["quat_xyzw"], dtype=float)
        if quat.shape != (4,) or not np.allclose(matrix_from_quat_xyzw(quat), rotation, atol=1e-4):
            fail(f"{where}.quat_xyzw does not match rotation")
        contacts = np.asarray(grasp["contacts"], dtype=float)
        if contacts.size and (contacts.ndim != 2 or contacts.shape[1] != 3):
            fail(f"{where}.contacts must be a list of 3-D points")
        _check_optional(grasp, where, fail, len(contacts))


def _check_optional(grasp: dict, where: str, fail: Callable[[str], NoReturn], contacts: int) -> None:
    """The fields a closing adds (older files lack them): closed joint values, and one finger name
    per contact."""
    closed = grasp.get("closed_joints")
    if closed is not None and (
        not isinstance(closed, dict)
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in closed.values())
    ):
        fail(f"{where}.closed_joints must map joint names to numbers")
    fingers = grasp.get("contact_fingers")
    if fingers is not None and (
        not isinstance(fingers, list)
        or not all(isinstance(f, str) for f in fingers)
        or len(fingers) != contacts
    ):
        fail(f"{where}.contact_fingers must name one finger per contact")


def _check_keys(data: dict, spec: dict, prefix: str, fail: Callable[[str], NoReturn]) -> None:
    for key, kind in spec.items():
        if key not in data:
            fail(f"{prefix}{key} is missing")
        value = data[key]
        if not isinstance(value, kind) or (isinstance(value, bool) and bool not in _as_tuple(kind)):
            fail(f"{prefix}{key} has type {type(value).__name__}")


def _as_tuple(kind: type | tuple[type, ...]) -> tuple[type, ...]:
    return kind if isinstance(kind, tuple) else (kind,)
