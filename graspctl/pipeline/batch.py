"""Running one stage over every capture of a source: a capture whose processing fails is reported and
the rest go on; finished outputs can be kept (`resume`), and captures can be spread over processes.

A task is a picklable callable turning a capture into the path of the file it wrote; with `jobs` > 1
each worker process gets its own copy (expensive state, such as a planner, is built there on first use).
The captures are read in this process and handed out in order, so the outputs do not depend on `jobs`.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from graspctl.core.capture import Capture
from graspctl.errors import CaptureFailure, InputError, OutputError
from graspctl.io.failures import write_failures
from graspctl.io.limits import MAX_PIXELS_VARIABLE, max_pixels
from graspctl.io.request import same_request
from graspctl.io.sources import open_captures
from graspctl.pipeline.workers import forked_pool


def check_size(capture: Capture, limit: int) -> None:
    """An InputError naming the capture's source when its image is larger than `limit` pixels."""
    width, height = capture.intrinsics.width, capture.intrinsics.height
    if width * height > limit:
        raise InputError(
            capture.source_path or capture.id,
            f"capture {capture.id} is {width}x{height}, over the {limit}-pixel limit "
            f"(set {MAX_PIXELS_VARIABLE} to raise it)",
        )


def cluster_executor(address: str) -> Executor:
    """A concurrent.futures executor over a running Dask distributed cluster (the scheduler's address,
    e.g. tcp://10.0.0.5:8786): the same per-capture tasks as local processes, on the cluster's workers."""
    try:
        from distributed import Client
    except ImportError:
        raise InputError(Path(address), "running on a cluster needs the 'distributed' package") from None
    try:
        client = Client(address, timeout=10)
    except (OSError, TimeoutError, ValueError) as err:
        raise InputError(Path(address), f"cannot reach the cluster ({err})") from None
    return client.get_executor()


@dataclass
class BatchResult:
    written: list[Path] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)  # (capture id, one-line reason)
    kept: list[str] = field(default_factory=list)  # captures whose finished output was kept (resume)


def run_per_capture(
    source: str | Path,
    process: Callable[[Capture], Path],
    on_capture: Callable[[str], None] | None = None,
    jobs: int = 1,
    finished: Callable[[str], bool] | None = None,
    executor: Executor | None = None,
) -> BatchResult:
    """`process` every capture of `source`; unreadable captures, and ValueErrors or InputErrors of
    `process` (a capture's own bad data), are recorded per capture and the batch goes on. Captures for
    which `finished(capture_id)` holds are skipped (their output is kept). The work goes to `executor`
    when one is given (a cluster's), else to `jobs` local processes."""
    result = BatchResult()
    limit = max_pixels()
    captures = open_captures(source)
    pool, own_pool = executor, False
    if pool is None and jobs > 1:
        pool, own_pool = forked_pool(jobs), True
    in_flight = 2 * (jobs if executor is None else max(jobs, 8))
    pending: dict[Future, str] = {}
    seen: set[str] = set()

    def settle() -> None:
        done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
        for future in done:
            capture_id = pending.pop(future)
            _record(result, capture_id, future.result())
            if on_capture:
                on_capture(capture_id)

    try:
        for capture in captures.captures(skip_failures=True):
            if isinstance(capture, CaptureFailure):
                result.failed.append((capture.capture_id, str(capture.error)))
                if on_capture:
                    on_capture(capture.capture_id)
                continue
            if capture.id in seen:  # its output would overwrite the first one's
                result.failed.append(
                    (capture.id, "capture id appears twice in the source; not processed again")
                )
                if on_capture:
                    on_capture(capture.id)
                continue
            seen.add(capture.id)
            try:
                check_size(capture, limit)
            except InputError as err:
                result.failed.append((capture.id, str(err)))
                if on_capture:
                    on_capture(capture.id)
                continue
            if finished is not None and finished(capture.id):
                result.kept.append(capture.id)
                if on_capture:
                    on_capture(capture.id)
                continue
            if pool is None:
                _record(result, capture.id, _attempt(process, capture))
                if on_capture:
                    on_capture(capture.id)
                continue
            pending[pool.submit(_attempt, process, capture)] = capture.id
            while len(pending) >= in_flight:  # a few captures in flight, not the whole source in memory
                settle()
        while pending:
            settle()
    finally:
        if own_pool and pool is not None:
            pool.shutdown(cancel_futures=True)
        captures.close()
    result.written.sort()
    return result


def _attempt(process: Callable[[Capture], Path], capture: Capture) -> Path | str:
    """The written path, or the one-line reason the capture failed."""
    try:
        return process(capture)
    except OutputError:
        raise  # a full disk fails every capture after it: the batch stops here
    except (ValueError, InputError) as err:
        return str(err).splitlines()[0] if str(err) else type(err).__name__


def _record(result: BatchResult, capture_id: str, outcome: Path | str) -> None:
    if isinstance(outcome, Path):
        result.written.append(outcome)
    else:
        result.failed.append((capture_id, outcome))


class Output(Protocol):
    capture: str
    request: dict | None


def finished_when_valid(
    path_of: Callable[[str], Path], read: Callable[[Path], Output], request: dict
) -> Callable[[str], bool]:
    """For `--resume`: a capture is done when its output file exists, `read` accepts it as that
    capture's, and it records the same `request` (`io.request`); an unfinished or damaged file, or one
    that another planner, gripper, option set or input produced, is done again."""

    def done(capture_id: str) -> bool:
        try:  # an id that cannot name a file is never done: processing it names the failure
            path = path_of(capture_id)
            if not path.exists():
                return False
            output = read(path)
            return output.capture == capture_id and same_request(output.request, request)
        except InputError:
            return False

    return done


def run_into_folder(
    source: str | Path,
    process: Callable[[Capture], Path],
    out: Path,
    output_of: Callable[[str], Path],
    read: Callable[[Path], Output],
    request: dict,
    on_capture: Callable[[str], None] | None = None,
    jobs: int = 1,
    resume: bool = False,
    executor: Executor | None = None,
) -> BatchResult:
    """`run_per_capture` for a stage that writes one file per capture into `out`: with `resume`, a
    capture whose output (`output_of(capture_id)`) reads back valid and records `request` is kept
    (`finished_when_valid`); the captures that failed are listed in `out`'s `failures.json`."""
    result = run_per_capture(
        source,
        process,
        on_capture=on_capture,
        jobs=jobs,
        finished=finished_when_valid(output_of, read, request) if resume else None,
        executor=executor,
    )
    write_failures(out, result.failed)
    return result


def count_captures(source: str | Path) -> int | None:
    """How many captures a source holds when it knows without reading them (for progress bars)."""
    captures = open_captures(source)
    try:
        return len(captures)  # type: ignore[arg-type]
    except TypeError:
        return None
    finally:
        captures.close()
