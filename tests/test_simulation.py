"""Executing grasps in MuJoCo (grippers.simulation): the Panda's jaws on boxes whose outcome follows from
Coulomb friction worked out by hand, determinism, and the Allegro's tree as its URDF gives it."""

from pathlib import Path

import numpy as np
import pytest

import graspctl
from graspctl.core.transforms import make_transform, table_frame, transform_points
from graspctl.grippers.closing import closing_model
from graspctl.grippers.registry import load_gripper
from graspctl.grippers.simulation import ExecutionOptions, SimObject, execute, scene_xml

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
    return SimObject("box", corners, pose, mass_kg, friction)


def pinch(height_m: float) -> np.ndarray:
    """The Panda straight above the table, its pads' middle at this height."""
    pose = np.eye(4)
    pose[:3, :3] = DOWN
    pose[2, 3] = height_m + PAD_Z
    return pose


def test_a_pinch_across_a_small_box_lifts_it_and_one_above_it_lifts_nothing(panda):
    box = cube(0.05, 0.2)
    held = execute(panda, pinch(0.025), [box], "box")
    assert held.held and held.phase is None
    assert held.slip_m < 0.005
    assert held.target_lift_m == pytest.approx(ExecutionOptions().lift_m, abs=0.01)
    above = execute(panda, pinch(0.075), [box], "box")  # the pads 2.5 cm above the box's top
    assert not above.held and above.phase == "lift" and abs(above.target_lift_m) < 0.001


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
    drive on each closing joint (flexion and the thumb's opposition; the spreads are not driven)."""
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
    assert sim.nu == len(closing) == 13


def test_spheres_grasps_on_synthetic_objects_execute_to_a_named_end():
    """The Allegro's planned grasps on the bundled three-view objects, executed on their true meshes and
    labelled masses in the labelled table's frame: each holds or is lost in a named phase; the phases
    come in order, and an execution lost after the approach left the object where it stood until then."""
    from graspctl.pipeline.spheres.hand_model import hand_model_for
    from graspctl.pipeline.spheres.planner import SpheresPlanner, object_clouds
    from graspctl.pipeline.spheres.search import SpheresOptions
    from graspctl.reports.evaluate import load_ground_truth
    from graspctl.reports.grasp_metrics import ground_truth_scene

    spec = load_gripper("allegro")
    planner = SpheresPlanner(spec, SpheresOptions(grid_steps=12))
    centre = hand_model_for(spec).workspace_centroid
    truth = load_ground_truth(DEMO / "single-3view")
    ends = []
    for cloud in object_clouds(DEMO / "single-3view"):
        grasp = planner.plan(cloud).best
        assert grasp is not None
        ground = truth.by_capture[cloud.reference_id]
        meshes = ground_truth_scene(ground, truth.mesh_root).meshes
        plane = np.asarray(ground.labels.table_plane, dtype=float)
        world = table_frame(plane)
        objects = [
            SimObject(o.object_id, transform_points(world, meshes[o.object_id][0]), np.eye(4), o.mass_kg)
            for o in ground.labels.objects
        ]
        assert min(o.vertices[:, 2].min() for o in objects) == pytest.approx(0.0, abs=0.002)
        pose = world @ make_transform(grasp.rotation, grasp.position)
        end = execute(
            closing_model(spec),
            pose,
            objects,
            ground.labels.objects[0].object_id,
            approach_axis=tuple(centre),
        )
        phases = [name for name, _ in end.timeline]
        assert phases == ["approach", "close", "lift", "hold"][: len(phases)]
        assert end.held == (end.phase is None) and end.phase in (None, "approach", "lift", "hold")
        if end.phase != "approach":
            assert phases[:2] == ["approach", "close"]
        ends.append(end.phase)
    assert len(ends) == 2
