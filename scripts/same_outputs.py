"""Do this tree and an earlier commit write the same files on the bundled scenes?

Usage: .venv/bin/python scripts/same_outputs.py COMMIT

Checks out COMMIT into a temporary git worktree, runs segment, plan (every planner on its demo scene,
ground-truth and segment detections) and register-views with both trees, and compares every JSON
output after dropping what may differ between runs: timing fields (`timing_s`, `time_s`, seconds) and
the request record (`request`, which names the tree's own version and paths). Numbers count as the
same within a relative 1e-9: Open3D's registration is multi-threaded and differs from run to run in the
last bits. Exit 1 on a difference, naming the file and the first differing key.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "graspctl" / "data" / "demo"
VOLATILE = {"timing_s", "time_s", "request", "seconds", "elapsed_s"}
RUNS = [
    ["segment", DEMO / "tabletop"],
    ["segment", DEMO / "bin"],
    ["plan", DEMO / "tabletop", "--gt-detections"],
    ["plan", DEMO / "tabletop", "--detections", "@00-segment"],  # the first run's detections
    ["plan", DEMO / "dense", "--gt-detections", "--gripper", "panda"],
    ["plan", DEMO / "metallic", "--gt-detections"],
    ["plan", DEMO / "double", "--gt-detections", "--gripper", "schmalz"],
    ["plan", DEMO / "msc-bin", "--planner", "msc", "--gripper", "msc4", "--gt-detections"],
    ["plan", DEMO / "msc-bin", "--planner", "msc-single", "--gripper", "msc4"],
    ["plan", DEMO / "msc-bin", "--planner", "msc-footprint", "--gripper", "msc4"],
    ["plan", DEMO / "msc-bin", "--planner", "msc-net", "--gripper", "msc4"],
    ["plan", DEMO / "single-3view", "--planner", "spheres", "--gripper", "panda"],
    ["register-views", DEMO / "single-3view"],
]


def _stable(value: object) -> object:
    if isinstance(value, dict):
        return {k: _stable(v) for k, v in sorted(value.items()) if k not in VOLATILE}
    if isinstance(value, list):
        return [_stable(v) for v in value]
    return value


def same_values(a: object, b: object) -> bool:
    """Equal JSON-like structures whose numbers agree within a relative 1e-9 (absolute 1e-12)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same_values(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same_values(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) or isinstance(b, float):
        return (
            isinstance(a, int | float)
            and isinstance(b, int | float)
            and math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
        )
    return a == b


def _first_difference(a: object, b: object, where: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if not same_values(a.get(key), b.get(key)):
                return _first_difference(a.get(key), b.get(key), f"{where}.{key}")
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if not same_values(x, y):
                return _first_difference(x, y, f"{where}[{i}]")
    return f"{where or '.'}: {str(a)[:80]} != {str(b)[:80]}"


def _run_all(tree: Path, out: Path) -> None:
    for index, args in enumerate(RUNS):
        target = out / f"{index:02d}-{args[0]}"
        args = [str(out / a[1:]) if str(a).startswith("@") else str(a) for a in args]
        command = [sys.executable, "-m", "graspctl", *args, "-o", str(target)]
        if args[0] != "register-views":
            command.append("-q")
        env = os.environ | {"PYTHONPATH": str(tree)}
        subprocess.run(command, cwd=tempfile.gettempdir(), env=env, check=True, capture_output=True)


def main() -> int:
    commit = sys.argv[1]
    with tempfile.TemporaryDirectory() as work:
        old_tree = Path(work) / "old"
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(old_tree), commit],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        try:
            _run_all(old_tree, Path(work) / "before")
            _run_all(ROOT, Path(work) / "after")
            before, after = Path(work) / "before", Path(work) / "after"
            names = sorted(p.relative_to(before) for p in before.rglob("*.json"))
            names_after = sorted(p.relative_to(after) for p in after.rglob("*.json"))
            differences = [f"only in one run: {n}" for n in sorted(set(names) ^ set(names_after))]
            for name in names:
                if name not in names_after:
                    continue
                a = _stable(json.loads((before / name).read_text()))
                b = _stable(json.loads((after / name).read_text()))
                if not same_values(a, b):
                    differences.append(f"{name}: {_first_difference(a, b)}")
            print(f"{len(names)} files compared against {commit}: {len(differences)} differ")
            for line in differences:
                print("  " + line)
            return 1 if differences else 0
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old_tree)], cwd=ROOT, check=False)


if __name__ == "__main__":
    sys.exit(main())
