"""The objects scenes are made of: YCB scans plus parametric shapes, each with a mass and a material."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from graspctl.core import meshes
from graspctl.core.meshes import Mesh
from graspctl.errors import InputError

STEEL_KG_M3 = 7850.0


@dataclass(frozen=True)
class ObjectClass:
    """One kind of object; the mesh is in the object frame, metres."""

    name: str
    mesh: Mesh
    mass_kg: float
    metallic: bool
    color: tuple[int, int, int]
    flat_top: bool = False
    source: str = "parametric"


YCB_COLORS = {
    "banana": (230, 200, 60),
    "cracker_box": (200, 40, 35),
    "foam_brick": (190, 60, 50),
    "gelatin_box": (210, 50, 120),
    "master_chef_can": (40, 80, 160),
    "mustard_bottle": (240, 210, 30),
    "potted_meat_can": (60, 90, 170),
    "power_drill": (40, 40, 45),
    "scissors": (150, 150, 160),
    "tomato_soup_can": (200, 50, 40),
}
YCB_METALLIC = {"scissors", "master_chef_can", "potted_meat_can", "tomato_soup_can"}
YCB_FLAT_TOP = {
    "cracker_box",
    "gelatin_box",
    "foam_brick",
    "master_chef_can",
    "potted_meat_can",
    "tomato_soup_can",
}


def load_ycb(folder: Path) -> ObjectClass:
    """A YCB object from its pybullet folder: the visual mesh, scaled as its URDF says, and the URDF mass."""
    import open3d as o3d

    urdf = folder / "model.urdf"
    try:
        root = ET.parse(urdf).getroot()
        mass = float(_element(root, ".//inertial/mass").get("value", "nan"))
        scale_text = _element(root, ".//visual//mesh").get("scale", "1 1 1")
        scale = np.array([float(v) for v in scale_text.split()])
    except (OSError, ET.ParseError, AttributeError, ValueError) as err:
        raise InputError(urdf, f"not a readable object URDF ({err})") from None
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)  # the snapshot lacks texture maps
    loaded = o3d.io.read_triangle_mesh(str(folder / "textured_simple_reoriented.obj"))
    if len(loaded.triangles) == 0:
        raise InputError(folder / "textured_simple_reoriented.obj", "no triangles")
    loaded.remove_duplicated_vertices()
    mesh = Mesh.from_open3d(loaded)
    mesh = Mesh(mesh.vertices * scale, mesh.triangles)
    name = folder.name
    return ObjectClass(
        name=name,
        mesh=mesh,
        mass_kg=mass,
        metallic=name in YCB_METALLIC,
        color=YCB_COLORS.get(name, (150, 150, 150)),
        flat_top=name in YCB_FLAT_TOP,
        source=f"ycb:{name}",
    )


def _element(root: ET.Element, path: str) -> ET.Element:
    """The first element at `path`, or a ValueError naming the path."""
    found = root.find(path)
    if found is None:
        raise ValueError(f"no {path} element")
    return found


def _solid(
    name: str,
    mesh: Mesh,
    density: float,
    color: tuple[int, int, int],
    metallic: bool = False,
    flat_top: bool = False,
) -> ObjectClass:
    return ObjectClass(name, mesh, float(mesh.volume * density), metallic, color, flat_top)


@cache
def parametric_classes() -> dict[str, ObjectClass]:
    """Shapes for the sizes the scans miss, the thin metallic parts and the multi-cup paper's object set."""
    bottle_profile = np.array(
        [
            [0, 0],
            [0.03, 0],
            [0.032, 0.01],
            [0.032, 0.14],
            [0.02, 0.17],
            [0.013, 0.19],
            [0.013, 0.21],
            [0, 0.21],
        ]
    )
    bottle = meshes.revolved(bottle_profile - [0, 0.09])
    spoon = meshes.merged(
        [
            meshes.box((0.12, 0.014, 0.003), 0.005),
            meshes.cylinder(0.02, 0.003, 24).transformed(_shift(0.079, 0, 0)),
        ]
    )
    sprayer = meshes.merged(
        [
            meshes.box((0.07, 0.045, 0.16)),
            meshes.box((0.03, 0.08, 0.045)).transformed(_shift(0, 0.015, 0.1015)),
        ]
    )
    detergent = meshes.merged(
        [
            meshes.box((0.11, 0.065, 0.20)),
            meshes.cylinder(0.018, 0.03, 24).transformed(_shift(0.03, 0, 0.114)),
        ]
    )
    shapes = [
        _solid("box_small", meshes.box((0.05, 0.07, 0.04)), 500, (70, 160, 80), flat_top=True),
        _solid("box_medium", meshes.box((0.08, 0.12, 0.06)), 400, (220, 140, 40), flat_top=True),
        _solid("box_flat", meshes.box((0.15, 0.10, 0.03)), 450, (90, 120, 200), flat_top=True),
        _solid("box_tall", meshes.box((0.06, 0.06, 0.15)), 350, (180, 90, 160), flat_top=True),
        _solid("cylinder_can", meshes.cylinder(0.033, 0.10, 48, 10), 900, (200, 200, 80), flat_top=True),
        _solid("cylinder_wide", meshes.cylinder(0.045, 0.14, 48, 14), 600, (60, 170, 170), flat_top=True),
        _solid("bottle", bottle, 500, (120, 200, 230)),
        _solid("plate", meshes.box((0.10, 0.06, 0.004), 0.005), STEEL_KG_M3, (170, 170, 175), metallic=True),
        _solid("washer", meshes.annulus(0.025, 0.012, 0.003), STEEL_KG_M3, (160, 160, 150), metallic=True),
        _solid("spoon", spoon, STEEL_KG_M3, (190, 190, 195), metallic=True),
        _solid("sprayer", sprayer, 450, (230, 230, 235)),
        _solid("detergent", detergent, 500, (240, 120, 30), flat_top=True),
    ]
    return {s.name: s for s in shapes}


def _shift(x: float, y: float, z: float) -> np.ndarray:
    """Composite shapes overlap their parts by 1 mm: coincident faces would confuse inside/outside tests."""
    transform = np.eye(4)
    transform[:3, 3] = [x, y, z]
    return transform


@cache
def ycb_classes(root: str) -> dict[str, ObjectClass]:
    folder = Path(root)
    names = sorted(p.name for p in folder.iterdir() if (p / "model.urdf").exists()) if folder.is_dir() else []
    return {name: load_ycb(folder / name) for name in names}


def default_ycb_root() -> Path:
    """Where the YCB meshes are looked for: $GRASPCTL_YCB_MESHES, else ../shared/data/ycb-meshes from here."""
    import os

    env = os.environ.get("GRASPCTL_YCB_MESHES")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        candidate = parent / "shared" / "data" / "ycb-meshes"
        if candidate.is_dir():
            return candidate
    return Path("ycb-meshes")


def mesh_file_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) + ".ply"
