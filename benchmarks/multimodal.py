"""Multimodal planning time per 640x480 scene with 10 objects, visibility included.

Scenes: synthetic tabletop and bin scenes holding 10 objects each (YCB scans and parametric shapes),
planned with the hcg gripper (all five modalities) from ground-truth detections, once with their CAD
models (visibility by model rendering, CAD contact and seal checks) and once as bare cuboids; then the
real YCB-Video frame. Model loading happens once per run and is left out (a warm-up plan).

Usage: .venv/bin/python benchmarks/multimodal.py [--scenes 20]
Target: at most 0.2 s per scene on the 2-core reference machine (the paper reports 1.8 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from graspctl.grippers.registry import load_gripper
from graspctl.io.sources import open_captures
from graspctl.pipeline.gt_detections import detections_from_labels
from graspctl.pipeline.multimodal import MultimodalPlanner
from graspctl.synth.generate import SynthOptions, write_dataset

YCB_VIDEO = Path(__file__).resolve().parents[2] / "shared" / "data" / "ycb-video"


def _time(planner: MultimodalPlanner, inputs) -> tuple[list[float], dict[str, list[float]], list[int]]:
    planner.plan(*inputs[0])  # warm-up: loads the models
    totals, stages, objects = [], {}, []
    for capture, detections in inputs:
        start = time.perf_counter()
        plan = planner.plan(capture, detections)
        totals.append(time.perf_counter() - start)
        objects.append(len(detections))
        for stage, seconds in plan.timing_s.items():
            stages.setdefault(stage, []).append(seconds)
    return totals, stages, objects


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20)
    args = parser.parse_args()
    hcg = load_gripper("hcg")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in ("tabletop", "bin"):
            folder = write_dataset(
                Path(tmp) / preset, SynthOptions(preset, args.scenes, seed=11, per_scene=10)
            )
            captures = list(open_captures(folder).captures())
            with_models = [(c, detections_from_labels(c.labels, c.instance_mask)) for c in captures]
            cuboids = [(c, [dataclasses.replace(d, mesh=None) for d in ds]) for c, ds in with_models]
            rows.append((f"{preset} + CAD", _time(MultimodalPlanner(hcg, mesh_root=folder), with_models)))
            rows.append((f"{preset} cuboids", _time(MultimodalPlanner(hcg), cuboids)))
    if YCB_VIDEO.is_dir():
        capture = next(open_captures(YCB_VIDEO).captures())
        real = [(capture, detections_from_labels(capture.labels, capture.instance_mask))] * 5
        rows.append(("ycb-video (real)", _time(MultimodalPlanner(hcg), real)))
    header = f"{'input':18s} {'scenes':>6s} {'objects':>7s} {'median s':>9s} {'p95 s':>7s}"
    print(f"{header}  slowest stages (median s)")
    for name, (totals, stages, objects) in rows:
        medians = {k: float(np.median(v)) for k, v in stages.items() if k != "total"}
        top = ", ".join(f"{k} {v:.3f}" for k, v in sorted(medians.items(), key=lambda kv: -kv[1])[:3])
        print(
            f"{name:18s} {len(totals):6d} {np.mean(objects):7.1f} {np.median(totals):9.3f} "
            f"{np.percentile(totals, 95):7.3f}  {top}"
        )


if __name__ == "__main__":
    main()
