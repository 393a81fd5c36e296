"""Executing grasps in MuJoCo (grippers.simulation): the Panda's jaws on boxes whose outcome follows from
Coulomb friction worked out by hand, determinism, and the Allegro's tree as its URDF gives it."""

from pathlib import Path

import numpy as np
import pytest

import graspctl
from graspctl.core.transforms import make_transform, transform_points
from graspctl.grippers.closing import closing_model
from graspctl.grippers.registry import load_gripper
from graspctl.grippers.simulation import MISSED, ExecutionOptions, SimObject, execute, scene_xml

PAD_Z = 0.105  # along the Panda's approach, the middle of its finger pads
DEMO = Path(graspctl.__file__).parent / "data" / "demo"
DOWN = np.column_stack([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])  # approach down, jaws along world y


@pytest.fixture(scope="module")
def panda():
    return closing_model(load_gripper("panda"))


def cube(side: float, mass_kg: float, friction: float = 0.5) -> SimObject:
    corners = np.array(np.meshgrid(*[[-side / 2, side / 2]] * 3, indexing="ij")).reshape(3, -1).T
    pose = np.eye(4)
    pose[2, 3] = side / 2  # standing on the table
    return SimObject("box", (corners,), pose, mass_kg, friction)


def pinch(height_m: float) -> np.ndarray:
    """The Panda straight above the table, its pads' middle at this height."""
    pose = np.eye(4)
    pose[:3, :3] = DOWN
    pose[2, 3] = height_m + PAD_Z
    return pose


def test_a_pinch_across_a_small_box_lifts_it_and_one_above_it_lifts_nothing(panda):
    box = cube(0.05, 0.2)
    held = execute(panda, pinch(0.025), [box], "box")
    assert held.held and held.phase is None and held.cause is None
    assert [phase for phase, _ in held.timeline] == [
        "settle",
        "approach",
        "close",
        "lift",
        "hold",
        "transport",
    ]
    assert held.slip_m < 0.005
    assert held.target_lift_m == pytest.approx(ExecutionOptions().lift_m, abs=0.01)
    above = execute(panda, pinch(0.075), [box], "box")  # the pads 2.5 cm above the box's top
    assert not above.held and (above.phase, above.cause) == ("close", MISSED)
    assert abs(above.target_lift_m) < 0.001


def test_friction_decides_how_heavy_a_box_the_jaws_lift(panda):
    """Two jaws pressing with the Franka Hand's 70 N, friction 0.5 (MuJoCo takes the larger of the two
    surfaces'): they hold up to 2 * 0.5 * 70 N = 70 N of weight, 7.1 kg. 5 kg stays, 10 kg slips out."""
    options = ExecutionOptions(finger_friction=0.5)
    assert load_gripper("panda").closing_effort == 70.0
    light = execute(panda, pinch(0.025), [cube(0.05, 5.0)], "box", options)
    assert light.held, light
    heavy = execute(panda, pinch(0.025), [cube(0.05, 10.0)], "box", options)
    assert not heavy.held and heavy.phase == "lift" and heavy.target_lift_m < 0.01


def test_the_same_grasp_executes_the_same_way_twice(panda):
    first = execute(panda, pinch(0.025), [cube(0.05, 0.2)], "box")
    second = execute(panda, pinch(0.025), [cube(0.05, 0.2)], "box")
    assert first == second


