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


def _child(fault: dict, pipes: tuple[int, int]) -> None:
    """In the forked child: limits, redirections (to pipes, which no file size limit touches), then
    the command; never returns."""
    code = 3
    try:
        for fd, target in zip((1, 2), pipes, strict=True):
            os.dup2(target, fd)
            os.close(target)
        limit = _mapped_bytes() + MEMORY_HEADROOM
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        if fault.get("file_size_limit"):  # a disk that fills: writes past this many bytes fail (EFBIG)
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            size = fault["file_size_limit"]
            resource.setrlimit(resource.RLIMIT_FSIZE, (size, size))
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


def run_corpus(faults: list[dict]) -> list[dict]:
    """Each fault's exit code, stdout, stderr, peak memory and time, in corpus order."""
    import graspctl.cli.app  # noqa: F401  (imported here once, so that every fork starts warm)

    results: dict[int, dict] = {}
    running: dict[int, _Run] = {}
    queue = list(enumerate(faults))
    while queue or running:
        while queue and len(running) < PARALLEL:
            index, fault = queue.pop(0)
            (out_read, out_write), (err_read, err_write) = os.pipe(), os.pipe()
            pid = os.fork()
            if pid == 0:
                os.close(out_read)
                os.close(err_read)
                _child(fault, (out_write, err_write))
            os.close(out_write)
            os.close(err_write)
            running[pid] = _Run(index, time.monotonic(), {out_read: bytearray(), err_read: bytearray()})
        for run in running.values():
            run.drain()
        pid, status, usage = os.wait4(-1, os.WNOHANG)
        if pid == 0:
            for child, run in running.items():
                if time.monotonic() - run.started > TIME_LIMIT_S:
                    os.kill(child, signal.SIGKILL)
            time.sleep(0.01)
            continue
        run = running.pop(pid)
        run.drain(until_closed=True)
        stdout, stderr = (bytes(b).decode(errors="replace") for b in run.output.values())
        code = os.waitstatus_to_exitcode(status)
        results[run.index] = {
            "name": faults[run.index]["name"],
            "rc": code,
            "stdout": stdout,
            "stderr": stderr,
            "max_rss_mb": usage.ru_maxrss / 1024,
            "seconds": time.monotonic() - run.started,
            "timed_out": code == -signal.SIGKILL,
        }
    return [results[i] for i in range(len(faults))]


class _Run:
    """A running fault: its corpus index, start time and what it has written to its two pipes."""

    def __init__(self, index: int, started: float, output: dict[int, bytearray]) -> None:
        self.index, self.started, self.output = index, started, output
        for fd in output:
            os.set_blocking(fd, False)

    def drain(self, until_closed: bool = False) -> None:
        for fd, buffer in self.output.items():
            while True:
                try:
                    chunk = os.read(fd, 65536)
                except BlockingIOError:
                    if until_closed:
                        time.sleep(0.001)
                        continue
                    break
                except OSError:
                    break
                if not chunk:
                    break
                buffer += chunk
        if until_closed:
            for fd in self.output:
                os.close(fd)


def main() -> None:
    corpus, results = Path(sys.argv[1]), Path(sys.argv[2])
    faults = json.loads(corpus.read_text())
    done = run_corpus(faults)
    results.write_text(json.dumps(done, indent=1))


if __name__ == "__main__":
    main()
