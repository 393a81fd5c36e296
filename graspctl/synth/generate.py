"""Labelled datasets: scenes of a preset rendered to captures and written through the foundation writers.

A dataset folder holds `dataset.json` (`graspctl.dataset/1`), `meshes/` (every object class used, as PLY,
which the labels reference) and the captures: a capture folder `captures/` with labels and masks inline,
or a bag / MCAP `captures.*` with the labels and masks beside it in `labels/`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.core.capture import Capture
from graspctl.core.labels import SceneLabels
from graspctl.io.atomic import atomic_path
from graspctl.io.bag_writer import write_mcap, write_rosbag1, write_rosbag2
from graspctl.io.dataset import DATASET_FILE, DATASET_SCHEMA, container_name
from graspctl.io.folder import write_folder
from graspctl.io.labels_json import write_labels
from graspctl.io.mesh_files import write_mesh_ply
from graspctl.io.names import named_file
from graspctl.synth.catalog import ObjectClass, default_ycb_root, mesh_file_name, ycb_classes
from graspctl.synth.labelling import scene_labels
from graspctl.synth.presets import (
    CAMERAS,
    OBLIQUE_PRESETS,
    PRESETS,
    build_layout,
    sample_cameras,
    scene_rig,
)
from graspctl.synth.render import Body, DepthNoise, Lighting, render

# RealSense D435 colour camera at 640x480
D435_COLOR = CameraIntrinsics.from_focal(640, 480, 615.3, 615.5, 324.2, 237.7)


def d435_color(width: int, height: int) -> CameraIntrinsics:
    """The D435 colour camera in another mode: `D435_COLOR` scaled by height / 480 about its principal
    point, the wider modes (1280x720) seeing more at the sides."""
    if width < 64 or height < 48 or width > 4096 or height > 4096:
        raise ValueError(f"resolution must lie within 64x48 and 4096x4096, not {width}x{height}")
    if (width, height) == (D435_COLOR.width, D435_COLOR.height):
        return D435_COLOR
    scale = height / D435_COLOR.height
    cx = (D435_COLOR.cx + 0.5) * scale - 0.5 + (width - D435_COLOR.width * scale) / 2
    cy = (D435_COLOR.cy + 0.5) * scale - 0.5
    return CameraIntrinsics.from_focal(width, height, D435_COLOR.fx * scale, D435_COLOR.fy * scale, cx, cy)


FRAME_PERIOD_NS = 33_333_333
FORMATS = ("folder", "bag", "rosbag2", "mcap")


@dataclass(frozen=True)
class SynthOptions:
    preset: str
    count: int = 10
    seed: int = 0
    format: str = "folder"
    objects: str = "all"  # "all" (YCB scans and parametric shapes) or "parametric"
    intrinsics: CameraIntrinsics = D435_COLOR
    noise: DepthNoise = field(default_factory=DepthNoise)
    ycb_root: str | None = None
    per_scene: int | None = None  # objects per scene (tabletop, dense, bin, msc-bin); None: the preset's
    # "preset": the preset's distribution (tabletop, dense and bin: half overhead, half oblique);
    # "overhead": the preset's own overhead rig; "oblique": cameras as real datasets place them
    camera: str = "preset"
    appearance: str = "fixed"  # "fixed": each class's own colour; "varied": random colours, light, texture

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; choose one of {', '.join(PRESETS)}")
        if self.format not in FORMATS:
            raise ValueError(f"unknown format {self.format!r}; choose one of {', '.join(FORMATS)}")
        if self.objects not in ("all", "parametric"):
            raise ValueError("objects must be 'all' or 'parametric'")
        if self.count < 1:
            raise ValueError("count must be at least 1")
        if self.per_scene is not None and self.per_scene < 1:
            raise ValueError("per-scene must be at least 1")
        if self.camera not in CAMERAS:
            raise ValueError(f"unknown camera {self.camera!r}; choose one of {', '.join(CAMERAS)}")
        if self.appearance not in APPEARANCES:
            raise ValueError(
                f"unknown appearance {self.appearance!r}; choose one of {', '.join(APPEARANCES)}"
            )
        if self.camera == "oblique" and self.preset not in OBLIQUE_PRESETS:
            raise ValueError(f"--camera oblique is for the {', '.join(OBLIQUE_PRESETS)} presets")

    def ycb(self) -> dict[str, ObjectClass]:
        if self.objects == "parametric":
            return {}
        return ycb_classes(str(self.ycb_root or default_ycb_root()))


def render_scene(options: SynthOptions, index: int, first_capture: int = 0) -> list[Capture]:
    """All captures of scene `index` (three for single-3view, one otherwise), labelled; deterministic."""
    rng = np.random.default_rng([options.seed, index])
    layout, rig = build_layout(options.preset, rng, options.ycb(), options.per_scene)
    cameras = sample_cameras(scene_rig(options.preset, options.camera, rig, rng), rng)
    bodies = [Body(s.mesh, s.color, 0) for s in layout.static] + [
        Body(
            o.world_mesh,
            o.object_class.color,
            i + 1,
            o.object_class.metallic,
            np.linalg.inv(o.T_world_object),
        )
        for i, o in enumerate(layout.objects)
    ]
    lighting = Lighting()
    if options.appearance == "varied":  # its own random stream: the scene's geometry is the fixed one's
        bodies, lighting = varied_appearance(bodies, np.random.default_rng([options.seed, index, 1]))
    captures = []
    for view_index, T_world_camera in enumerate(cameras):
        baseline = options.noise.baseline_m if options.noise.enabled and options.noise.stereo else 0.0
        view = render(bodies, options.intrinsics, T_world_camera, baseline, lighting)
        extras = {"preset": options.preset, "scene": index, "view": view_index, "seed": options.seed}
        labels = scene_labels(layout, T_world_camera, view, options.intrinsics, rng, extras)
        number = first_capture + view_index
        captures.append(
            Capture(
                id=f"{number:06d}",
                stamp_ns=number * FRAME_PERIOD_NS,
                color=view.color,
                depth=options.noise.apply(view, rng, options.intrinsics.fx),
                intrinsics=options.intrinsics,
                T_world_camera=T_world_camera,
                metallic_mask=view.metallic,
                instance_mask=view.instances,
                labels=labels,
            )
        )
    return captures


STEREO_FIELDS = ("stereo", "baseline_m", "flying_share", "disparity_step_px")


def _noise_description(noise: DepthNoise) -> dict:
    """The noise model as dataset.json records it; the stereo effects only when they are on (datasets
    made without them read as they always did)."""
    described = asdict(noise)
    if not noise.stereo:
        described = {k: v for k, v in described.items() if k not in STEREO_FIELDS}
    if noise.depth_pitch_px == 1.0:
        del described["depth_pitch_px"]
    return described


APPEARANCES = ("fixed", "varied")


def varied_appearance(bodies: list[Body], rng: np.random.Generator) -> tuple[list[Body], Lighting]:
    """Random colours for every body (objects anywhere in RGB, not too dark for the sensor to see;
    static bodies from dark grey to light wood), a light from anywhere in the upper hemisphere above 30
    degrees, and texture cells of 1-8 cm: what a learned planner must not rely on."""
    varied = []
    for body in bodies:
        if body.instance_id == 0:
            shade = rng.uniform(60, 200)
            tint = rng.uniform([0.85, 0.8, 0.7], [1.15, 1.05, 1.0])
            red, green, blue = (int(c) for c in np.clip(shade * tint, 0, 255))
        else:
            red, green, blue = (int(c) for c in rng.integers(40, 256, 3))
        color = (red, green, blue)
        varied.append(replace(body, color=color))
    azimuth, elevation = rng.uniform(0, 2 * np.pi), rng.uniform(np.radians(30), np.radians(90))
    direction = (np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation))
    return varied, Lighting(direction=direction, cell_m=float(rng.uniform(0.01, 0.08)))


def views_per_scene(preset: str) -> int:
    return 3 if preset == "single-3view" else 1


def generate(options: SynthOptions, on_scene: Callable[[int], None] | None = None) -> Iterator[Capture]:
    per_scene = views_per_scene(options.preset)
    for index in range(options.count):
        yield from render_scene(options, index, index * per_scene)
        if on_scene:
            on_scene(index)


def write_dataset(
    out: str | Path, options: SynthOptions, on_scene: Callable[[int], None] | None = None
) -> Path:
    """Generate and write a whole dataset atomically; returns the dataset folder."""
    out = Path(out)
    used: dict[str, None] = {}  # the classes the scenes hold, in the order they first appear
    with atomic_path(out) as tmp:
        tmp.mkdir()

        def captures() -> Iterator[Capture]:
            for capture in generate(options, on_scene):
                for obj in labels_of(capture).objects:
                    used[obj.class_name] = None
                if options.format != "folder":
                    _write_sidecar(tmp / "labels", capture)
                yield capture

        target = tmp / container_name(options.format)
        writer: dict[str, Callable[[Path, Iterable[Capture]], None]] = {
            "folder": write_folder,
            "bag": write_rosbag1,
            "rosbag2": write_rosbag2,
            "mcap": write_mcap,
        }
        writer[options.format](target, captures())
        catalog = {**_parametric(), **options.ycb()}
        (tmp / "meshes").mkdir()
        for name in used:
            mesh = catalog[name].mesh
            write_mesh_ply(tmp / "meshes" / mesh_file_name(name), mesh.vertices, mesh.triangles)
        description = {
            "schema": DATASET_SCHEMA,
            "preset": options.preset,
            "count": options.count,
            "seed": options.seed,
            "format": options.format,
            "objects": options.objects,
            "per_scene": options.per_scene,
            "captures": target.name,
            "views_per_scene": views_per_scene(options.preset),
            "intrinsics": options.intrinsics.to_dict(),
            **({"camera": options.camera} if options.camera != "preset" else {}),
            **({"appearance": options.appearance} if options.appearance != "fixed" else {}),
            "noise": _noise_description(options.noise),
            "classes": {
                n: {"mass_kg": catalog[n].mass_kg, "metallic": catalog[n].metallic} for n in sorted(used)
            },
        }
        (tmp / DATASET_FILE).write_text(json.dumps(description, indent=1) + "\n")
    return out


def _parametric() -> dict[str, ObjectClass]:
    from graspctl.synth.catalog import parametric_classes

    return parametric_classes()


def labels_of(capture: Capture) -> SceneLabels:
    """A generated capture's labels (every scene graspctl makes is labelled)."""
    assert capture.labels is not None
    return capture.labels


def _write_sidecar(folder: Path, capture: Capture) -> None:
    folder.mkdir(exist_ok=True)
    write_labels(named_file(folder, capture.id, ".labels.json"), labels_of(capture))
    assert (
        capture.instance_mask is not None and capture.metallic_mask is not None
    )  # generated scenes have both
    instances = capture.instance_mask.astype(np.uint16)
    cv2.imwrite(str(named_file(folder, capture.id, ".instances.png")), instances)
    metallic = capture.metallic_mask.astype(np.uint8) * 255
    cv2.imwrite(str(named_file(folder, capture.id, ".metallic.png")), metallic)
