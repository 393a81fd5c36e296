"""The fault corpus (`tests/fuzz`): over a hundred damaged, lying and hostile inputs, each run through the
command line in a child with a memory and a time limit. For every fault: no traceback; exit 2 with one
error line naming the file (or option) at fault, or, in a batch, exit 1 with the lost captures named in
failures.json and every intact capture written; nothing written outside `-o`; the inputs unchanged; no
code run from the data; memory and time bounded."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from tests.conftest import shared_data
from tests.fuzz.corpus import Fault, build_corpus

MAX_RSS_MB = 2500  # a forked child starts at the parent's ~0.6 GB of imported libraries
ROOT = Path(__file__).resolve().parents[1]


def _snapshot(folder: Path, skip: Path | None = None) -> dict[str, str]:
    """Every file under `folder` (but not under `skip`) by content digest."""
    found = {}
    for path in sorted(folder.rglob("*")):
        if skip is not None and (path == skip or skip in path.parents):
            continue
        if path.is_file():
            found[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest()
    return found


def _violations(fault: Fault, result: dict, before: dict[str, str]) -> list[str]:
    """What this fault's run did wrong (empty when it behaved)."""
    problems = []
    stderr, rc = result["stderr"], result["rc"]
    if result["timed_out"]:
        return ["ran past the time limit"]
    if "Traceback" in stderr:
        problems.append("printed a traceback: " + stderr.strip().splitlines()[-1])
    if result["max_rss_mb"] > MAX_RSS_MB:
        problems.append(f"peak memory {result['max_rss_mb']:.0f} MB")
    if fault.marker and Path(fault.marker).exists():
        problems.append("code from the data ran")
    here = Path(fault.cwd)
    out = Path(fault.out) if fault.out else None
    after = _snapshot(here, out)
    if after != before:
        changed = sorted(set(after.items()) ^ set(before.items()))
        problems.append(f"files outside -o changed or appeared: {changed[0][0]}")
    lines = [line for line in stderr.splitlines() if line.strip()]
    foreign = [line for line in lines if not line.startswith("graspctl: ")]
    if foreign:
        problems.append(f"stderr holds a line that is not graspctl's: {foreign[0]!r}")
    expect = fault.expect
    if expect == "either":
        expect = {2: "refused", 1: "named_loss", 0: "clean"}.get(rc, "refused")
    if expect == "refused":
        errors = [line for line in lines if line.startswith("graspctl: error:")]
        if rc != 2:
            problems.append(f"exit {rc}, not 2")
        if len(errors) != 1 or not lines or lines[-1] != errors[0]:
            problems.append(f"not one error line last on stderr: {lines[-3:]}")
        elif fault.names and fault.names not in errors[0]:
            problems.append(f"the error does not name {fault.names}: {errors[0]}")
        return problems
    failed = set()
    if expect == "named_loss":
        if rc != 1:
            problems.append(f"exit {rc}, not 1")
        failures = Path(fault.out or "") / "failures.json"
        if not failures.exists():
            return [*problems, "no failures.json"]
        failed = {f["capture"] for f in json.loads(failures.read_text())["failures"]}
        if fault.lost and not set(fault.lost) <= failed:
            problems.append(f"lost {sorted(set(fault.lost) - failed)} not named (named: {sorted(failed)})")
    elif rc != 0:
        problems.append(f"exit {rc}, not 0: {lines[-1:]}")
    out_folder = Path(fault.out or "")
    problems += [
        f"intact capture {capture} has no output"
        for capture in fault.captures or []
        if capture not in failed and not (out_folder / f"{capture}{fault.suffix}").exists()
    ]
    return problems


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("faults")
    built = build_corpus(root, shared_data())
    before = {
        fault.name: _snapshot(Path(fault.cwd), Path(fault.out) if fault.out else None)
        for fault in built.faults
    }
    base_before = _snapshot(built.base)
    listing = root / "corpus.json"
    listing.write_text(json.dumps([f.to_dict() for f in built.faults]))
    results_file = root / "results.json"
    subprocess.run(
        [sys.executable, "-m", "tests.fuzz.runner", listing, results_file], cwd=ROOT, check=True, timeout=900
    )
    results = json.loads(results_file.read_text())
    assert _snapshot(built.base) == base_before, "the intact inputs were modified"
    return built.faults, results, before


def test_the_corpus_holds_over_a_hundred_distinct_faults(corpus):
    faults, _, _ = corpus
    names = [f.name for f in faults]
    assert len(names) >= 100 and len(set(names)) == len(names)


def test_every_fault_is_met_as_the_readme_promises(corpus, capsys):
    faults, results, before = corpus
    broken = {}
    for fault, result in zip(faults, results, strict=True):
        if problems := _violations(fault, result, before[fault.name]):
            broken[fault.name] = problems
    outcomes = Counter(
        {2: "refused", 1: "named loss", 0: "clean"}.get(r["rc"], f"exit {r['rc']}") for r in results
    )
    slowest = max(results, key=lambda r: r["seconds"])
    with capsys.disabled():
        print(
            f"\nfault corpus: {len(faults)} faults, {len(faults) - len(broken)} met; outcomes "
            + ", ".join(f"{count} {kind}" for kind, count in sorted(outcomes.items()))
            + f"; peak memory {max(r['max_rss_mb'] for r in results):.0f} MB"
            + f"; slowest {slowest['name']!r} {slowest['seconds']:.1f} s"
        )
    assert not broken, "\n".join(f"{name}: {'; '.join(p)}" for name, p in broken.items())
