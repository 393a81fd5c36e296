"""Batch runs that survive a bad capture, --resume, --jobs, the HTML report and regression gating."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import pandas as pd
import pytest

from tests.test_cli import run

DEMO = Path(__import__("graspctl").__file__).parent / "data" / "demo"


def _without_timing(path: Path) -> dict:
    data = json.loads(path.read_text())
    data.pop("timing_s")
    return data


def test_one_corrupt_capture_is_reported_and_the_rest_are_planned_and_scored(tmp_path):
    dataset = tmp_path / "tabletop"
    shutil.copytree(DEMO / "tabletop", dataset)
    (dataset / "captures" / "000001.depth.png").write_bytes(b"\x89PNG broken")
    out = tmp_path / "grasps"
    result = run("plan", dataset, "--gt-detections", "-o", out, "-q")
    assert result.returncode == 1, result.stderr  # finished, but a capture was lost
    assert "capture 000001" in result.stderr and "Traceback" not in result.stderr
    assert "1 of 2 captures failed" in result.stderr
    assert sorted(p.name for p in out.iterdir()) == ["000000.grasps.json", "failures.json"]
    failures = json.loads((out / "failures.json").read_text())
    assert [f["capture"] for f in failures["failures"]] == ["000001"]
    report = run("evaluate", out, "--labels", dataset, "-o", tmp_path / "report", "--json")
    assert report.returncode == 0, report.stderr
    data = json.loads(report.stdout)
    row = next(r for r in data["rows"] if r["kind"] == "grasps")
    assert row["n"] == 2 and row["success_rate"] == 0.5  # the failed capture counts as a failure
    assert any("000001" in note and "failed" in note for note in data["notes"])


def test_resume_keeps_finished_captures_and_jobs_do_not_change_results(tmp_path):
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    assert run("plan", DEMO / "tabletop", "--gt-detections", "-o", serial, "-q").returncode == 0
    result = run("plan", DEMO / "tabletop", "--gt-detections", "-o", parallel, "-q", "--jobs", "2")
    assert result.returncode == 0, result.stderr
    for name in ("000000.grasps.json", "000001.grasps.json"):
        assert _without_timing(serial / name) == _without_timing(parallel / name)
    (serial / "000001.grasps.json").write_text("{ not json")  # an unfinished file is planned again
    before = (serial / "000000.grasps.json").stat().st_mtime_ns
    again = run("plan", DEMO / "tabletop", "--gt-detections", "-o", serial, "--resume")
    assert again.returncode == 0, again.stderr
    assert "wrote 1 grasp files" in again.stdout and "kept 1 finished" in again.stdout
    assert (serial / "000000.grasps.json").stat().st_mtime_ns == before
    assert _without_timing(serial / "000001.grasps.json") == _without_timing(parallel / "000001.grasps.json")


@pytest.mark.parametrize("planner", ["msc", "msc-single", "msc-footprint"])
def test_the_multi_cup_planners_give_the_same_files_with_jobs(tmp_path, planner):
    """Each planner is built again in every worker process (its builder travels there by pickle)."""
    source = ["--gt-detections"] if planner == "msc" else []
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    common = ("plan", DEMO / "msc-bin", "--planner", planner, "--gripper", "msc4", *source, "-q")
    assert run(*common, "-o", serial).returncode == 0
    result = run(*common, "-o", parallel, "--jobs", "2")
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
    names = sorted(p.name for p in serial.glob("*.grasps.json"))
    assert names and names == sorted(p.name for p in parallel.glob("*.grasps.json"))
    for name in names:
        assert _without_timing(serial / name) == _without_timing(parallel / name)


def test_resume_redoes_outputs_of_another_gripper_option_or_input(tmp_path):
    out = tmp_path / "grasps"
    assert run("plan", DEMO / "tabletop", "--gt-detections", "-o", out, "-q").returncode == 0
    recorded = json.loads((out / "000000.grasps.json").read_text())["request"]
    assert recorded["gripper"]["name"] == "hcg" and recorded["planner"] == "multimodal"
    assert recorded["source"] == str((DEMO / "tabletop").resolve())

    same = run("plan", DEMO / "tabletop", "--gt-detections", "-o", out, "--resume")
    assert "wrote 0 grasp files" in same.stdout and "kept 2 finished" in same.stdout, same.stdout
    panda = run("plan", DEMO / "tabletop", "--gt-detections", "-o", out, "--resume", "--gripper", "panda")
    assert "wrote 2 grasp files" in panda.stdout and "kept" not in panda.stdout, panda.stdout
    assert json.loads((out / "000000.grasps.json").read_text())["gripper"] == "panda"
    option = run(
        "plan",
        DEMO / "tabletop",
        "--gt-detections",
        "-o",
        out,
        "--resume",
        "--gripper",
        "panda",
        "--param",
        "max_grasps_per_object=3",
    )
    assert "wrote 2 grasp files" in option.stdout, option.stdout

    detections = tmp_path / "detections"
    assert run("segment", DEMO / "tabletop", "-o", detections, "-q").returncode == 0
    other_input = run("segment", DEMO / "double", "-o", detections, "--resume")
    assert "kept" not in other_input.stdout, other_input.stdout  # the same capture ids, another dataset


def test_html_report_shows_every_plot_and_the_gate_catches_a_regression(tmp_path):
    grasps = tmp_path / "grasps"
    assert run("plan", DEMO / "double", "--gt-detections", "-o", grasps, "-q").returncode == 0
    report_dir = tmp_path / "report"
    assert run("evaluate", grasps, "--labels", DEMO / "double", "-o", report_dir).returncode == 0
    page = (report_dir / "report.html").read_text()
    plots = sorted((report_dir / "plots").glob("*.png"))
    names = {p.stem for p in plots}
    assert {"success_rate", "planning_time", "modalities"} <= names
    assert any(n.startswith("overlay_") and n.endswith("_best") for n in names)
    for plot in plots:
        assert f'data-file="plots/{plot.name}"' in page
        image = cv2.imread(str(plot))
        assert image is not None and image.shape[0] > 50 and image.shape[1] > 50
    baseline = report_dir / "report.json"
    same = run(
        "evaluate", grasps, "--labels", DEMO / "double", "-o", tmp_path / "again", "--baseline", baseline
    )
    assert same.returncode == 0, same.stderr
    crafted = json.loads(baseline.read_text())
    crafted["rows"][0]["success_rate"] = 1.0 + 0.5  # the baseline did better than anything can
    crafted["rows"][0]["time_median_s"] /= 10  # and was ten times faster
    (tmp_path / "better.json").write_text(json.dumps(crafted))
    worse = run(
        "evaluate",
        grasps,
        "--labels",
        DEMO / "double",
        "-o",
        tmp_path / "gated",
        "--baseline",
        tmp_path / "better.json",
    )
    assert worse.returncode == 1
    assert "success rate" in worse.stderr and "median time" in worse.stderr


def test_demo_command_runs_the_whole_job(tmp_path):
    result = run("demo", "-o", tmp_path / "demo", "-q")
    assert result.returncode == 0, result.stderr
    for scene in ("tabletop", "dense", "bin", "double", "metallic", "msc-bin", "single-3view"):
        assert (tmp_path / "demo" / scene / "report" / "report.html").exists()
        assert f"HTML report ({scene})" in result.stdout
    report = json.loads((tmp_path / "demo" / "tabletop" / "report" / "report.json").read_text())
    kinds = {(r["kind"], r.get("gripper"), r.get("detections")) for r in report["rows"]}
    assert ("detections", None, None) in {(k, None, None) for k, _, _ in kinds}
    assert {("grasps", g, "ground_truth") for g in ("hcg", "panda", "schmalz")} <= kinds
    spheres = json.loads((tmp_path / "demo" / "single-3view" / "report" / "report.json").read_text())
    assert {r["gripper"] for r in spheres["rows"] if r["kind"] == "grasps"} == {"panda", "allegro"}
    captures = pd.read_csv(tmp_path / "demo" / "single-3view" / "report" / "grasp_captures.csv")
    for row in (r for r in spheres["rows"] if r["kind"] == "grasps"):
        mine = captures[captures.gripper == row["gripper"]]
        span = 0.08 if row["gripper"] == "panda" else 0.2  # the Allegro reaches farther than any object
        within = mine[mine.narrowest_width_m <= span]
        assert row["n_within_volume"] == len(within) == mine.within_volume.sum()
        expected = within.valid.mean() if len(within) else None  # NaN is written as null
        assert row["success_rate_within_volume"] == pytest.approx(expected)
    # the demo's two objects are 8.0 and 9.1 cm at their narrowest: beyond the Panda's 8 cm, within the hand
    assert [r["n_within_volume"] for r in spheres["rows"] if r["kind"] == "grasps"] == [2, 0]
    cups = json.loads((tmp_path / "demo" / "msc-bin" / "report" / "report.json").read_text())
    planners = {r["planner"] for r in cups["rows"] if r["kind"] == "grasps"}
    assert planners == {"msc", "msc-net", "msc-single", "msc-footprint"}


def test_cluster_run_matches_a_local_run(tmp_path):
    from distributed import LocalCluster

    local = tmp_path / "local"
    assert run("plan", DEMO / "metallic", "--gt-detections", "-o", local, "-q").returncode == 0
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
        remote = tmp_path / "cluster"
        result = run(
            "plan",
            DEMO / "metallic",
            "--gt-detections",
            "-o",
            remote,
            "-q",
            "--cluster",
            cluster.scheduler_address,
        )
        assert result.returncode == 0, result.stderr
    for name in ("000000.grasps.json", "000001.grasps.json"):
        assert _without_timing(local / name) == _without_timing(remote / name)
    unreachable = run(
        "plan", DEMO / "metallic", "--gt-detections", "-o", remote, "--cluster", "tcp://127.0.0.1:9"
    )
    assert unreachable.returncode == 2 and "cannot reach the cluster" in unreachable.stderr


def test_evaluate_jobs_give_the_same_report(tmp_path):
    grasps = tmp_path / "grasps"
    assert run("plan", DEMO / "tabletop", "--gt-detections", "-o", grasps, "-q").returncode == 0
    reports = []
    for jobs in ("1", "2"):
        result = run(
            "evaluate",
            grasps,
            "--labels",
            DEMO / "tabletop",
            "-o",
            tmp_path / f"r{jobs}",
            "--json",
            "--jobs",
            jobs,
        )
        assert result.returncode == 0, result.stderr
        reports.append(json.loads(result.stdout)["rows"])
    assert reports[0] == reports[1]
    assert (tmp_path / "r1" / "grasp_objects.csv").read_text() == (
        tmp_path / "r2" / "grasp_objects.csv"
    ).read_text()