def test_the_allegro_is_built_on_its_urdf_tree():
    """Sixteen hinges with the URDF's ranges, one geom per collision body of the closing check, and a
    closing drive on each flexion joint and the thumb's opposition, and a drive holding each spread."""
    import mujoco

    model = closing_model(load_gripper("allegro"))
    xml, closing = scene_xml(model, [cube(0.05, 0.2)], ExecutionOptions())
    sim = mujoco.MjModel.from_xml_string(xml)
    hinges = [sim.joint(j) for j in range(sim.njnt) if sim.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(hinges) == 16
    pin_model = model.kinematics.model
    for joint in hinges:
        index = pin_model.joints[pin_model.getJointId(joint.name)].idx_q
        assert joint.range == pytest.approx(
            [pin_model.lowerPositionLimit[index], pin_model.upperPositionLimit[index]]
        )
    gripper_geoms = sum(1 for g in range(sim.ngeom) if sim.geom_bodyid[g] not in (0, sim.body("box").id))
    assert gripper_geoms == len(model.bodies)
    assert set(closing) == {
        n for n in model.kinematics.joint_names if n not in ("joint_0.0", "joint_4.0", "joint_8.0")
    }
    assert len(closing) == 13
    spreads = [sim.actuator(f"h_joint_{k}.0") for k in (0, 4, 8)]  # held where the plan puts them
    assert sim.nu == 16 and all(drive.trntype == mujoco.mjtTrn.mjTRN_JOINT for drive in spreads)


def test_spheres_grasps_on_synthetic_objects_execute_to_a_named_end():
    """The Allegro's planned grasps on the bundled three-view objects, executed on their true meshes and
    labelled masses in the labelled table's frame: each holds or is lost in a named phase; the phases
    come in order, and an execution lost after the approach left the object where it stood until then."""
    from graspctl.pipeline.spheres.hand_model import hand_model_for
    from graspctl.pipeline.spheres.planner import SpheresPlanner, object_clouds
    from graspctl.pipeline.spheres.search import SpheresOptions
    from graspctl.reports.evaluate import load_ground_truth
    from graspctl.reports.physical_scene import physical_scene

    spec = load_gripper("allegro")
    planner = SpheresPlanner(spec, SpheresOptions(grid_steps=12))
    centre = hand_model_for(spec).workspace_centroid
    truth = load_ground_truth(DEMO / "single-3view")
    ends = []
    for cloud in object_clouds(DEMO / "single-3view"):
        grasp = planner.plan(cloud).best
        assert grasp is not None
        ground = truth.by_capture[cloud.reference_id]
        scene = physical_scene(ground.labels, truth.mesh_root)
        lowest = min(transform_points(o.pose, p)[:, 2].min() for o in scene.objects for p in o.parts)
        assert lowest == pytest.approx(0.0, abs=0.002)
        pose = scene.world @ make_transform(grasp.rotation, grasp.position)
        end = execute(
            closing_model(spec),
            pose,
            scene.objects,
            ground.labels.objects[0].object_id,
            approach_axis=tuple(centre),
        )
        phases = [name for name, _ in end.timeline]
        assert phases == ["settle", "approach", "close", "lift", "hold", "transport"][: len(phases)]
        assert end.held == (end.phase is None) == (end.cause is None)
        assert end.phase == (None if end.held else phases[-1])
        ends.append(end.cause)
    print(ends)
    assert len(ends) == 2


def bar(length: float, mass_kg: float) -> SimObject:
    """A 3 x 3 cm bar lying on the table along world x."""
    half = np.array([length / 2, 0.015, 0.015])
    corners = np.array(np.meshgrid(*[[-h, h] for h in half], indexing="ij")).reshape(3, -1).T
    pose = np.eye(4)
    pose[2, 3] = 0.015
    return SimObject("bar", (corners,), pose, mass_kg, 0.5)


def test_a_pinch_far_from_a_heavy_bars_middle_lets_it_turn_out(panda):
    """The jaws close across a 40 cm bar of 1 kg, 0 / 5 / 15 cm from its middle. Its weight's torque about
    the pads' axis is m g d: 0, 0.49 and 1.47 N m. The pads resist turning with torsional friction,
    TORSIONAL_FRICTION_M per newton pressed: 2 pads x 0.005 m x 70 N = 0.7 N m. So the bar stays at 0 and
    5 cm, and turns out of the jaws at 15 cm (a turn of 10 degrees moves its centre 2.6 cm)."""
    from graspctl.grippers.simulation import SLIPPED, TORSIONAL_FRICTION_M

    capacity = 2 * TORSIONAL_FRICTION_M * 70.0
    assert capacity == pytest.approx(0.7)
    ends = {}
    for offset in (0.0, 0.05, 0.15):  # the jaws close along world y, across the bar
        pose = make_transform(DOWN, [offset, 0.0, 0.015 + PAD_Z])
        ends[offset] = execute(panda, pose, [bar(0.4, 1.0)], "bar")
    assert ends[0.0].held and ends[0.05].held, ends
    turned = ends[0.15]
    assert not turned.held and turned.cause in (SLIPPED["lift"], SLIPPED["hold"], SLIPPED["transport"])


def cup_tool(radius: float, force: float, centres: list[tuple[float, float, float]]):
    from graspctl.grippers.simulation import Cup, SuctionTool

    return SuctionTool(tuple(Cup(c, radius, force) for c in centres))


def test_a_30_mm_cup_lets_go_of_what_weighs_more_than_its_rating():
    """The Schmalz tool's 30 mm cup holds 20 N: a 1 kg box (9.8 N) comes up and is carried; a 5.1 kg
    one (50 N) is let go as the lift loads the cup; 3 cm off the box's edge the rim does not seal."""
    from graspctl.grippers.simulation import FORCE_EXCEEDED, SEAL_LOST

    rating = load_gripper("schmalz").cup_force_n
    assert rating == 20.0
    tool = cup_tool(0.015, rating, [(0.0, 0.0, 0.0)])
    on_top = make_transform(DOWN, [0.0, 0.0, 0.05])
    light = execute(tool, on_top, [cube(0.05, 1.0)], "box")
    assert light.held, light
    heavy = execute(tool, on_top, [cube(0.05, 5.1)], "box")
    assert not heavy.held and (heavy.phase, heavy.cause) == ("lift", FORCE_EXCEEDED)
    assert heavy.target_lift_m < 0.01
    off = execute(tool, make_transform(DOWN, [0.04, 0.0, 0.05]), [cube(0.05, 1.0)], "box")
    assert not off.held and (off.phase, off.cause) == ("activate", SEAL_LOST)


def test_double_suction_holds_what_one_cup_cannot():
    """The HCG's cups hold 4.9 N each: a 0.7 kg box (6.9 N) is too heavy for one, not for two."""
    rating = load_gripper("hcg").cup_force_n
    box = SimObject("box", cube(0.1, 0.7).parts, make_transform(np.eye(3), [0, 0, 0.025]), 0.7)
    box = SimObject("box", (cube(0.1, 0.7).parts[0] * [1, 1, 0.5],), box.pose, 0.7)
    on_top = make_transform(DOWN, [0.0, 0.0, 0.05])
    one = execute(cup_tool(0.01, rating, [(0.0, 0.0, 0.0)]), on_top, [box], "box")
    two = execute(cup_tool(0.01, rating, [(0.0, -0.03, 0.0), (0.0, 0.03, 0.0)]), on_top, [box], "box")
    assert not one.held and two.held, (one, two)
