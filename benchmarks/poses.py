"""Pose estimation accuracy and time per capture: synthetic datasets made by `graspctl synth` (their own
mesh folder as the known models), with the labelled masks as detections (the pose stage alone) and
with `segment`'s; then the real YCB-Video frame with the YCB meshes. Accuracy: the share of labelled
objects more than half visible whose estimated model at its estimated pose lies within ADD-S 1 cm of
the labelled mesh at the labelled pose (a detection is matched to the label its mask overlaps most).

Usage: .venv/bin/python benchmarks/poses.py --data /tmp/pt --data /tmp/pd [--captures 8] [--threads N]
(detections estimated N at once; by default as many as this process has cores, as `estimate-poses -j 1`)
Target (issue #19): ADD-S under 1 cm for >= 85 % (tabletop, dense), >= 70 % (bin); <= 0.5 s per
capture with 10 detections and 20 candidate models.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from graspctl.core.capture import Capture
from graspctl.core.detection import Detection
from graspctl.io.mesh_files import read_mesh
from graspctl.io.sources import open_captures
from graspctl.pipeline.gt_detections import detections_from_labels
from graspctl.pipeline.pose_batch import detection_threads
from graspctl.pipeline.pose_estimation import ModelLibrary, PoseResult, estimate_poses
from graspctl.pipeline.segmentation import segment

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, action="append", default=[])
    parser.add_argument("--captures", type=int, default=8)
    parser.add_argument("--threads", type=int, default=detection_threads(1), help="detections at once")
    args = parser.parse_args()
    print(
        f"{'input':28s} {'objects':>7s} {'ADD-S<1cm':>9s} {'class ok':>8s} {'median s':>9s} {'p95 s':>7s} "
        f"{'dets':>5s} {'models':>6s}"
    )
    for data in args.data:
        library = ModelLibrary([data / "meshes"])
        captures = list(open_captures(data).captures())[: args.captures]
        for source in ("labelled masks", "segment"):
            _report(f"{data.name} ({source})", captures, library, source, data, args.threads)
    ycb = SHARED / "ycb-video"
    if ycb.is_dir():
        library = ModelLibrary([SHARED / "ycb-meshes"])
        _report(
            "ycb-video (real, masks)",
            list(open_captures(ycb).captures()),
            library,
            "labelled masks",
            ycb,
            args.threads,
        )


def _report(
    name: str, captures: list[Capture], library: ModelLibrary, source: str, data: Path, threads: int
) -> None:
    judged = good = right = 0
    times, counts = [], []
    for capture in captures:
        detections = _detections(capture, source)
        start = time.perf_counter()
        result = estimate_poses(capture, detections, library, threads=threads)
        times.append(time.perf_counter() - start)
        counts.append(len(detections))
        for outcome in _judge(capture, result, library, data):
            judged += 1
            good += outcome[0]
            right += outcome[1]
    print(
        f"{name:28s} {judged:7d} {good / max(judged, 1):9.2f} {right / max(judged, 1):8.2f} "
        f"{np.median(times):9.2f} {np.percentile(times, 95):7.2f} {np.mean(counts):5.1f} {len(library):6d}"
    )


def _detections(capture: Capture, source: str) -> list[Detection]:
    if source == "segment":
        return segment(capture).detections
    assert capture.labels is not None
    return [
        replace(d, pose=None, mesh=None, class_name="unknown")
        for d in detections_from_labels(capture.labels, capture.instance_mask)
    ]


def _judge(
    capture: Capture, result: PoseResult, library: ModelLibrary, data: Path
) -> list[tuple[bool, bool]]:
    """(within ADD-S 1 cm, class right) per labelled object more than half visible that has a model."""
    assert capture.labels is not None and capture.instance_mask is not None
    outcomes = []
    for obj in capture.labels.objects:
        known = obj.class_name.split("_", 1)[-1] in library.models or obj.class_name in library.models
        if obj.pose is None or not obj.mesh or not known:
            continue  # real labels give no visible share: their objects with a model are judged
        if obj.visible_fraction is not None and obj.visible_fraction <= 0.5:
            continue
        own = capture.instance_mask == obj.instance_id
        overlaps = [int((d.mask & own).sum()) if d.mask is not None else 0 for d in result.detections]
        best = int(np.argmax(overlaps)) if overlaps and max(overlaps) > 0 else None
        estimate = result.estimates[best] if best is not None else None
        if estimate is None or estimate.pose is None or estimate.model is None:
            outcomes.append((False, False))
            continue
        truth = _truth_points(obj.mesh, obj.pose, data)
        model = library.models[estimate.model]
        placed = model.points @ estimate.pose[:3, :3].T + estimate.pose[:3, 3]
        adds = float(cKDTree(placed).query(truth)[0].mean())
        outcomes.append(
            (
                adds < 0.01,
                estimate.model == obj.class_name.split("_", 1)[-1] or estimate.model == obj.class_name,
            )
        )
    return outcomes


def _truth_points(mesh: str, pose: np.ndarray, data: Path) -> np.ndarray:
    path = data / mesh
    points = np.loadtxt(path) if path.suffix == ".xyz" else read_mesh(path)[0]
    return points @ pose[:3, :3].T + pose[:3, 3]


if __name__ == "__main__":
    main()
