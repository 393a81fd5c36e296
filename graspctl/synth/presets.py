"""Scene presets matching the papers' experiments: which objects, where, and from where they are seen."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspctl.core.meshes import box
from graspctl.synth.catalog import ObjectClass, parametric_classes
from graspctl.synth.placement import (
    CollisionWorld,
    Layout,
    PlacedObject,
    StablePose,
    StaticBody,
    drop,
    footprint,
    footprints_apart,
    slide,
    stable_poses,
    yawed,
)

TABLE_SIZE = (1.2, 0.8, 0.04)
TABLE_COLOR = (150, 115, 80)
BIN_INNER = (0.40, 0.30)
BIN_HEIGHT = 0.12
BIN_WALL = 0.01
BIN_COLOR = (70, 75, 85)
MSC_PILE_M = 0.13  # msc-bin: objects stand at most this far above the bin's rim
ATTEMPTS = 60

PRESETS = ("tabletop", "dense", "bin", "double", "metallic", "single-3view", "msc-bin")


@dataclass(frozen=True)
class CameraRig:
    """How the camera(s) of a scene are sampled: distance to the target, tilt from vertical, views."""

    distance: tuple[float, float]
    tilt_deg: tuple[float, float]
    views: int = 1
    target_height: float = 0.0
    along_x: bool = True  # single views: the image's long side along the work area's long (x) side
    roll_deg: float = 0.0  # the camera turned about its optical axis by up to this much either way
    any_azimuth: bool = False  # single views: seen from any side, not only along x


# Cameras as real datasets place them: 25-90 degrees above the table (tilt 0-65 degrees from straight
# down), 0.4-1.2 m from the scene's centre, a few degrees of roll, from any side.
OBLIQUE_RIG = CameraRig(distance=(0.4, 1.2), tilt_deg=(0.0, 65.0), roll_deg=5.0, any_azimuth=True)
CAMERAS = ("preset", "overhead", "oblique")
OBLIQUE_PRESETS = ("tabletop", "dense", "bin", "msc-bin")
# the presets whose own camera distribution holds real datasets' oblique views: a scene is seen from
# the oblique rig with this probability, else from the preset's overhead rig
MIXED_PRESETS = ("tabletop", "dense", "bin")
OBLIQUE_SHARE = 0.5


def scene_rig(preset: str, camera: str, overhead: CameraRig, rng: np.random.Generator) -> CameraRig:
    """The rig a scene's cameras are drawn from: `camera` "overhead" (the preset's own `overhead`
    rig), "oblique" (`OBLIQUE_RIG`), or "preset", the preset's distribution: for `MIXED_PRESETS`
    oblique with probability `OBLIQUE_SHARE` (one draw from `rng`), else overhead."""
    if camera == "oblique":
        return OBLIQUE_RIG
    if camera == "preset" and preset in MIXED_PRESETS and rng.random() < OBLIQUE_SHARE:
        return OBLIQUE_RIG
    return overhead


@dataclass
class Scene:
    layout: Layout
    T_world_cameras: list[np.ndarray]
    preset: str


def table() -> StaticBody:
    size = np.array(TABLE_SIZE)
    center = np.array([0.0, 0.0, -size[2] / 2])
    return StaticBody("table", box(tuple(size), 0.2).transformed(_at(center)), TABLE_COLOR, center, size)


def bin_walls() -> list[StaticBody]:
    (ix, iy), h, t = BIN_INNER, BIN_HEIGHT, BIN_WALL
    walls = []
    for name, center, size in (
        ("bin_wall_+x", (ix / 2 + t / 2, 0, h / 2), (t, iy + 2 * t, h)),
        ("bin_wall_-x", (-ix / 2 - t / 2, 0, h / 2), (t, iy + 2 * t, h)),
        ("bin_wall_+y", (0, iy / 2 + t / 2, h / 2), (ix, t, h)),
        ("bin_wall_-y", (0, -iy / 2 - t / 2, h / 2), (ix, t, h)),
    ):
        walls.append(
            StaticBody(
                name, box(size, 0.05).transformed(_at(center)), BIN_COLOR, np.array(center), np.array(size)
            )
        )
    return walls


def _at(center: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, 3] = center
    return transform


def _pick(rng: np.random.Generator, classes: list[ObjectClass], count: int) -> list[ObjectClass]:
    return [classes[i] for i in rng.choice(len(classes), size=count, replace=count > len(classes))]


def _separated(
    layout: Layout,
    rng: np.random.Generator,
    classes: list[ObjectClass],
    area: np.ndarray | tuple[float, float],
    margin: float = 0.015,
    reach: float = 0.05,
) -> None:
    """Objects standing on the table in their stable poses, footprints at least `margin` apart.

    Positions are drawn in `area`; footprints may stick out of it by `reach`."""
    prints = [footprint(o.world_mesh) for o in layout.objects]
    for cls in classes:
        poses = stable_poses(cls.mesh)
        for _ in range(ATTEMPTS):
            pose = poses[rng.choice(len(poses), p=_weights(poses))]
            xy = rng.uniform(-1, 1, 2) * np.asarray(area) / 2
            placed = PlacedObject(
                f"{len(layout.objects)}", cls, yawed(pose, rng.uniform(0, 2 * np.pi), xy, cls.mesh)
            )
            shape = footprint(placed.world_mesh)
            inside = np.all(np.abs(shape) <= np.asarray(area) / 2 + reach)
            if inside and all(footprints_apart(shape, other, margin) for other in prints):
                layout.objects.append(placed)
                prints.append(shape)
                break


def _piled(
    layout: Layout,
    rng: np.random.Generator,
    classes: list[ObjectClass],
    area: np.ndarray | tuple[float, float],
    inside_bin: bool,
    slide_together: bool,
    settle: int = 1,
    max_top: float | None = None,
) -> None:
    """Objects dropped into an area in turn, resting on the table, the bin floor or each other.

    With `settle` > 1 each object takes the lowest of that many rests, as objects poured into a bin
    settle into gaps instead of towering; an object that can only rest with its top above `max_top`
    is left out (resting poses come from contact, not physics, and tall piles balance on corners)."""
    half = np.asarray(area) / 2
    for cls in classes:
        poses = stable_poses(cls.mesh)
        world = CollisionWorld(layout)
        top = max((b.vertices[:, 2].max() for b in world.bodies), default=0.0)
        rests = []
        for _ in range(ATTEMPTS):
            pose = poses[rng.choice(len(poses), p=_weights(poses))]
            xy = rng.uniform(-1, 1, 2) * half
            placed = PlacedObject(
                f"{len(layout.objects)}", cls, yawed(pose, rng.uniform(0, 2 * np.pi), xy, cls.mesh)
            )
            if inside_bin and np.any(
                np.abs(footprint(placed.world_mesh)) > np.asarray(BIN_INNER) / 2 - 0.003
            ):
                continue
            rested = drop(world, placed, top + 0.01)
            if rested is None or (max_top is not None and rested.world_mesh.vertices[:, 2].max() > max_top):
                continue
            on_table = rested.world_mesh.vertices[:, 2].min() < 0.002
            if slide_together and on_table and layout.objects:
                towards = -rested.T_world_object[:2, 3]
                if np.linalg.norm(towards) > 1e-6:
                    direction = np.append(towards / np.linalg.norm(towards), 0.0)
                    rested = slide(world, rested, direction, limit=float(np.linalg.norm(towards)))
            rests.append(rested)
            if len(rests) >= settle:
                break
        if rests:
            layout.objects.append(min(rests, key=lambda r: r.world_mesh.vertices[:, 2].max()))


def _pairs(
    layout: Layout,
    rng: np.random.Generator,
    classes: list[ObjectClass],
    pairs: int,
    area: np.ndarray | tuple[float, float],
) -> None:
    """Pairs of flat-topped objects side by side (a few millimetres apart) at different heights."""
    flat = [c for c in classes if c.flat_top]
    for _ in range(ATTEMPTS):
        if len(layout.objects) >= 2 * pairs:
            break
        first, second = _pick(rng, flat, 2)
        pose_a = _flat_pose(first, rng)
        pose_b = _flat_pose(second, rng)
        if pose_a is None or pose_b is None:
            continue
        yaw = rng.uniform(0, 2 * np.pi)
        xy = rng.uniform(-1, 1, 2) * np.asarray(area) / 2
        a = PlacedObject(f"{len(layout.objects)}", first, yawed(pose_a, yaw, xy, first.mesh))
        side = np.array([np.cos(yaw), np.sin(yaw)])
        b = PlacedObject(
            f"{len(layout.objects) + 1}", second, yawed(pose_b, yaw, xy + 0.4 * side, second.mesh)
        )
        height_a = a.world_mesh.vertices[:, 2].max()
        height_b = b.world_mesh.vertices[:, 2].max()
        if abs(height_a - height_b) < 0.01:
            continue
        gap = rng.uniform(0.002, 0.008)
        world = CollisionWorld(Layout([], [a]))
        touching = slide(world, b, np.append(-side, 0.0), limit=0.4).T_world_object.copy()
        touching[:2, 3] += gap * side
        b = PlacedObject(b.object_id, second, touching)
        prints = [footprint(o.world_mesh) for o in layout.objects]
        shapes = [footprint(a.world_mesh), footprint(b.world_mesh)]
        inside = all(np.all(np.abs(s) <= np.asarray(area) / 2 + 0.05) for s in shapes)
        if inside and all(footprints_apart(s, p, 0.03) for s in shapes for p in prints):
            layout.objects += [a, b]


def _flat_pose(cls: ObjectClass, rng: np.random.Generator) -> StablePose | None:
    poses = [p for p in stable_poses(cls.mesh) if p.flat_top]
    return poses[rng.choice(len(poses), p=_weights(poses))] if poses else None


def _weights(poses: list[StablePose]) -> np.ndarray:
    areas = np.array([p.area for p in poses])
    return areas / areas.sum()


def _classes(ycb: dict[str, ObjectClass], *names: str) -> list[ObjectClass]:
    every = {**parametric_classes(), **ycb}
    return [every[n] for n in names if n in every]


def build_layout(
    preset: str, rng: np.random.Generator, ycb: dict[str, ObjectClass], per_scene: int | None = None
) -> tuple[Layout, CameraRig]:
    """Place the objects of one scene of `preset`; `ycb` may be empty (parametric objects only).

    `per_scene` fixes how many objects tabletop, dense, bin and msc-bin scenes try to hold (as many as
    fit are placed); otherwise each preset draws its own count."""

    def how_many(low: int, high: int) -> int:
        return per_scene if per_scene else int(rng.integers(low, high))

    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    everyday = [
        c for c in (*parametric_classes().values(), *ycb.values()) if not c.metallic or c.name == "scissors"
    ]
    everyday = [c for c in everyday if c.name not in ("plate", "washer", "spoon")]
    layout = Layout([table()])
    rig = CameraRig(distance=(0.75, 0.85), tilt_deg=(0, 15))
    if preset == "tabletop":
        _separated(layout, rng, _pick(rng, everyday, how_many(6, 8)), (0.6, 0.4))
    elif preset == "dense":
        _piled(
            layout,
            rng,
            _pick(rng, everyday, per_scene or 6),
            (0.30, 0.22),
            inside_bin=False,
            slide_together=True,
        )
        rig = CameraRig(distance=(0.5, 0.65), tilt_deg=(0, 25))
    elif preset in ("bin", "msc-bin"):
        layout.static += bin_walls()
        if preset == "bin":
            chosen = _pick(rng, everyday, how_many(6, 10))
        else:
            msc_set = _classes(
                ycb,
                "box_small",
                "box_medium",
                "box_flat",
                "box_tall",
                "cylinder_can",
                "cylinder_wide",
                "sprayer",
                "detergent",
                "cracker_box",
                "gelatin_box",
            )
            chosen = _pick(rng, msc_set, how_many(8, 13))
        _piled(
            layout,
            rng,
            chosen,
            np.asarray(BIN_INNER) - 0.02,
            inside_bin=True,
            slide_together=False,
            settle=6,
            max_top=None if preset == "bin" else BIN_HEIGHT + MSC_PILE_M,
        )
        rig = CameraRig(distance=(0.65, 0.8), tilt_deg=(0, 10))
    elif preset == "double":
        _pairs(layout, rng, everyday, int(rng.integers(2, 4)), (0.55, 0.35))
    elif preset == "metallic":
        metal = _classes(ycb, "plate", "washer", "spoon", "scissors")
        chosen = _pick(rng, metal, int(rng.integers(2, 4))) + _pick(rng, everyday, int(rng.integers(3, 5)))
        _separated(layout, rng, chosen, (0.5, 0.35))
        rig = CameraRig(distance=(0.7, 0.8), tilt_deg=(0, 15))
    elif preset == "single-3view":
        solid = [c for c in everyday if c.mesh.volume > 1e-4]
        _separated(layout, rng, _pick(rng, solid, 1), (0.04, 0.04), reach=0.3)
        rig = CameraRig(distance=(0.45, 0.55), tilt_deg=(35, 50), views=3, target_height=0.04)
    return layout, rig


def sample_cameras(rig: CameraRig, rng: np.random.Generator) -> list[np.ndarray]:
    """Camera poses looking down at the scene centre; several views spread evenly around it."""
    if rig.views == 1 and rig.along_x and not rig.any_azimuth:  # right = -x or +x, give or take 15 degrees
        base = np.pi / 2 + np.pi * rng.integers(0, 2) + np.radians(rng.uniform(-15, 15))
    else:
        base = rng.uniform(0, 2 * np.pi)
    poses = []
    for view in range(rig.views):
        azimuth = base + 2 * np.pi * view / rig.views + (rng.uniform(-0.15, 0.15) if rig.views > 1 else 0.0)
        tilt = np.radians(rng.uniform(*rig.tilt_deg))
        distance = rng.uniform(*rig.distance)
        target = np.array([*rng.uniform(-0.02, 0.02, 2), rig.target_height])
        offset = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)])
        pose = look_at(target + distance * offset, target, azimuth)
        if rig.roll_deg:
            pose[:3, :3] = pose[:3, :3] @ _about_z(np.radians(rng.uniform(-rig.roll_deg, rig.roll_deg)))
        poses.append(pose)
    return poses


def _about_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray, azimuth: float) -> np.ndarray:
    """T_world_camera of an optical frame at `eye` looking at `target` (z forward, y down in the image)."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    hint = np.array([-np.sin(azimuth), np.cos(azimuth), 0.0])
    right = hint - (hint @ forward) * forward
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    transform = np.eye(4)
    transform[:3, :3] = np.column_stack([right, down, forward])
    transform[:3, 3] = eye
    return transform
