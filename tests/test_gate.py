"""The regression gate: times compared in units of a calibration workload timed on each report's own
machine, so that a busy machine is not a slower planner, while a slower planner still fails."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from graspctl.reports.calibration import calibration_seconds, calibration_workload
from graspctl.reports.gate import GateOptions, regressions, speed_scale
from tests.test_batch_and_reports import DEMO, run


def _report(time_s: float, calibration_s: float | None, success: float = 1.0) -> dict:
    row = {"kind": "grasps", "planner": "multimodal", "gripper": "hcg", "scenario": "double"}
    row |= {"detections": "ground_truth", "success_rate": success, "time_median_s": time_s}
    return {"rows": [row], "calibration_s": calibration_s}


def test_a_planner_three_times_slower_on_the_same_machine_fails():
    baseline = _report(1.0, 0.05)
    found = regressions(_report(3.0, 0.05), baseline, GateOptions(max_slowdown=2.0))
    assert len(found) == 1 and "median time 1.000 s -> 3.000 s (x3.00)" in found[0]


def test_a_machine_three_times_slower_at_everything_passes():
    baseline = _report(1.0, 0.05)
    slow_machine = _report(3.0, 0.15)
    assert speed_scale(slow_machine, baseline) == pytest.approx(3.0)
    assert regressions(slow_machine, baseline, GateOptions(max_slowdown=2.0)) == []
    # the planner slower still, beyond the machine's own slowdown: caught
    assert regressions(_report(7.0, 0.15), baseline, GateOptions(max_slowdown=2.0))


def test_a_machine_that_looks_faster_is_compared_in_seconds():
    """The same plan times reported twice, the second calibration taken in a quieter moment: the
    planner did not get slower, and the gate does not say it did."""
    assert speed_scale(_report(1.0, 0.02), _report(1.0, 0.05)) == 1.0
    assert regressions(_report(1.0, 0.02), _report(1.0, 0.05), GateOptions(max_slowdown=1.5)) == []
    assert regressions(_report(1.6, 0.02), _report(1.0, 0.05), GateOptions(max_slowdown=1.5))


def test_reports_without_a_calibration_compare_seconds():
    assert speed_scale(_report(1.0, None), _report(1.0, 0.05)) == 1.0
    assert regressions(_report(3.0, None), _report(1.0, None), GateOptions(max_slowdown=2.0))


def test_a_fall_in_physical_success_fails_where_the_baseline_has_it():
    """A baseline evaluated with --physics gates the physical success rate too; one without does not."""
    baseline, same = _report(1.0, 0.05), _report(1.0, 0.05)
    baseline["rows"][0]["physics_success_rate"] = 0.9
    same["rows"][0]["physics_success_rate"] = 0.5
    found = regressions(same, baseline, GateOptions())
    assert found == ["grasps / multimodal / hcg / double / ground_truth: physics success rate 0.900 -> 0.5"]
    del same["rows"][0]["physics_success_rate"]
    assert "physics success rate 0.900 -> None" in regressions(same, baseline, GateOptions())[0]
    assert regressions(baseline, _report(1.0, 0.05), GateOptions()) == []


def test_calibration_times_the_same_fixed_work_each_time():
    """The calibration is a fixed computation: the same seeded workload gives the same answer every
    call, so two reports' calibrations measure the same work (its time is only ever compared as a
    ratio inside the gate, never asserted here: a test worker beside it makes any timing vary)."""
    answers = {calibration_workload(np.random.default_rng(0)) for _ in range(3)}
    assert len(answers) == 1
    assert answers != {calibration_workload(np.random.default_rng(1))}
    assert calibration_seconds(repeats=2) > 0


def test_a_busy_second_core_passes_the_gate(tmp_path):
    """Plan and report on a quiet machine, then again while another process keeps a core busy: the
    gate holds. Then the same grasps against a baseline that was really three times faster fail."""
    quiet = tmp_path / "quiet"
    assert run("plan", DEMO / "double", "--gt-detections", "-o", quiet / "grasps", "-q").returncode == 0
    assert (
        run("evaluate", quiet / "grasps", "--labels", DEMO / "double", "-o", quiet / "report").returncode == 0
    )
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        busy = tmp_path / "busy"
        assert run("plan", DEMO / "double", "--gt-detections", "-o", busy / "grasps", "-q").returncode == 0
        gated = run(
            "evaluate",
            busy / "grasps",
            "--labels",
            DEMO / "double",
            "-o",
            busy / "report",
            "--baseline",
            quiet / "report" / "report.json",
            "--max-slowdown",
            "2.0",
        )
    finally:
        burner.kill()
        burner.wait()
    assert gated.returncode == 0, gated.stderr


def test_medians_under_the_noise_floor_are_compared_as_the_floor():
    """A 37 ms median that came out 84 ms (two real captures, a run's own noise) is not a regression;
    the same slowdown on a 1 s median is."""
    options = GateOptions(max_slowdown=2.0, min_time_s=0.1)
    assert regressions(_report(0.084, 0.05), _report(0.037, 0.05), options) == []
    assert regressions(_report(0.25, 0.05), _report(0.037, 0.05), options)
    assert regressions(_report(2.27, 0.05), _report(1.0, 0.05), options)
