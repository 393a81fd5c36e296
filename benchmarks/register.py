"""Registration time per object on the six real three-view sets (about 100k points per view), with reading.

Usage: .venv/bin/python benchmarks/register.py
Target: at most 1 s per object on the 2-core reference machine.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from graspctl.io.threeview import find_sets, read_three_view
from graspctl.pipeline.registration import ViewSet, register

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "sorour-3view"


def main() -> None:
    register(ViewSet("warm-up", *_views("banana")))
    header = f"{'object':18s} {'read s':>7s} {'register s':>10s} {'total s':>8s}"
    print(f"{header}  RMSE mm raw -> refined (per view pair)")
    for name in find_sets(DATA):
        start = time.perf_counter()
        views = _views(name)
        read = time.perf_counter() - start
        result = register(ViewSet(name, *views))
        total = time.perf_counter() - start
        rmse = ", ".join(f"{e.initial_rmse_m * 1e3:.2f}->{e.inlier_rmse_m * 1e3:.2f}" for e in result.edges)
        print(f"{name:18s} {read:7.2f} {total - read:10.2f} {total:8.2f}  {rmse}")


def _views(name: str):
    views = read_three_view(DATA, name)
    return views.views, views.T_ref_view, views.reference_view


if __name__ == "__main__":
    main()
