"""`evaluate --physics`: grasps executed in simulation on a capture's labelled objects, judged from the
scene's own physics. A crafted capture whose answers follow from its numbers: a 5 x 8 x 10 cm box on a
table 1 m below a camera that looks straight down; and the whole command on the bundled demo scenes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import graspctl
from graspctl.core.cuboid import Cuboid
from graspctl.core.grasp import Grasp
from graspctl.core.labels import ObjectLabel, SceneLabels
from graspctl.core.transforms import make_transform
from graspctl.grippers.registry import load_gripper
from graspctl.grippers.simulation import FORCE_EXCEEDED, MISSED
from graspctl.reports.physical_scene import FRICTION, material_of, physical_scene
from graspctl.reports.physics_checks import PhysicsOptions, simulate_grasp

TABLE = np.array([0.0, 0.0, -1.0, 1.0])  # z = 1 in the camera frame, normal towards the camera
DEMO = Path(graspctl.__file__).parent / "data" / "demo"
DOWN_X = np.column_stack([[0.0, -1.0, 0], [1.0, 0, 0], [0, 0, 1.0]])  # approach +z (down), jaws along x


def box_scene(mass_kg: float, metallic: bool = False):
    centre = np.array([0.0, 0.0, 0.95])
    cuboid = Cuboid.from_pose_extents(np.eye(3), centre, np.array([0.05, 0.08, 0.1]))
    pose = make_transform(np.eye(3), centre)
    label = ObjectLabel("box", "cracker_box", pose, cuboid=cuboid, mass_kg=mass_kg, metallic=metallic)
    return physical_scene(SceneLabels([label], table_plane=TABLE), None)


def test_the_scene_stands_on_the_table_with_its_labelled_mass_and_material():
    scene = box_scene(0.2)
    (box,) = scene.objects
    assert box.mass_kg == 0.2 and box.friction == FRICTION["cardboard"]
    corners = box.parts[0] @ box.pose[:3, :3].T + box.pose[:3, 3]
    assert corners[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # the table's top is z = 0
    assert corners[:, 2].max() == pytest.approx(0.1, abs=1e-9)
    assert material_of(ObjectLabel("s", "scissors", np.eye(4), metallic=True)) == "metal"


def pinch(depth_m: float) -> Grasp:
    """The Panda's pads `depth_m` below the box's top (z = 0.9), across its 5 cm side."""
    return Grasp("box", "two_finger", np.array([0, 0, 0.9 + depth_m]), DOWN_X, 1.0, opening_m=0.05)


def test_a_pinch_across_the_box_holds_and_the_same_pinch_above_it_closes_on_nothing():
    """2 cm below the top the pads close on the box and lift it; 5 cm above it they close on air. At
    the box's mid-height (5 cm down) the hand itself lands on the top: its underside is 3.7 cm above
    the pads' middle (panda_hand's box ends 6.6 cm out along the approach, the pads' middle 10.4 cm)."""
    panda = load_gripper("panda")
    scene = box_scene(0.2)
    held = simulate_grasp(pinch(0.02), panda, scene, ["box"])
    assert held.success and held.cause is None, held
    missed = simulate_grasp(pinch(-0.05), panda, scene, ["box"])
    assert not missed.success and (missed.phase, missed.cause) == ("close", MISSED)
    assert not simulate_grasp(pinch(0.05), panda, scene, ["box"]).success


def test_a_cup_on_the_top_holds_what_its_rating_carries():
    """The Schmalz cup holds 20 N: 1 kg (9.8 N) comes up; 2.5 kg (24.5 N) is let go."""
    schmalz = load_gripper("schmalz")
    top = Grasp("box", "suction", np.array([0, 0, 0.9]), DOWN_X, 1.0)
    assert simulate_grasp(top, schmalz, box_scene(1.0), ["box"]).success
    heavy = simulate_grasp(top, schmalz, box_scene(2.5), ["box"])
    assert not heavy.success and heavy.cause == FORCE_EXCEEDED


