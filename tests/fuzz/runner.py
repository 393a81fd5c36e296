"""Runs a corpus of faults through the `graspctl` command, each in a forked child with a memory limit
and a time limit, and writes what each one did.

Usage: python -m tests.fuzz.runner CORPUS.json RESULTS.json

The parent imports graspctl and its native libraries once (without running any of them, so that the
forks inherit no threads); each child sets `RLIMIT_AS` to what it has mapped plus `MEMORY_HEADROOM`,
points its stdout and stderr at files, and calls the command's `main` as the console script would.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import sys
import time
from pathlib import Path

MEMORY_HEADROOM = 3 << 30  # bytes a fault may map beyond the imported libraries
TIME_LIMIT_S = 90.0
PARALLEL = 2


def _mapped_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    return 0


def _child(fault: dict, out_dir: Path) -> None:
    """In the forked child: limits, redirections, then the command; never returns."""
    code = 3
    try:
        limit = _mapped_bytes() + MEMORY_HEADROOM
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        for fd, name in ((1, "stdout"), (2, "stderr")):
            target = os.open(out_dir / name, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(target, fd)
            os.close(target)
        sys.stdout = os.fdopen(1, "w", buffering=1, closefd=False)
        sys.stderr = os.fdopen(2, "w", buffering=1, closefd=False)
        os.environ.update(fault.get("env", {}))
        os.chdir(fault["cwd"])
        sys.argv = ["graspctl", *fault["args"]]
        from graspctl.cli.app import main

        main()
        code = 0
    except SystemExit as done:
        code = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
    except BaseException:  # an escaped exception: what a user would see is the traceback
        import traceback

        traceback.print_exc()
        code = 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def run_corpus(faults: list[dict], work: Path) -> list[dict]:
    """Each fault's exit code, stdout, stderr, peak memory and time, in corpus order."""
    import graspctl.cli.app  # noqa: F401  (imported here once, so that every fork starts warm)

    results: dict[int, dict] = {}
    running: dict[int, tuple[int, float, Path]] = {}
    queue = list(enumerate(faults))
    while queue or running:
        while queue and len(running) < PARALLEL:
            index, fault = queue.pop(0)
            out_dir = work / f"{index:04d}"
            out_dir.mkdir(parents=True, exist_ok=True)
            pid = os.fork()
            if pid == 0:
                _child(fault, out_dir)
            running[pid] = (index, time.monotonic(), out_dir)
        pid, status, usage = os.wait4(-1, os.WNOHANG)
        if pid == 0:
            for child, (_, started, _) in list(running.items()):
                if time.monotonic() - started > TIME_LIMIT_S:
                    os.kill(child, signal.SIGKILL)
            time.sleep(0.01)
            continue
        index, started, out_dir = running.pop(pid)
        code = os.waitstatus_to_exitcode(status)
        results[index] = {
            "name": faults[index]["name"],
            "rc": code,
            "stdout": (out_dir / "stdout").read_text(errors="replace"),
            "stderr": (out_dir / "stderr").read_text(errors="replace"),
            "max_rss_mb": usage.ru_maxrss / 1024,
            "seconds": time.monotonic() - started,
            "timed_out": code == -signal.SIGKILL,
        }
    return [results[i] for i in range(len(faults))]


def main() -> None:
    corpus, results = Path(sys.argv[1]), Path(sys.argv[2])
    faults = json.loads(corpus.read_text())
    done = run_corpus(faults, results.parent / "runs")
    results.write_text(json.dumps(done, indent=1))


if __name__ == "__main__":
    main()
