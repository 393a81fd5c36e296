"""Peak memory of one process per stage on 640x480 captures (and the 1280x720 GraspNet frame): each
command runs in its own child process and its maximum resident set size is read back.

Usage: .venv/bin/python benchmarks/memory.py
Target: under 1.5 GB per process for a 640x480 capture.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
DEMO = ROOT / "graspctl" / "data" / "demo"


def peak_mb(args: list[str]) -> float:
    """The child's peak resident memory in MB (ru_maxrss of the command's own process)."""
    code = (
        "import resource, sys, runpy; sys.argv = ['graspctl'] + sys.argv[1:];"
        "from graspctl.cli.app import main\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "print('PEAK', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
    )
    result = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=False)
    peak = [line for line in result.stdout.splitlines() if line.startswith("PEAK")]
    if not peak:
        raise SystemExit(f"{' '.join(args)} failed: {result.stderr.strip()[-300:]}")
    return int(peak[-1].split()[1]) / 1024


def main() -> None:
    with tempfile.TemporaryDirectory() as out:
        runs = {
            "segment tabletop (640x480)": ["segment", str(DEMO / "tabletop"), "-o", f"{out}/d", "-q"],
            "plan multimodal hcg tabletop": [
                "plan",
                str(DEMO / "tabletop"),
                "--gt-detections",
                "--gripper",
                "hcg",
                "-o",
                f"{out}/g",
                "-q",
            ],
            "plan msc-net bin (640x480)": [
                "plan",
                str(DEMO / "msc-bin"),
                "--planner",
                "msc-net",
                "--gripper",
                "msc4",
                "-o",
                f"{out}/n",
                "-q",
            ],
            "segment YCB-Video (640x480)": ["segment", str(SHARED / "ycb-video"), "-o", f"{out}/y", "-q"],
            "segment GraspNet (1280x720)": [
                "segment",
                str(SHARED / "graspnet-example"),
                "-o",
                f"{out}/k",
                "-q",
            ],
        }
        print(f"{'stage':40s} peak MB")
        for name, args in runs.items():
            print(f"{name:40s} {peak_mb(args):8.0f}")


if __name__ == "__main__":
    main()
