"""`plan --planner spheres`: for each object (a registered three-view set, a register-views output
folder, or the views of a `single-3view` dataset scene) the best gripper pose, as grasp JSON."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspctl.core.grasp import Grasp, GraspPlan
from graspctl.errors import CaptureFailure, InputError
from graspctl.grippers.closing import ClosingModel, ClosingOptions, ClosingResult, ClosingScene, closing_model
from graspctl.grippers.spec import GripperSpec
from graspctl.io.jsonfile import read_json_object
from graspctl.io.pointcloud_files import read_ply
from graspctl.io.registration_json import FILE as REGISTRATION_FILE
from graspctl.io.registration_json import SCHEMA as REGISTRATION_SCHEMA
from graspctl.pipeline.spheres.hand_model import hand_model_for
from graspctl.pipeline.spheres.search import SHIFT_AXES, RankedPose, SpheresOptions, metric_grid, search

PLANNER_NAME = "spheres"
KINDS = ("parallel", "hand")


@dataclass
class ObjectCloud:
    name: str
    points: np.ndarray  # the merged object cloud, in the reference view's camera frame
    table_plane: np.ndarray | None
    source: str
    table_points: np.ndarray | None = None
    reference_id: str | None = None  # the capture whose camera frame the clouds are in, when known
    dense_points: np.ndarray | None = None  # the object at full resolution, for the closing check


def object_clouds(source: str | Path) -> Iterator[ObjectCloud | CaptureFailure]:
    """register-views output folders (a folder holding registration.json, or folders of them), else
    view sets registered here. A set that cannot be read or registered comes out as a
    `CaptureFailure` named by the set, and the others follow."""
    source = Path(source)
    folders = (
        [source]
        if (source / REGISTRATION_FILE).exists()
        else sorted(p.parent for p in source.glob(f"*/{REGISTRATION_FILE}"))
    )
    if folders:
        for folder in folders:
            try:
                yield _registered_cloud(folder)
            except InputError as err:
                yield CaptureFailure(folder.name, err)
        return
    from graspctl.pipeline.registration import register
    from graspctl.pipeline.registration_views import view_sets

    for views in view_sets(source, skip_failures=True):
        if isinstance(views, CaptureFailure):
            yield views
            continue
        try:
            result = register(views)
        except ValueError as err:  # RegistrationFailed, or views too poor to hold an object
            yield CaptureFailure(
                views.name, InputError(source, f"set {views.name}: {str(err).splitlines()[0]}")
            )
            continue
        plane = np.asarray(result.table_plane)
        reference = views.view_ids[views.reference] if views.view_ids else None
        dense = result.object_dense.points if result.object_dense is not None else None
        yield ObjectCloud(
            views.name,
            result.object_cloud.points,
            plane,
            str(source),
            result.table_cloud.points,
            reference,
            dense,
        )


def _registered_cloud(folder: Path) -> ObjectCloud:
    """The object cloud of one register-views output folder."""
    path = folder / REGISTRATION_FILE
    data = read_json_object(path, REGISTRATION_SCHEMA)
    try:
        cloud = read_ply(folder / data["clouds"]["object"][0])
        table = read_ply(folder / data["clouds"]["table"][0])
        plane = np.asarray(data["table_plane"], dtype=float)
        reference = str(data["views"][int(data["reference_view"])]["id"])
        name = str(data["name"])
        dense_files = data["clouds"].get("object_dense")
        dense = read_ply(folder / dense_files[0]).points if dense_files else None
    except (KeyError, IndexError, TypeError, ValueError) as err:
        raise InputError(path, f"not a complete registration ({type(err).__name__}: {err})") from None
    return ObjectCloud(name, cloud.points, plane, str(folder), table.points, reference, dense)


UNSTEADY = "holds, but not at enough shifted poses"  # a closing stage's count of such candidates


@dataclass
class ClosingStage:
    """The planner's closing stage on one object: the pose chosen (None when no candidate held), its
    closing, at how many of the shifted poses it held too (None when they were not tried), how many
    candidates were closed, and why the others were passed over (counted by kind)."""

    pose: RankedPose | None
    result: ClosingResult | None
    shifts_held: int | None
    tried: int
    failures: dict[str, int]
    time_s: float


def shifted_poses(pose: np.ndarray, shift_m: float) -> list[np.ndarray]:
    """The pose (4, 4) moved by `shift_m` both ways along each of its own axes: six (4, 4) poses."""
    shifted = []
    for axis, side in SHIFT_AXES:
        moved = pose.copy()
        moved[:3, 3] += side * shift_m * pose[:3, axis]
        shifted.append(moved)
    return shifted


def close_ranked(
    closing_model: ClosingModel, cloud: ObjectCloud, ranked: list[RankedPose], options: SpheresOptions
) -> ClosingStage:
    """Close the ranked poses in turn on the object's full cloud (its search cloud when it has none)
    and the table. A pose that holds is closed again at its shifted poses (`shifted_poses`); the
    first that holds at `options.shifts_needed` of them is chosen, else the one that held at the most
    (the better ranked of equals)."""
    clock = time.perf_counter()
    points = cloud.dense_points if cloud.dense_points is not None else cloud.points
    scene = ClosingScene(points, cloud.table_plane)
    closing_options = ClosingOptions(friction=options.close_friction)
    needed = options.shifts_needed(closing_model.spec.kind)
    failures: Counter[str] = Counter()
    best: tuple[int, RankedPose, ClosingResult] | None = None
    tried = 0
    for candidate in ranked:
        tried += 1
        closing = closing_model.close(candidate.pose, scene, closing_options)
        if not closing.holds:
            failures[str(closing.failure)] += 1
            continue
        held = 0
        if needed:
            shifted = shifted_poses(candidate.pose, options.close_shift_m)
            held = sum(closing_model.close(pose, scene, closing_options).holds for pose in shifted)
        if best is None or held > best[0]:
            best = (held, candidate, closing)
        if held >= needed:
            break
        failures[UNSTEADY] += 1
    elapsed = time.perf_counter() - clock
    if best is None:
        return ClosingStage(None, None, None, tried, dict(failures), elapsed)
    if best[0] < needed:  # the chosen one was counted among the unsteady
        failures[UNSTEADY] -= 1
    return ClosingStage(best[1], best[2], best[0] if needed else None, tried, dict(+failures), elapsed)


class SpheresPlanner:
    def __init__(self, gripper: GripperSpec, options: SpheresOptions | None = None) -> None:
        if gripper.kind not in KINDS or gripper.urdf is None or gripper.base_frame is None:
            raise InputError(
                Path(gripper.source or gripper.name),
                "the spheres planner needs a URDF jaw gripper or hand with its base frame",
            )
        self.gripper = gripper
        self.base_frame: str = gripper.base_frame
        self.options = options or SpheresOptions()
        self.model = hand_model_for(gripper)  # built once, then read from the cache
        self.closing = closing_model(gripper) if self.options.close_check else None
        metric_grid(self.model, self.options.power)  # built here, not inside the first search's timing

    def gripper_points(self, plan: GraspPlan) -> np.ndarray | None:
        """The gripper's cloud at the plan's chosen pose (for pictures)."""
        if plan.best is None:
            return None
        return self.model.cloud @ plan.best.rotation.T + plan.best.position

    def _grasp(self, cloud: ObjectCloud, chosen: RankedPose, closing: ClosingResult | None) -> Grasp:
        """The grasp at the chosen pose: with a closing, its contacts on the object and the joints where
        the fingers stopped; else the fingertips of the open hand."""
        pose = chosen.pose
        joints = dict(zip(self.model.joint_names, map(float, self.model.q_open), strict=True))
        if closing is not None:
            contacts = closing.contacts
        else:
            from graspctl.grippers.kinematics import GripperKinematics

            tips = GripperKinematics(self.gripper).forward(self.model.q_open)
            contacts = np.array(
                [pose[:3, :3] @ tips[f][:3, 3] + pose[:3, 3] for f in self.gripper.fingertip_frames]
            )
        return Grasp(
            object_id=cloud.name,
            object_class=cloud.name,
            modality="hand",
            position=pose[:3, 3],
            rotation=pose[:3, :3],
            score=chosen.scores["total"],
            pose_frame=self.base_frame,
            opening_m=self.gripper.max_opening_m if self.gripper.kind == "parallel" else None,
            contacts=contacts,
            joints=joints,
            closed_joints=closing.closed_joints if closing is not None else None,
            contact_fingers=[f.finger for f in closing.on_target] if closing is not None else None,
            scores=chosen.scores,
        )

    def plan(self, cloud: ObjectCloud) -> GraspPlan:
        result = search(cloud.points, cloud.table_plane, self.model, self.gripper.kind, self.options)
        timing = dict(result.timing_s)
        stage = (
            close_ranked(self.closing, cloud, result.ranked, self.options)
            if self.closing is not None
            else None
        )
        if stage is not None:
            timing["closing"] = stage.time_s
            timing["total"] += stage.time_s
        chosen = result.ranked[0] if stage is None and result.ranked else (stage.pose if stage else None)
        grasps = [] if chosen is None else [self._grasp(cloud, chosen, stage.result if stage else None)]
        summary: dict = {"candidates": result.candidates, "collision_free": result.collision_free}
        if stage is not None:
            summary |= {
                "closed": stage.tried,
                "shifts_held": stage.shifts_held,
                "closing_failures": stage.failures,
            }
        return GraspPlan(
            capture=cloud.reference_id or cloud.name,
            planner=PLANNER_NAME,
            gripper=self.gripper.name,
            grasps=grasps,
            status="ok" if grasps else "no_feasible_grasp",
            planner_params={
                "positions": self.options.positions,
                "grid_steps": self.options.grid_steps,
                "sampling": self.options.sampling,
                "power": self.options.power,
                "lambdas": list(self.options.weights.lambdas),
                "delta1": self.options.weights.delta1,
                "close_check": self.options.close_check,
                "close_top_k": self.options.close_top_k,
                "close_friction": self.options.close_friction,
                "close_shift_m": self.options.close_shift_m,
                "close_shifts_held": self.options.shifts_needed(self.gripper.kind),
            },
            source_path=cloud.source,
            frame_id="reference_camera",
            timing_s=timing,
            objects=[
                {
                    "object_id": cloud.name,
                    "score": chosen.scores.get("total") if chosen is not None else None,
                    "scores": summary,
                }
            ],
        )
