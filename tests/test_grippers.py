"""Grippers: built-in specs, YAML errors, forward kinematics against the URDF text, inverse kinematics."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspctl.errors import InputError
from graspctl.grippers.kinematics import GripperKinematics
from graspctl.grippers.registry import builtin_names, load_gripper


def test_every_builtin_loads():
    assert builtin_names() == ["allegro", "hcg", "msc4", "panda", "schmalz"]
    kinds = {name: load_gripper(name).kind for name in builtin_names()}
    assert kinds == {
        "allegro": "hand",
        "hcg": "hybrid",
        "msc4": "multi_cup",
        "panda": "parallel",
        "schmalz": "suction",
    }
    msc4 = load_gripper("msc4")
    assert msc4.cup_layout.shape == (4, 2) and msc4.cup_force_n == 5.0
    hcg = load_gripper("hcg")
    assert (
        hcg.max_opening_m == 0.26 and hcg.magnet and len(hcg.cup_diameters_m) == 2 and hcg.payload_kg == 1.5
    )


def test_a_user_yaml_with_a_wrong_field_names_file_and_field(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("name: mine\nkind: parallel\nmax_openning_m: 0.1\n")
    with pytest.raises(InputError, match="max_openning_m") as err:
        load_gripper(path)
    assert str(path) in str(err.value)
    run = subprocess.run(
        [sys.executable, "-m", "graspctl", "gripper", "show", str(path)], capture_output=True, text=True
    )
    assert (
        run.returncode == 2 and "max_openning_m" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    )
    path.write_text("name: mine\nkind: claw\n")
    with pytest.raises(InputError, match="kind"):
        load_gripper(path)


def test_panda_finger_frames_at_zero_and_at_the_limits():
    """panda.urdf: both finger joints sit 0.0584 m along the hand's z and slide along +y / -y, 0..0.04 m."""
    kinematics = GripperKinematics(load_gripper("panda"))
    assert kinematics.joint_names == ["panda_finger_joint1", "panda_finger_joint2"]
    closed = kinematics.forward(np.zeros(2))
    assert np.allclose(closed["panda_leftfinger"][:3, 3], [0, 0, 0.0584])
    assert np.allclose(closed["panda_rightfinger"][:3, 3], [0, 0, 0.0584])
    opened = kinematics.forward(kinematics.upper)
    assert np.allclose(opened["panda_leftfinger"][:3, 3], [0, 0.04, 0.0584])
    assert np.allclose(opened["panda_rightfinger"][:3, 3], [0, -0.04, 0.0584])
    assert kinematics.opening(kinematics.upper) == pytest.approx(0.08)
    assert np.allclose(
        kinematics.forward(np.zeros(2), ["panda_hand_tcp"])["panda_hand_tcp"][:3, 3], [0, 0, 0.1034]
    )


def _urdf_chain_pose(urdf: str, tip_link: str, q: dict[str, float]) -> np.ndarray:
    """Forward kinematics by composing the URDF's joint origins and axes by hand (no pinocchio)."""
    root = ET.parse(urdf).getroot()
    by_child = {j.find("child").get("link"): j for j in root.iter("joint")}
    chain = []
    link = tip_link
    while link in by_child:
        chain.append(by_child[link])
        link = by_child[link].find("parent").get("link")
    pose = np.eye(4)
    for joint in reversed(chain):
        origin = joint.find("origin")
        xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
        rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
        step = np.eye(4)
        step[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
        step[:3, 3] = xyz
        pose = pose @ step
        if joint.get("type") == "revolute":
            axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
            turn = np.eye(4)
            turn[:3, :3] = Rotation.from_rotvec(axis * q.get(joint.get("name"), 0.0)).as_matrix()
            pose = pose @ turn
    return pose


@pytest.mark.parametrize("where", ["zero", "lower", "upper"])
def test_allegro_fingertips_match_the_urdf_composed_by_hand(where):
    spec = load_gripper("allegro")
    kinematics = GripperKinematics(spec)
    q = {"zero": np.zeros(16), "lower": kinematics.lower, "upper": kinematics.upper}[where]
    values = dict(zip(kinematics.joint_names, q, strict=True))
    poses = kinematics.forward(q)
    base = _urdf_chain_pose(spec.urdf, spec.base_frame, values)
    for tip in spec.fingertip_frames:
        expected = np.linalg.inv(base) @ _urdf_chain_pose(spec.urdf, tip, values)
        assert np.allclose(poses[tip], expected, atol=1e-9), tip


@pytest.mark.parametrize("name", ["allegro", "hcg", "panda"])
def test_ik_reaches_reachable_fingertip_targets_within_a_millimetre(name):
    kinematics = GripperKinematics(load_gripper(name))
    rng = np.random.default_rng(1)
    for _ in range(5):
        q_true = rng.uniform(kinematics.lower, kinematics.upper)
        targets = {frame: pose[:3, 3] for frame, pose in kinematics.forward(q_true).items()}
        result = kinematics.inverse(targets, q0=(kinematics.lower + kinematics.upper) / 2)
        assert result.feasible and result.error_m < 0.001
        reached = kinematics.forward(result.q)
        assert all(np.linalg.norm(reached[f][:3, 3] - t) < 0.001 for f, t in targets.items())
        assert np.all(result.q >= kinematics.lower - 1e-12) and np.all(result.q <= kinematics.upper + 1e-12)


def test_ik_reports_unreachable_targets():
    kinematics = GripperKinematics(load_gripper("hcg"))
    result = kinematics.inverse(
        {"left_tip": np.array([0.0, 0.5, 0.1]), "right_tip": np.array([0.0, -0.5, 0.1])}
    )
    assert not result.feasible and result.error_m > 0.1
    panda = GripperKinematics(load_gripper("panda"))
    too_wide = panda.inverse({"panda_leftfinger": np.array([0, 0.06, 0.0584])})
    assert not too_wide.feasible and too_wide.error_m == pytest.approx(0.02, abs=1e-6)


def test_gripper_show_writes_a_picture(tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "graspctl", "gripper", "show", "hcg", "--png", str(tmp_path / "hcg.png")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    assert "left_tilt" in run.stdout and (tmp_path / "hcg.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_gripper_show_spheres_lists_and_draws_the_planner_model(tmp_path):
    picture = tmp_path / "panda-spheres.png"
    run = subprocess.run(
        [sys.executable, "-m", "graspctl", "gripper", "show", "panda", "--spheres", "--png", str(picture)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    rows = {
        line.split("│")[1].strip(): line.split("│")[2].strip()
        for line in run.stdout.splitlines()
        if "│" in line
    }
    # Table I of the spheres paper: 500 cloud points, 5 special ellipsoids, 2 support regions for the Panda
    assert rows["gripper cloud"] == "500" and rows["special ellipsoids"] == "5"
    assert rows["support regions"] == "2" and rows["finger 0 workspace spheres"] == "10"
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    refused = subprocess.run(
        [sys.executable, "-m", "graspctl", "gripper", "show", "msc4", "--spheres"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert refused.returncode == 2 and "needs a URDF gripper" in refused.stderr
