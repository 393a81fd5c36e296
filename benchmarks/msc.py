"""The multi-cup paper's Table I on a held-out `msc-bin` test split: planning accuracy and time per
640x480 image for the single-cup baseline, the footprint baseline, the geometric planner and
MultipleCupSuctionNet (the checkpoint that ships with graspctl unless --checkpoint is given).

A prediction is a true positive when at least one active cup of the rank-0 grasp seals on its target
under the ground-truth meshes (`graspctl evaluate`'s multi-cup check). Time is the planner's call on a
loaded capture: RGB-D in, grasp pose and cup pattern out (the geometric planner also takes the labelled
instance masks, as it does when it labels training data).

Usage: .venv/bin/python benchmarks/msc.py [--data DIR] [--count 260] [--seed 2000] [--checkpoint F]
(DIR is made with `graspctl synth --preset msc-bin` when it does not exist.)
Targets: msc-net at least 90 % and at most 0.15 s per image on the 2-core reference machine (the paper:
80.1 %, 0.47 s on a GPU); msc-footprint well under the paper's 5.6 s.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from graspctl.grippers.registry import load_gripper
from graspctl.io.sources import open_captures
from graspctl.pipeline.gt_detections import detections_from_labels
from graspctl.pipeline.msc.footprint import FootprintPlanner
from graspctl.pipeline.msc.geometric import MscPlanner
from graspctl.pipeline.msc.net.options import NetOptions
from graspctl.pipeline.msc.net.planner import NetPlanner
from graspctl.pipeline.msc.single_cup import SingleCupPlanner
from graspctl.reports.grasp_checks import CheckOptions, GroundTruthScene, check_grasp
from graspctl.synth.generate import SynthOptions, write_dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("out/bench/msc-test"))
    parser.add_argument("--count", type=int, default=260)
    parser.add_argument("--seed", type=int, default=2000)
    parser.add_argument("--checkpoint", type=Path, default=None)
    args = parser.parse_args()
    if not args.data.exists():
        write_dataset(args.data, SynthOptions("msc-bin", args.count, seed=args.seed))
    gripper = load_gripper("msc4")
    checkpoint = None if args.checkpoint is None else str(args.checkpoint)
    planners = [
        ("msc-single", "1 cup", "depth", SingleCupPlanner(gripper)),
        ("msc-footprint", "4 cups", "depth", FootprintPlanner(gripper)),
        ("msc", "4 cups", "RGB-D + masks", MscPlanner(gripper)),
        ("msc-net", "4 cups", "RGB-D", NetPlanner(gripper, NetOptions(checkpoint=checkpoint))),
    ]
    captures = list(open_captures(args.data).captures())
    scenes = [GroundTruthScene(c.labels, args.data) for c in captures]
    options = CheckOptions()
    print(f"{len(captures)} images of {args.data}")
    header = f"{'planner':14s} {'gripper':7s} {'input':14s} {'accuracy':>16s} {'off-target':>10s}"
    print(f"{header} {'median s':>9s} {'mean s':>7s}")
    for name, cups, inputs, planner in planners:
        needs_masks = name == "msc"
        first = captures[0]
        planner.plan(
            first, detections_from_labels(first.labels, first.instance_mask) if needs_masks else None
        )
        hits = off = 0
        times = []
        for capture, scene in zip(captures, scenes, strict=True):
            detections = (
                detections_from_labels(capture.labels, capture.instance_mask) if needs_masks else None
            )
            start = time.perf_counter()
            plan = planner.plan(capture, detections)
            times.append(time.perf_counter() - start)
            if plan.best is None:
                continue
            verdict = check_grasp(plan.best, scene, gripper, options)
            hits += verdict.valid
            off += verdict.off_target
        n = len(captures)
        accuracy = f"{100 * hits / n:5.1f}% ({hits}/{n})"
        print(
            f"{name:14s} {cups:7s} {inputs:14s} {accuracy:>16s} {100 * off / n:9.1f}% "
            f"{np.median(times):9.3f} {np.mean(times):7.3f}"
        )


if __name__ == "__main__":
    main()
