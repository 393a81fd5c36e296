"""Spheres planner time per object on the six real three-view objects (registered once, outside the
timing): Panda with the paper's 64 orientation samples (24 distinct) and Allegro with its 5832 (2916
distinct), each times 1000 position samples, every candidate evaluated, then the closing stage (the
best candidates closed on the full cloud until one holds, for the Allegro also at 5 of its 6 poses
shifted by 3 mm; `--no-close` leaves it out). Each object is planned `--repeats` times and the run of
median total time is shown (a 2-core machine's background work moves single timings by 20-40 %).

Usage: .venv/bin/python benchmarks/spheres.py [--objects banana,mug] [--repeats 3]
Target: Panda at most 0.1 s and Allegro at most 10 s per object on the 2-core reference machine.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from graspctl.core.grasp import GraspPlan
from graspctl.grippers.registry import load_gripper
from graspctl.pipeline.spheres.planner import SpheresPlanner, object_clouds
from graspctl.pipeline.spheres.search import SpheresOptions

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "sorour-3view"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default="")
    parser.add_argument("--grippers", default="panda,allegro")
    parser.add_argument("--no-close", action="store_true", help="the paper's search alone")
    parser.add_argument("--repeats", type=int, default=3, help="plans per object; the median is shown")
    args = parser.parse_args()
    wanted = {o for o in args.objects.split(",") if o}
    clouds = [c for c in object_clouds(DATA) if not wanted or c.name in wanted]
    options = SpheresOptions(close_check=not args.no_close)
    planners = {g: SpheresPlanner(load_gripper(g), options) for g in args.grippers.split(",")}
    header = f"{'object':18s} {'gripper':8s} {'candidates':>10s} {'free':>8s} {'closed':>6s} {'time s':>7s}"
    print(f"{header}  (collision s, metrics s, closing s)")
    for cloud in clouds:
        for name, planner in planners.items():
            plans = sorted((planner.plan(cloud) for _ in range(max(1, args.repeats))), key=_total)
            plan = plans[len(plans) // 2]
            t = plan.timing_s
            scores = plan.objects[0]["scores"]
            print(
                f"{cloud.name:18s} {name:8s} {scores['candidates']:10d} {scores['collision_free']:8d} "
                f"{scores.get('closed', 0):6d} {t['total']:7.3f}  "
                f"({t['collision']:.3f}, {t['metrics']:.3f}, {t.get('closing', 0.0):.3f})"
            )


def _total(plan: GraspPlan) -> float:
    return plan.timing_s["total"]


if __name__ == "__main__":
    main()