def test_the_magnet_holds_steel_up_to_its_force_and_nothing_else():
    """The HCG's magnet pulls 10 N: a 0.5 kg steel box (4.9 N) comes up, a 1.5 kg one (14.7 N) is let go,
    and a cardboard box is not held at all."""
    from graspctl.grippers.simulation import SEAL_LOST

    hcg = load_gripper("hcg")
    assert hcg.magnet_force_n == 10.0
    top = Grasp("box", "magnetic", np.array([0, 0, 0.9]), DOWN_X, 1.0)
    assert simulate_grasp(top, hcg, box_scene(0.5, metallic=True), ["box"]).success
    heavy = simulate_grasp(top, hcg, box_scene(1.5, metallic=True), ["box"])
    assert not heavy.success and heavy.cause == FORCE_EXCEEDED
    cardboard = simulate_grasp(top, hcg, box_scene(0.5), ["box"])
    assert not cardboard.success and cardboard.cause == SEAL_LOST


def test_trials_move_the_pose_the_same_way_each_time():
    panda = load_gripper("panda")
    options = PhysicsOptions(trials=3, position_noise_m=0.003)
    first = simulate_grasp(pinch(0.02), panda, box_scene(0.2), ["box"], options, "capture|0")
    second = simulate_grasp(pinch(0.02), panda, box_scene(0.2), ["box"], options, "capture|0")
    assert first == second and first.trials == 3


def test_evaluate_physics_reports_both_verdicts_for_every_planned_capture(tmp_path):
    """The command on the bundled tabletop scenes: every capture of each gripper has a row in
    physics_captures.csv and the report rows count them; the Panda's files checked by two processes
    give the same verdicts."""
    from typer.testing import CliRunner

    from graspctl.cli.app import app

    runner = CliRunner()
    for gripper in ("panda", "schmalz"):
        folder = str(tmp_path / "grasps" / gripper)
        command = ["plan", str(DEMO / "tabletop"), "--planner", "multimodal", "--gripper", gripper]
        planned = runner.invoke(app, [*command, "--gt-detections", "-o", folder, "-q"])
        assert planned.exit_code == 0, planned.output
    tables = []
    for jobs, folder in (("1", tmp_path / "grasps"), ("2", tmp_path / "grasps" / "panda")):
        out = tmp_path / f"report{jobs}"
        command = ["evaluate", str(folder), "--labels", str(DEMO / "tabletop"), "-o", str(out)]
        result = runner.invoke(app, [*command, "--physics", "--jobs", jobs])
        assert result.exit_code == 0, result.output
        rows = [r for r in json.loads((out / "report.json").read_text())["rows"] if r["kind"] == "grasps"]
        table = pd.read_csv(out / "physics_captures.csv")
        assert len(table) == sum(r["n"] for r in rows) == 2 * len(rows)
        for row in rows:
            mine = table[table.gripper == row["gripper"]]
            assert row["physics_n"] + row["physics_unstable_scenes"] == row["n"]
            assert row["physics_success_rate"] == pytest.approx(mine.physics_valid.mean())
            both = (mine.valid & ~mine.physics_valid.astype(bool)).sum()
            assert row["geometric_valid_physics_fail"] == both
        panda = table[table.gripper == "panda"].drop(columns=["file"]).sort_values("capture")
        tables.append(panda.reset_index(drop=True))
    pd.testing.assert_frame_equal(tables[0], tables[1])  # two processes, the same verdicts


def test_the_filmstrips_show_the_best_held_grasp_and_the_best_scored_surprise():
    """The best strip is the best-scored grasp that held; the worst, the best-scored grasp the geometric
    check passed and the simulation did not; a scene that did not stand is neither."""
    from graspctl.grippers.simulation import UNSTABLE
    from graspctl.reports.physics_film import choose

    table = pd.DataFrame(
        [
            {
                "capture": "a",
                "rank": 0,
                "score": 0.9,
                "valid": True,
                "physics_valid": False,
                "physics_cause": UNSTABLE,
            },
            {
                "capture": "b",
                "rank": 0,
                "score": 0.8,
                "valid": False,
                "physics_valid": False,
                "physics_cause": MISSED,
            },
            {
                "capture": "c",
                "rank": 0,
                "score": 0.7,
                "valid": True,
                "physics_valid": False,
                "physics_cause": MISSED,
            },
            {
                "capture": "d",
                "rank": 0,
                "score": 0.6,
                "valid": True,
                "physics_valid": True,
                "physics_cause": None,
            },
            {
                "capture": "e",
                "rank": 0,
                "score": 0.95,
                "valid": True,
                "physics_valid": True,
                "physics_cause": None,
            },
        ]
    )
    chosen = choose(table)
    assert chosen["best"]["capture"] == "e" and chosen["worst"]["capture"] == "c"
