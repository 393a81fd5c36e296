"""The multimodal planner (section III of the hybrid-gripper paper), stage by stage:

faces and upward faces -> two-finger and suction synthesis -> refinement on depth and silhouette ->
visibility (eq. 2) -> fingertip-space and suction-seal feasibility -> object scores (eqs. 1-4) ->
grasp scores (eqs. 5, 6) -> double suction, double-object suction and magnetic grasps -> kinematic
feasibility -> the best grasp across modalities, falling back to the next object.

Choices where the text is vague, each made so that the grasp succeeds on a real robot:
- "up" is world +z when the capture knows its extrinsics, else the normal of the table plane fitted to
  the depth, else the camera's -z;
- the fingertip pads (square, the fingertip's length on a side) end at d_aff below the top face, so
  their centre sits at d_aff - length / 2; a face whose d_aff is shorter than the pad gets no two-finger
  grasps (flat, low objects go to suction, as the paper's experiments advise);
- unknown depth inside a fingertip rectangle is left out of the 70 % count, and a rectangle with less
  than half its pixels measured fails;
- suction needs the cup's disc to be flat on the depth image (a fitted quadratic lifts the rim by at most
  `seal_gap_m`), which is how curved tops are found; a detection marked `top_flat: false` gets none;
- double suction is offered for big or heavy objects only (then preferred over single suction, as the
  paper says), magnetic grasps for thin metallic objects only (then preferred);
- the two cups of a double-object pair each seal along the pair's one approach, not only their own;
- an object with another resting on it is tried after the free ones, whatever its score; every object
  above the table rests on something, so one that the models show touching nothing beneath it rests on
  the highest objects beneath it, and solid bodies do not interpenetrate, so of two cuboids reaching the
  table that share much of their volume the taller one stands on the other;
- an object the image border cuts gets no grasp (`truncated`);
- a suction-only tool may also come in sideways, on an object whose top takes no cup (`side_suction`).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.cuboid import Cuboid
from graspctl.core.cuboid_metrics import intersection_volume
from graspctl.core.detection import Detection
from graspctl.core.grasp import Grasp, GraspPlan
from graspctl.core.option_checks import all_non_negative, at_least, non_negative, one_of, within
from graspctl.core.physics import GRAVITY_M_S2
from graspctl.core.sat import cuboids_intersect, footprints_overlap
from graspctl.grippers.spec import GripperSpec
from graspctl.pipeline.multimodal.cad_checks import close_on_model, seal_on_model
from graspctl.pipeline.multimodal.faces import Face, camera_up, gravity_aligned, side_faces, upward_faces
from graspctl.pipeline.multimodal.feasibility import (
    cup_fits,
    face_region,
    fingertip_space,
    holes_closed,
    seal_surface,
    side_path_free,
    squared_to_surface,
)
from graspctl.pipeline.multimodal.finger_ik import FingerPlacement
from graspctl.pipeline.multimodal.magnetic import MetalRegion, metal_regions
from graspctl.pipeline.multimodal.refinement import (
    corrected_face,
    hidden_side_widths,
    pixels_of,
    refined_widths,
    surface_points,
)
from graspctl.pipeline.multimodal.sampling import (
    Candidates,
    grasp_frame,
    suction_candidates,
    two_finger_candidates,
)
from graspctl.pipeline.multimodal.scoring import (
    GraspWeights,
    ObjectWeights,
    barycenter_scores,
    collision_scores,
    depth_scores,
    flatness_scores,
    grasp_totals,
    object_totals,
)
from graspctl.pipeline.multimodal.visibility import ModelScenes, ObjectView, object_view
from graspctl.pipeline.segmentation import SegmentOptions, fit_table_plane
from graspctl.pipeline.timing import StageClock

PLANNER_NAME = "multimodal"
STACKED_HEIGHT_M = 0.005  # an object whose bottom is this much above another's, touching it, rests on it
FLOATING_HEIGHT_M = 0.02  # an object whose bottom is this much above the table stands on other objects
SUPPORT_BAND_M = 0.01  # and, where models show no contact, on the highest beneath: tops this near the highest
SOLID_OVERLAP = 0.15  # cuboids on the table sharing this much of the smaller's volume: the taller is on it
MIN_SAMPLE_STEP_M = 0.001  # lambda and delta below this would sample a face finer than depth resolves
PLANNED_MODALITIES = ("two_finger", "suction", "double_suction", "double_object_suction", "magnetic")
TRUNCATED_POLICIES = ("skip", "last", "rank")
SIDE_TIER = 2  # the preference tier of sideways suction: after every object's grasps from above


MAGNET_OWNER_MARGIN_M = 0.01  # a metal region belongs to the object whose cuboid it lies within this far


@dataclass(frozen=True)
class MultimodalOptions:
    up_angle_deg: float = 30.0  # eta
    stride_m: float = 0.01  # lambda
    ring_step_m: float = 0.01  # delta
    visibility_tolerance_m: float = 0.01
    rectangle_margin_m: float = 0.005
    free_share: float = 0.7
    friction: float = 0.5  # for the antipodal test on CAD models
    friction_margin: float = 0.9  # the planner tests friction x this: contacts move a little when executed
    descent_m: float = 0.2  # the fingertips' way down along the approach must be free this far up
    finger_clearance_m: float = 0.005  # gap between an open fingertip and the object
    pad_overlap: float = 0.5  # d_aff must reach down this share of the fingertip's height beside the object
    seal_gap_m: float = 0.0015
    seal_tilt_deg: float = 15.0
    seal_roughness_m: float = 0.004
    seal_band_m: float = 0.006  # measured points this close to a face's plane can carry the cup
    cup_margin_m: float = 0.002  # the cup's circle must fit this much inside the face's visible region
    big_object_m: float = 0.14  # a face side this long makes an object big (double suction)
    assumed_density_kg_m3: float = 400.0  # for "heavy": cuboid volume x density against one cup's hold
    contact_tolerance_m: float = 0.003  # cuboids this close touch (collisions, objects resting on others)
    pair_gap_m: float = 0.012  # double-object suction takes objects at most this far apart
    # and whose cuboids share at most this much of the smaller one's volume: solid bodies do not
    # interpenetrate, so two cuboids that do are one object seen in two parts (a spray bottle's
    # overhanging head in front of its body, cut from it where the depth steps)
    pair_max_overlap: float = 0.25
    prefer_double_object: bool = True
    magnet_max_height_m: float = 0.02
    magnet_max_size_m: float = 0.25
    magnet_margin_m: float = 0.003
    own_shadow_free: bool = True  # space the target itself hides from the camera is taken as free
    # objects the image border cuts, seen only in part (their cuboid, centre and free space are
    # guesses; on real frames mostly the robot's own arm, a monitor, a bin wall): "skip" gives them no
    # grasp, "last" ranks them after all others, "rank" like any other
    truncated: str = "skip"
    shadow_tolerance_m: float = 0.01  # an occluding point this close to the target's cuboid is the target
    # an addition to the paper, whose approach is always from above: a suction-only tool also tries the
    # side faces that look at the camera of an object whose top takes no cup (a capped bottle, a box on
    # its edge), ranked after every top grasp in the scene; false gives the paper's planner alone
    side_suction: bool = True
    side_tilt_deg: float = 20.0  # a side face's normal within this of horizontal
    side_clearance_m: float = 0.005  # the sideways tool passes this far from the support and the scene
    side_flatness_weight: float = 1.0  # sideways, the score also counts the seal's flatness
    modalities: tuple[str, ...] | None = None  # restrict the gripper's modalities
    max_grasps_per_object: int = 10  # per modality; 0 keeps every feasible candidate
    object_weights: ObjectWeights = field(default_factory=ObjectWeights)
    grasp_weights: GraspWeights = field(default_factory=GraspWeights)

    def __post_init__(self) -> None:
        at_least("stride_m", self.stride_m, MIN_SAMPLE_STEP_M)
        at_least("ring_step_m", self.ring_step_m, MIN_SAMPLE_STEP_M)
        within("up_angle_deg", self.up_angle_deg, 0, 90)
        within("seal_tilt_deg", self.seal_tilt_deg, 0, 90)
        within("side_tilt_deg", self.side_tilt_deg, 0, 90)
        if not isinstance(self.side_suction, bool):
            raise ValueError(f"side_suction must be true or false, not {self.side_suction!r}")
        within("free_share", self.free_share, 0, 1)
        within("friction_margin", self.friction_margin, 0, 1)
        within("pad_overlap", self.pad_overlap, 0, 1)
        within("pair_max_overlap", self.pair_max_overlap, 0, 1)
        all_non_negative(self, [f.name for f in fields(self) if f.name.endswith(("_m", "_kg_m3"))])
        non_negative("friction", self.friction)
        non_negative("side_flatness_weight", self.side_flatness_weight)
        if isinstance(self.max_grasps_per_object, bool) or not isinstance(self.max_grasps_per_object, int):
            raise ValueError(f"max_grasps_per_object must be an integer, not {self.max_grasps_per_object!r}")
        non_negative("max_grasps_per_object", self.max_grasps_per_object)
        for modality in self.modalities or ():
            one_of("modalities", modality, PLANNED_MODALITIES)
        one_of("truncated", self.truncated, TRUNCATED_POLICIES)

    def to_params(self) -> dict:
        params = asdict(self)
        params["modalities"] = None if self.modalities is None else list(self.modalities)
        return params


def gripper_modalities(spec: GripperSpec) -> list[str]:
    """What a gripper can do, from its description alone."""
    found = []
    if spec.kind in ("hybrid", "parallel") and spec.max_opening_m > 0:
        found.append("two_finger")
    if spec.cup_diameters_m:
        found.append("suction")
    if spec.kind == "hybrid" and len(spec.cup_diameters_m) >= 2:
        found += ["double_suction", "double_object_suction"]
    if spec.magnet:
        found.append("magnetic")
    return found


@dataclass
class _Frame:
    """One capture as the stages see it: measured points, the same with depth holes closed (for
    free-space tests) and the up direction."""

    capture: Capture
    points: np.ndarray
    free_space: np.ndarray
    up: np.ndarray

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.capture.intrinsics


@dataclass(frozen=True)
class ScoredObject:
    """An object after stage 1: its detection, what the camera sees of it, its scores (eqs. 1-4) and
    whether it is free (nothing rests on it)."""

    detection: Detection
    view: ObjectView
    scores: dict[str, float]
    free: bool


class ModalityGrasps(NamedTuple):
    """One modality's grasps on one object, best first, the face index each lies on, and the number of
    candidates that passed each stage."""

    grasps: list[Grasp]
    faces: list[int]
    counts: dict[str, int]


class SuctionChecks(NamedTuple):
    """Which suction candidates are feasible (n,) bool, and each one's rim lift on the measured surface
    (n,) float, NaN where the cup did not fit the face."""

    feasible: np.ndarray
    rim_lift_m: np.ndarray


class OnSurface(NamedTuple):
    """The candidates on visible pixels, each one's point on the measured surface `surface` (n, 3)
    float, and the candidate and visible counts."""

    candidates: Candidates
    surface: np.ndarray
    counts: dict[str, int]


@dataclass(frozen=True)
class ObjectGrasps:
    """Every grasp planned on one object with its preference tier (0 preferred), the best suction grasp
    on each face (double-object suction pairs them), and the per-stage counts."""

    target: ScoredObject
    tiered: list[tuple[int, Grasp]]
    best_suction: dict[int, Grasp]
    counts: dict[str, int]

    def with_magnetic(self, grasps: list[Grasp]) -> ObjectGrasps:
        """The same object with magnetic grasps (preferred) added, one per metal region it owns."""
        if not grasps:
            return self
        counts = self.counts | {"magnetic_regions": self.counts.get("magnetic_regions", 0) + len(grasps)}
        return replace(self, tiered=self.tiered + [(0, g) for g in grasps], counts=counts)


class MultimodalPlanner:
    """Plans one capture at a time; model ray-casting scenes and IK solutions are reused across captures."""

    def __init__(
        self, gripper: GripperSpec, options: MultimodalOptions | None = None, mesh_root: Path | None = None
    ) -> None:
        self.gripper = gripper
        self.options = options or MultimodalOptions()
        allowed = gripper_modalities(gripper)
        if self.options.modalities is not None:
            allowed = [m for m in allowed if m in self.options.modalities]
        self.modalities = allowed
        self.scenes = ModelScenes(mesh_root)
        self.fingers = FingerPlacement(gripper)

    def plan(
        self, capture: Capture, detections: list[Detection], metallic_mask: np.ndarray | None = None
    ) -> GraspPlan:
        """The capture's grasps, best first: stage 1 scores the objects, stages 2-6 plan each object's
        two-finger, suction and double-suction grasps, then magnetic and double-object grasps."""
        clock = StageClock()
        options, intrinsics = self.options, capture.intrinsics
        points = intrinsics.backproject(capture.depth)
        ground = _ground(capture, points)
        up = ground.up
        frame = _Frame(capture, points, intrinsics.backproject(holes_closed(capture.depth)), up)
        views = [
            object_view(d, points, intrinsics, self.scenes, options.visibility_tolerance_m)
            for d in detections
        ]
        clock.lap("visibility")
        objects = self._score_objects(detections, views, ground)
        clock.lap("object_scores")
        planned = [self._object_grasps(target, frame, clock) for target in objects]
        if "magnetic" in self.modalities:
            mask = _metallic_mask(detections, metallic_mask, capture)
            if mask is not None:
                regions = metal_regions(mask, points, intrinsics, up, options.magnet_margin_m)
                magnetic = self._magnetic(objects, regions, up)
                planned = [p.with_magnetic(magnetic.get(k, [])) for k, p in enumerate(planned)]
            clock.lap("magnetic")
        graspable = [p for p in planned if not (options.truncated == "skip" and p.target.detection.truncated)]
        pairs = self._double_object(graspable, frame) if "double_object_suction" in self.modalities else []
        clock.lap("double_object")
        grasps = _ranked(graspable, pairs, options)
        clock.lap("selection")
        params = options.to_params() | {"modalities_used": self.modalities, "up": ground.source}
        summaries = [
            {"object_id": p.target.detection.object_id, "score": p.target.scores["total"]}
            | {"scores": p.target.scores | p.counts}
            for p in planned
        ]
        return GraspPlan.ordered(
            capture, PLANNER_NAME, self.gripper.name, grasps, params, clock.laps, summaries
        )

    def _grasp(
        self,
        targets: list[ScoredObject],
        modality: str,
        position: np.ndarray,
        rotation: np.ndarray,
        score: float,
        contacts: np.ndarray,
        scores: dict[str, float],
        opening_m: float | None = None,
        cup_pattern: list[int] | None = None,
        joints: dict[str, float] | None = None,
    ) -> Grasp:
        """The planner's one way of making a grasp on one object, or on two (double-object suction:
        ids and classes joined by "+"); `object_total` is the targets' mean object score, and the
        fingers stay at rest unless `joints` places them."""
        object_total = sum(t.scores["total"] for t in targets) / len(targets)
        return Grasp(
            object_id="+".join(t.detection.object_id for t in targets),
            object_class="+".join(t.detection.class_name for t in targets),
            modality=modality,
            position=position,
            rotation=rotation,
            score=score,
            opening_m=opening_m,
            contacts=contacts,
            cup_pattern=cup_pattern,
            joints=joints if joints is not None else self.fingers.neutral_joints(),
            scores=scores | {"object_total": object_total},
        )

    def _score_objects(
        self, detections: list[Detection], views: list[ObjectView], ground: _Ground
    ) -> list[ScoredObject]:
        """Stage 1: depth, visibility and collision scores and their total (eqs. 1-4), and whether
        another object rests on each."""
        n, up = len(detections), ground.up
        heights = np.array([float((d.cuboid.corners @ up).max()) for d in detections])
        bottoms = np.array([float((d.cuboid.corners @ up).min()) for d in detections])
        touching = np.zeros((n, n), bool)
        for i in range(n):
            for j in range(i + 1, n):
                touching[i, j] = touching[j, i] = cuboids_intersect(
                    detections[i].cuboid, detections[j].cuboid, self.options.contact_tolerance_m
                )
        counts = touching.sum(axis=1)
        visibility = np.array([v.fraction for v in views])
        depth = depth_scores(heights) if n else np.zeros(0)
        collisions = collision_scores(counts) if n else np.zeros(0)
        totals = object_totals(depth, visibility, collisions, self.options.object_weights)
        results = []
        covered_by = self._resting(detections, touching, heights, bottoms, ground)
        for i, (detection, view) in enumerate(zip(detections, views, strict=True)):
            covered = bool(covered_by[:, i].any())
            scores = {
                "depth": float(depth[i]),
                "visibility": float(visibility[i]),
                "collisions": float(collisions[i]),
                "collision_count": float(counts[i]),
                "total": float(totals[i]),
                "height_m": float(heights[i]),
                "free": float(not covered),
            }
            results.append(ScoredObject(detection, view, scores, not covered))
        return results

    def _resting(
        self,
        detections: list[Detection],
        touching: np.ndarray,
        heights: np.ndarray,
        bottoms: np.ndarray,
        ground: _Ground,
    ) -> np.ndarray:
        """Which object rests on which, `rests : (n, n) bool` with `rests[j, i]` when object j rests on
        object i: j's cuboid touches i's, j's bottom lies `STACKED_HEIGHT_M` above i's and, where both
        have CAD models, the models touch. An object whose bottom lies `FLOATING_HEIGHT_M` above the
        floor (the table's height, else the lowest bottom) rests on something: when it rests on none
        that way, a model or cuboid beneath it is posed too low or too small, and it rests on the
        highest objects beneath it (touching it from below, or lower down within its shadow along
        up): those whose tops lie within `SUPPORT_BAND_M` of the highest top. Solid bodies do not
        interpenetrate: of two cuboids that both reach down to the floor and share more than
        `SOLID_OVERLAP` of the smaller one's volume, the lower one's top is seen and the taller one's
        lower part is hidden (a cuboid fitted to what the camera sees is extended to the table), so
        the taller one stands on the lower.

        touching : (n, n) bool, cuboids in contact; heights, bottoms : (n,) float, the cuboids' highest
        and lowest corners along `ground.up`.
        """
        n, up = len(detections), ground.up
        below = touching & (bottoms[:, None] > bottoms[None, :] + STACKED_HEIGHT_M)
        rests = np.zeros((n, n), bool)
        if n == 0:
            return rests
        floor = ground.table_height if ground.table_height is not None else float(bottoms.min())
        grounded = bottoms <= floor + STACKED_HEIGHT_M
        for j in range(n):
            lower = np.flatnonzero(below[j])
            rests[j, lower] = [self._rests_on(detections[j], detections[i]) for i in lower]
            if grounded[j]:
                for i in np.flatnonzero(touching[j] & grounded & (heights < heights[j] - STACKED_HEIGHT_M)):
                    a, b = detections[j].cuboid, detections[i].cuboid
                    if intersection_volume(a, b) > SOLID_OVERLAP * min(a.volume, b.volume):
                        rests[j, i] = True
            if rests[j].any() or bottoms[j] <= floor + FLOATING_HEIGHT_M:
                continue
            beneath = np.array(
                [
                    below[j, i]
                    or (
                        i != j
                        and heights[i] < bottoms[j] + STACKED_HEIGHT_M
                        and footprints_overlap(detections[j].cuboid, detections[i].cuboid, up)
                    )
                    for i in range(n)
                ]
            )
            if beneath.any():
                highest = heights[beneath].max()
                rests[j] = beneath & (heights >= highest - SUPPORT_BAND_M)
        return rests

    def _rests_on(self, upper: Detection, lower: Detection) -> bool:
        """Whether `upper`, touching `lower`'s cuboid from above, really touches it: on the CAD models
        when both have one (cuboids of leaning objects overlap without contact), else by the cuboids."""
        upper_points = self.scenes.model_points(upper)
        if upper_points is None or lower.mesh is None or lower.pose is None:
            return True
        import open3d as o3d

        near = upper_points[lower.cuboid.contains(upper_points, tol=self.options.contact_tolerance_m)]
        if len(near) == 0:
            return False
        scene, pose = self.scenes.model(lower)
        local = (near - pose[:3, 3]) @ pose[:3, :3]
        distance = scene.compute_distance(o3d.core.Tensor(local.astype(np.float32))).numpy()
        return bool(distance.min() < self.options.contact_tolerance_m)

    def _object_grasps(self, target: ScoredObject, frame: _Frame, clock: StageClock) -> ObjectGrasps:
        """Stages 2-6 on one object: its upward faces (the cuboid aligned with gravity when none is
        upward), corrected on the depth image, then each modality's grasps on them."""
        options, spec = self.options, self.gripper
        detection = target.detection
        eta = np.radians(options.up_angle_deg)
        counts: dict[str, int] = {}
        faces = upward_faces(detection.cuboid, frame.up, eta)
        if not faces:
            aligned = gravity_aligned(detection.cuboid, frame.up, self.scenes.model_points(detection))
            faces = upward_faces(aligned, frame.up, eta)
            counts["pose_adjusted"] = 1
        faces = [corrected_face(f, target.view) for f in faces]
        clock.lap("refinement")
        tiered: list[tuple[int, Grasp]] = []
        best_suction: dict[int, Grasp] = {}
        for modality in ("two_finger", "suction"):
            if modality not in self.modalities:
                continue
            parts = []
            for face in faces:
                if modality == "two_finger":
                    d_aff = min(spec.affordance_depth_m, 2 / 3 * face.depth)
                    if d_aff < options.pad_overlap * spec.fingertip_size_m[0]:
                        continue  # too little of the fingertip's pad would lie beside the object
                    parts.append(
                        two_finger_candidates(
                            face, spec.max_opening_m, options.stride_m, spec.fingertip_size_m[0]
                        )
                    )
                elif detection.top_flat is not False:
                    parts.append(suction_candidates(face, options.ring_step_m))
            candidates = Candidates.concatenate(modality, parts)
            clock.lap("synthesis")
            if modality == "two_finger":
                planned = self._two_finger(target, faces, candidates, frame, clock)
            else:
                planned = self._suction(target, faces, candidates, frame, clock)
                for face_index, on_face in zip(planned.faces, planned.grasps, strict=True):
                    best_suction.setdefault(face_index, on_face)
            tiered += [(1, g) for g in planned.grasps]
            counts |= planned.counts
        if "double_suction" in self.modalities and self._big_or_heavy(detection):
            doubles = [self._double_suction(target, face, frame) for face in faces]
            tiered += [(0, grasp) for grasp in doubles if grasp is not None]
            clock.lap("double_suction")
        if self._sideways(target, tiered):
            sides = [
                corrected_face(f, target.view)
                for f in side_faces(detection.cuboid, frame.up, np.radians(options.side_tilt_deg))
            ]
            candidates = Candidates.concatenate(
                "suction", [suction_candidates(face, options.ring_step_m) for face in sides]
            )
            planned = self._suction(target, sides, candidates, frame, clock, sideways=True)
            tiered += [(SIDE_TIER, g) for g in planned.grasps]
            counts |= {f"side_{key}": value for key, value in planned.counts.items()}
        return ObjectGrasps(target, tiered, best_suction, counts)

    def _sideways(self, target: ScoredObject, tiered: list[tuple[int, Grasp]]) -> bool:
        """Whether the object's side faces are tried: a suction-only tool that found no cup on top."""
        return (
            self.options.side_suction
            and self.gripper.kind == "suction"
            and "suction" in self.modalities
            and not any(g.modality == "suction" for _, g in tiered)
        )

    def _big_or_heavy(self, detection: Detection) -> bool:
        options, spec = self.options, self.gripper
        mass = detection.cuboid.volume * options.assumed_density_kg_m3
        one_cup_kg = spec.cup_force_n / GRAVITY_M_S2 if spec.cup_force_n > 0 else np.inf
        return bool(detection.cuboid.extents.max() >= options.big_object_m or mass > one_cup_kg)

    def _visible_on_surface(
        self,
        target: ScoredObject,
        faces: list[Face],
        candidates: Candidates,
        frame: _Frame,
        clock: StageClock,
    ) -> OnSurface:
        """Stage 5 then the first part of stage 4: the candidates on visible pixels, and each one's
        point on the measured surface."""
        view = target.view
        pixels = pixels_of(frame.intrinsics, candidates.points)
        visible = view.lookup(view.visible, pixels)
        counts = {
            f"{candidates.modality}_candidates": len(candidates),
            f"{candidates.modality}_visible": int(visible.sum()),
        }
        clock.lap("visibility")
        candidates, pixels = candidates.subset(visible), pixels[visible]
        normals = np.array([_face(faces, i).normal for i in candidates.face]).reshape(-1, 3)
        return OnSurface(candidates, surface_points(candidates.points, normals, view, pixels), counts)

    def _two_finger(
        self,
        target: ScoredObject,
        faces: list[Face],
        candidates: Candidates,
        frame: _Frame,
        clock: StageClock,
    ) -> ModalityGrasps:
        """Stages 4-6 for two-finger candidates: widths refined on the depth image, room for the
        fingertips, closing on the CAD model when there is one, scores (eqs. 5, 6) and finger IK."""
        options, spec, intrinsics = self.options, self.gripper, frame.intrinsics
        view, cuboid = target.view, target.detection.cuboid
        candidates, surface, counts = self._visible_on_surface(target, faces, candidates, frame, clock)
        # each candidate's own height: from its point on the measured surface down to the cuboid's bottom
        heights = candidates.face_depth - np.einsum(
            "nk,nk->n", surface - candidates.points, candidates.rotations[:, :, 2]
        )
        affordance = np.minimum(spec.affordance_depth_m, 2 / 3 * np.maximum(heights, 0.0))
        widths, offsets = refined_widths(
            surface, candidates.rotations, candidates.widths, affordance, view, intrinsics
        )
        surface = surface + offsets[:, None] * candidates.rotations[:, :, 1]
        if options.own_shadow_free:
            widths, shifts = hidden_side_widths(
                surface,
                candidates.rotations,
                widths,
                affordance - spec.fingertip_size_m[0] / 2,
                frame.points,
                intrinsics,
                cuboid,
                spec.max_opening_m - 2 * options.finger_clearance_m,
                options.shadow_tolerance_m,
            )
            surface = surface + shifts[:, None] * candidates.rotations[:, :, 1]
        clock.lap("refinement")
        room = self._finger_room(surface, candidates.rotations, widths, affordance, frame, cuboid)
        fits = widths + 2 * options.finger_clearance_m <= spec.max_opening_m
        feasible = room & fits
        counts["two_finger_feasible"] = int(feasible.sum())
        clock.lap("feasibility")
        grasp_depth = affordance - spec.fingertip_size_m[0] / 2
        centres = surface + grasp_depth[:, None] * candidates.rotations[:, :, 2]
        binormals = candidates.rotations[:, :, 1]
        contacts = np.stack(
            [centres + binormals * widths[:, None] / 2, centres - binormals * widths[:, None] / 2], axis=1
        )
        detection = target.detection
        if detection.mesh is not None and detection.pose is not None and feasible.any():
            feasible, centres, widths, contacts = self._on_model(
                detection, feasible, centres, candidates.rotations, widths, contacts
            )
            # the fingertips now go where the model's contacts put them: room for them there too
            tops = centres - grasp_depth[:, None] * candidates.rotations[:, :, 2]
            feasible &= self._finger_room(tops, candidates.rotations, widths, affordance, frame, cuboid)
            counts["two_finger_on_model"] = int(feasible.sum())
            clock.lap("cad_refinement")
        numerosity = feasible.sum() / max(counts["two_finger_candidates"], 1)
        barycenter = barycenter_scores(candidates.offsets, candidates.face_radius)
        totals = grasp_totals(barycenter, numerosity, candidates.smaller_side, options.grasp_weights)
        order = [i for i in np.argsort(-totals, kind="stable") if feasible[i]]
        grasps, on_faces = [], []
        for i in order:
            joints = None
            if self.fingers.has_fingers:
                joints = self.fingers.pinch(float(widths[i]))
                if joints is None:
                    continue
            scores = {
                "barycenter": float(barycenter[i]),
                "numerosity": float(numerosity),
                "smaller_side": float(candidates.smaller_side[i]),
                "affordance_depth_m": float(affordance[i]),
            }
            grasps.append(
                self._grasp(
                    [target],
                    "two_finger",
                    centres[i],
                    candidates.rotations[i],
                    float(totals[i]),
                    contacts[i],
                    scores,
                    opening_m=float(widths[i]),
                    joints=joints,
                )
            )
            on_faces.append(int(candidates.face[i]))
            if options.max_grasps_per_object and len(grasps) >= options.max_grasps_per_object:
                break
        counts["two_finger_kinematic"] = len(grasps)
        clock.lap("kinematics")
        return ModalityGrasps(grasps, on_faces, counts)

    def _finger_room(
        self,
        surface: np.ndarray,
        rotations: np.ndarray,
        widths: np.ndarray,
        affordance: np.ndarray,
        frame: _Frame,
        target: Cuboid | None = None,
    ) -> np.ndarray:
        """Room for both open fingertips (the planned opening plus clearance) beside the object."""
        options, spec = self.options, self.gripper
        half_spans = widths / 2 + spec.fingertip_size_m[1] / 2 + options.finger_clearance_m
        return fingertip_space(
            surface,
            rotations,
            half_spans,
            affordance,
            spec.fingertip_size_m,
            frame.free_space,
            frame.intrinsics,
            options.rectangle_margin_m,
            options.free_share,
            descent_m=options.descent_m,
            hidden_by=target if options.own_shadow_free else None,
            shadow_tolerance_m=options.shadow_tolerance_m,
        )

    def _on_model(
        self,
        detection: Detection,
        feasible: np.ndarray,
        centres: np.ndarray,
        rotations: np.ndarray,
        widths: np.ndarray,
        contacts: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Close the fingertips on the CAD model: real contacts, antipodal within the friction cone,
        and a way down at the opening the fingers will really have (contacts + clearance)."""
        options, spec = self.options, self.gripper
        scene, pose = self.scenes.model(detection)
        index = np.flatnonzero(feasible)
        clearance = 2 * options.finger_clearance_m
        first = close_on_model(
            scene,
            pose,
            centres[index],
            rotations[index],
            widths[index] + clearance,
            spec.fingertip_size_m,
            options.friction * options.friction_margin,
            options.descent_m,
        )
        second = close_on_model(
            scene,
            pose,
            first.centres,
            rotations[index],
            first.openings + clearance,
            spec.fingertip_size_m,
            options.friction * options.friction_margin,
            options.descent_m,
        )
        keep = first.ok & second.ok & (first.openings + clearance <= spec.max_opening_m)
        feasible = np.zeros(len(feasible), bool)
        feasible[index[keep]] = True
        centres, widths, contacts = centres.copy(), widths.copy(), contacts.copy()
        centres[index], widths[index], contacts[index] = first.centres, first.openings, first.contacts
        return feasible, centres, widths, contacts

    def _suction_checks(
        self,
        target: ScoredObject,
        faces: list[Face],
        face_of: np.ndarray,
        surface: np.ndarray,
        rotations: np.ndarray,
        frame: _Frame,
        sideways: bool = False,
    ) -> SuctionChecks:
        """Cup inside the face's visible region, flat on the depth image and, with a CAD model, sealing
        on the model; `sideways`, also room for the tool on its way in from the side."""
        options, intrinsics, view = self.options, frame.intrinsics, target.view
        radius = self.gripper.cup_diameters_m[0] / 2
        fits = np.zeros(len(surface), bool)
        for face in faces:
            on_face = face_of == face.index
            if on_face.any():
                region = face_region(view, face.center, face.normal, options.seal_band_m)
                fits[on_face] = cup_fits(
                    view,
                    region,
                    surface[on_face],
                    rotations[on_face],
                    radius + options.cup_margin_m,
                    intrinsics,
                )
        flat = np.zeros(len(surface), bool)
        lift = np.full(len(surface), np.nan)
        if fits.any():
            seal = seal_surface(
                surface[fits],
                rotations[fits],
                radius,
                frame.points,
                intrinsics,
                options.seal_gap_m,
                np.radians(options.seal_tilt_deg),
                options.seal_roughness_m,
            )
            flat[fits], lift[fits] = seal.ok, seal.rim_lift_m
        detection = target.detection
        if sideways and flat.any():
            corners = detection.cuboid.corners
            flat[flat] = side_path_free(
                surface[flat],
                rotations[flat],
                self.gripper.tool_radius_m(),
                corners[np.argmin(corners @ frame.up)],
                frame.up,
                frame.free_space,
                intrinsics,
                options.side_clearance_m,
                options.descent_m,
            )
        if detection.mesh is not None and detection.pose is not None and flat.any():
            scene, pose = self.scenes.model(detection)
            flat[flat] = seal_on_model(
                scene,
                pose,
                surface[flat],
                rotations[flat],
                radius,
                options.seal_gap_m,
                np.radians(options.seal_tilt_deg),
            )
        return SuctionChecks(fits & flat, lift)

    def _suction(
        self,
        target: ScoredObject,
        faces: list[Face],
        candidates: Candidates,
        frame: _Frame,
        clock: StageClock,
        sideways: bool = False,
    ) -> ModalityGrasps:
        """Stages 4-6 for suction candidates: the cup fits the face's visible region and seals on the
        measured surface (and the CAD model when there is one), then scores (eqs. 5, 6); `sideways`
        (side faces), the tool also has room on its way in."""
        options = self.options
        candidates, surface, counts = self._visible_on_surface(target, faces, candidates, frame, clock)
        if sideways:
            turned = squared_to_surface(
                surface,
                candidates.rotations,
                self.gripper.cup_diameters_m[0] / 2,
                frame.points,
                frame.intrinsics,
                np.radians(options.seal_tilt_deg),
            )
            candidates = replace(candidates, rotations=turned)
        clock.lap("refinement")
        checks = self._suction_checks(
            target, faces, candidates.face, surface, candidates.rotations, frame, sideways
        )
        feasible = checks.feasible
        counts["suction_feasible"] = int(feasible.sum())
        clock.lap("feasibility")
        numerosity = feasible.sum() / max(counts["suction_candidates"], 1)
        barycenter = barycenter_scores(candidates.offsets, candidates.face_radius)
        totals = grasp_totals(barycenter, numerosity, None, options.grasp_weights)
        flatness = flatness_scores(checks.rim_lift_m, options.seal_gap_m) if sideways else None
        if flatness is not None:
            totals = totals + options.side_flatness_weight * flatness
        grasps, on_faces = [], []
        for i in [i for i in np.argsort(-totals, kind="stable") if feasible[i]]:
            scores = {"barycenter": float(barycenter[i]), "numerosity": float(numerosity)}
            if flatness is not None:
                scores["flatness"] = float(flatness[i])
            grasps.append(
                self._grasp(
                    [target],
                    "suction",
                    surface[i],
                    candidates.rotations[i],
                    float(totals[i]),
                    surface[i][None],
                    scores,
                )
            )
            on_faces.append(int(candidates.face[i]))
            if options.max_grasps_per_object and len(grasps) >= options.max_grasps_per_object:
                break
        return ModalityGrasps(grasps, on_faces, counts)

    def _double_suction(self, target: ScoredObject, face: Face, frame: _Frame) -> Grasp | None:
        """Both cups on the face's major axis, dim / 4 either side of the centre (Fig. 7)."""
        view, intrinsics = target.view, frame.intrinsics
        major = face.major_axis
        quarter = max(face.dims) / 4
        planned = np.array([face.center + quarter * major, face.center - quarter * major])
        pixels = pixels_of(intrinsics, planned)
        if not view.lookup(view.visible, pixels).all():
            return None
        cups = surface_points(planned, np.repeat(face.normal[None], 2, axis=0), view, pixels)
        approach = -face.normal
        rotation = grasp_frame(np.cross(major, approach), approach)
        rotations = np.repeat(rotation[None], 2, axis=0)
        if not self._suction_checks(
            target, [face], np.full(2, face.index), cups, rotations, frame
        ).feasible.all():
            return None
        joints = None
        if self.fingers.has_fingers:
            joints = self.fingers.cups(
                float(np.linalg.norm(cups[0] - cups[1])), float((cups[0] - cups[1]) @ approach)
            )
            if joints is None:
                return None
        scores = {"barycenter": 1.0, "numerosity": 1.0}
        return self._grasp(
            [target],
            "double_suction",
            cups.mean(axis=0),
            rotation,
            1.0,
            cups,
            scores,
            cup_pattern=[1, 1],
            joints=joints,
        )

    def _magnetic(
        self, objects: list[ScoredObject], regions: list[MetalRegion], up: np.ndarray
    ) -> dict[int, list[Grasp]]:
        """A magnetic grasp on each thin, small metal region, by the index of the object that owns it
        (the first whose silhouette holds the region's pixel or whose cuboid holds its point)."""
        options = self.options
        approach = -up
        found: dict[int, list[Grasp]] = defaultdict(list)
        for region in regions:
            if region.thickness_m > options.magnet_max_height_m or region.size_m > options.magnet_max_size_m:
                continue
            owner = next(
                (
                    k
                    for k, r in enumerate(objects)
                    if r.view.lookup(r.view.silhouette, np.array([region.pixel]))[0]
                    or r.detection.cuboid.contains(region.point[None], tol=MAGNET_OWNER_MARGIN_M)[0]
                ),
                None,
            )
            if owner is None:
                continue
            axis = region.direction - (region.direction @ approach) * approach
            rotation = grasp_frame(axis / np.linalg.norm(axis), approach)
            scores = {"thickness_m": region.thickness_m, "size_m": region.size_m}
            found[owner].append(
                self._grasp(
                    [objects[owner]], "magnetic", region.point, rotation, 1.0, region.point[None], scores
                )
            )
        return dict(found)

    def _double_object(self, planned: list[ObjectGrasps], frame: _Frame) -> list[Grasp]:
        """Two free objects side by side (cuboids at most `pair_gap_m` apart, sharing at most
        `pair_max_overlap` of the smaller one's volume), one cup on each upward face; IK absorbs the
        height difference. Both cups come in along one approach, between the two faces' own, so each
        must seal on the measured surface along that approach too."""
        options = self.options
        radius = self.gripper.cup_diameters_m[0] / 2
        pairs = []
        free = [p for p in planned if p.target.free and p.best_suction]
        for a_index, a in enumerate(free):
            for b in free[a_index + 1 :]:
                box_a, box_b = a.target.detection.cuboid, b.target.detection.cuboid
                if not cuboids_intersect(box_a, box_b, tolerance=options.pair_gap_m):
                    continue
                shared = intersection_volume(box_a, box_b)
                if shared > options.pair_max_overlap * min(box_a.volume, box_b.volume):
                    continue  # one object in two parts
                cup_a = max(a.best_suction.values(), key=lambda g: g.scores["barycenter"])
                cup_b = max(b.best_suction.values(), key=lambda g: g.scores["barycenter"])
                pa, pb = cup_a.position, cup_b.position
                approach = cup_a.approach + cup_b.approach
                approach /= np.linalg.norm(approach)
                tilts = [np.arccos(np.clip(c.approach @ approach, -1, 1)) for c in (cup_a, cup_b)]
                if max(tilts) > np.radians(options.seal_tilt_deg) / 2:
                    continue  # one approach cannot suit both faces
                across = (pb - pa) - ((pb - pa) @ approach) * approach
                separation = float(np.linalg.norm(across))
                if separation > self.gripper.max_opening_m or separation < 1e-6:
                    continue
                # the binormal lies across the approach, so the fingers, not a tilt, take up the height
                binormal = across / separation
                axis = np.cross(binormal, approach)
                rotation = np.column_stack([axis, binormal, approach])
                seal = seal_surface(
                    np.array([pa, pb]),
                    np.repeat(rotation[None], 2, axis=0),
                    radius,
                    frame.points,
                    frame.intrinsics,
                    options.seal_gap_m,
                    np.radians(options.seal_tilt_deg),
                    options.seal_roughness_m,
                )
                if not seal.ok.all():
                    continue  # a cup tilted off its surface by the shared approach
                joints = self.fingers.cups(separation, float((pb - pa) @ approach))
                if joints is None:
                    continue
                pairs.append(
                    self._grasp(
                        [a.target, b.target],
                        "double_object_suction",
                        (pa + pb) / 2,
                        rotation,
                        (cup_a.score + cup_b.score) / 2,
                        np.array([pa, pb]),
                        {"height_difference_m": float(abs((pb - pa) @ approach))},
                        cup_pattern=[1, 1],
                        joints=joints,
                    )
                )
        return sorted(pairs, key=lambda g: (-g.scores["object_total"], -g.score))


@dataclass(frozen=True)
class _Ground:
    """Which way is up (a unit vector in the camera frame), where it came from ("world", "table_plane"
    or "camera"), and the table's height along it (None where no level table plane was found)."""

    up: np.ndarray
    source: str
    table_height: float | None


def _ground(capture: Capture, points: np.ndarray) -> _Ground:
    """Up is world +z when the capture knows its pose; else the normal of the table plane fitted to
    the depth (a camera looking obliquely at a table, as in YCB-Video); else the camera's -z. The
    table is the dominant plane, level with up (within `SegmentOptions.plane_max_tilt_deg`).

    points : (H, W, 3) float, the capture's depth back-projected."""
    options = SegmentOptions()
    try:
        plane = fit_table_plane(points, capture.valid_depth, capture.T_world_camera, options)
    except ValueError:
        plane = None
    if capture.T_world_camera is not None:
        up, source = camera_up(capture.T_world_camera), "world"
    elif plane is not None:
        up, source = plane[:3], "table_plane"
    else:
        up, source = camera_up(None), "camera"
    level = plane is not None and float(plane[:3] @ up) > np.cos(np.radians(options.plane_max_tilt_deg))
    height = -float(plane[3]) / float(plane[:3] @ up) if plane is not None and level else None
    return _Ground(up, source, height)


def _face(faces: list[Face], index: int) -> Face:
    return next(f for f in faces if f.index == index)


def _metallic_mask(
    detections: list[Detection], given: np.ndarray | None, capture: Capture
) -> np.ndarray | None:
    """The material mask: given explicitly, else the union of metallic detections' masks, else the
    capture's own (a material segmentation stored with the recording)."""
    if given is not None:
        return np.asarray(given, bool)
    masked = [d for d in detections if d.mask is not None]
    if masked:
        union = np.zeros(capture.depth.shape, bool)
        for detection in masked:
            if detection.metallic:
                union |= np.asarray(detection.mask, bool)
        return union
    return capture.metallic_mask


def _ranked(planned: list[ObjectGrasps], pairs: list[Grasp], options: MultimodalOptions) -> list[Grasp]:
    """Best first: a double-object pick when preferred, then objects free-first by total score (those
    cut by the image border after all others, with `truncated="last"`), each object's grasps by
    preference tier and score (the target's best grasp is rank 0); sideways suction after every grasp
    from above."""
    ordered = sorted(
        planned,
        key=lambda p: (
            options.truncated == "last" and p.target.detection.truncated,
            not p.target.free,
            -p.target.scores["total"],
        ),
    )
    grasps = list(pairs) if options.prefer_double_object else []
    sideways: list[Grasp] = []
    for result in ordered:
        tiered = sorted(result.tiered, key=lambda tg: (tg[0], -tg[1].score))
        grasps += [g for tier, g in tiered if tier < SIDE_TIER]
        sideways += [g for tier, g in tiered if tier >= SIDE_TIER]
    if not options.prefer_double_object:
        grasps += pairs
    return grasps + sideways
