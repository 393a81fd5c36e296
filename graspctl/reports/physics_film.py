"""Filmstrips of simulated grasps for report.html: four frames of one execution (the settled scene, the
closing or activation, the lift, the end), rendered by MuJoCo's offscreen renderer (EGL; `MUJOCO_GL`
picks another backend). Where no offscreen OpenGL can be made, no filmstrip is drawn and the report's
notes say why.

The strips show the best and the worst simulated capture of the report: the best is the best-scored
grasp that held; the worst, the best-scored grasp that the geometric check passed and the simulation
did not (else the best-scored that failed both).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from graspctl.grippers.registry import load_gripper
from graspctl.grippers.simulation import UNSTABLE, load_mujoco
from graspctl.io.grasp_json import read_grasps
from graspctl.reports.physical_scene import PhysicalScene
from graspctl.reports.physics_checks import PhysicsOptions, execute_setup, grasp_setup

SIZE = (240, 320)  # frame height, width (pixels)
VIEW = {"distance": 0.8, "azimuth": 135.0, "elevation": -35.0}  # the camera, around the target
SHOWN = ("settle", "close", "activate", "lift")  # the phases drawn, with the last


def choose(table: pd.DataFrame) -> dict[str, pd.Series]:
    """The best and the worst simulated capture of the physics table (see the module's description)."""
    tested = table["physics_cause"] != UNSTABLE  # a scene that does not stand tests no grasp
    simulated = table[table["physics_valid"].notna() & table["rank"].notna() & tested]
    if "score" in simulated:
        simulated = simulated.sort_values("score", ascending=False)
    chosen: dict[str, pd.Series] = {}
    held = simulated[simulated["physics_valid"].astype(bool)]
    if len(held):
        chosen["best"] = held.iloc[0]
    failed = simulated[~simulated["physics_valid"].astype(bool)]
    surprising = failed[failed["valid"].astype(bool)]
    if len(surprising) or len(failed):
        chosen["worst"] = (surprising if len(surprising) else failed).iloc[0]
    return chosen


def filmstrip(
    row: pd.Series, scene: PhysicalScene, targets: list[str], options: PhysicsOptions
) -> bytes | None:
    """The PNG strip of the row's grasp executed on the scene; None when it has no simulated tool.
    Raises RuntimeError when no offscreen OpenGL context can be made."""
    mujoco = load_mujoco()
    plan = read_grasps(Path(str(row["file"])))
    grasp = next(g for g in plan.grasps if g.rank == int(row["rank"]))
    setup = grasp_setup(grasp, load_gripper(plan.gripper), scene)
    if setup is None:
        return None
    frames: list[tuple[str, np.ndarray]] = []
    renderer: list[Any] = []

    def observe(phase: str, sim: Any, data: Any) -> None:
        try:
            if not renderer:
                renderer.append(mujoco.Renderer(sim, *SIZE))
        except Exception as err:  # no offscreen context: the caller notes it
            raise RuntimeError(f"no offscreen OpenGL ({err})") from None
        camera = mujoco.MjvCamera()
        camera.lookat[:] = data.xipos[sim.body(targets[0]).id]
        camera.distance, camera.azimuth, camera.elevation = (
            VIEW["distance"],
            VIEW["azimuth"],
            VIEW["elevation"],
        )
        renderer[0].update_scene(data, camera)
        frames.append((phase, renderer[0].render().copy()))

    try:
        end = execute_setup(setup, scene, targets, options, observer=observe)
    finally:
        for each in renderer:
            each.close()
    shown = [f for f in frames[:-1] if f[0] in SHOWN][:3] + frames[-1:]
    return _strip(shown, f"{row['capture']} {plan.planner} / {plan.gripper}: {end.cause or 'held'}")


def _strip(frames: list[tuple[str, np.ndarray]], title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(frames), figsize=(3.2 * len(frames), 2.9))
    for axis, (phase, image) in zip(np.atleast_1d(axes), frames, strict=True):
        axis.imshow(image)
        axis.set_title(phase, fontsize="small")
        axis.axis("off")
    figure.suptitle(title, fontsize="small")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=90, bbox_inches="tight")
    plt.close(figure)
    return buffer.getvalue()
