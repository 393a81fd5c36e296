"""A deterministic corpus of faults built from graspctl's own writers and the shared real captures:
truncated and bit-flipped containers and files, lying headers, wrong encodings and sizes, NaN, inf,
negative, zero and huge values in numeric fields and options, duplicate and hostile ids.

Each fault is a folder of its own under the corpus root holding its inputs and its output folder, plus
what the command must do with it (`Fault.expect`):

- "refused": exit 2, and the one `graspctl: error:` line, the last on stderr, names `names`;
- "named_loss": exit 1, `failures.json` names every capture of `lost` (when known), and every other
  capture of `captures` has its output;
- "clean": exit 0 and every capture of `captures` has its output;
- "either": whichever of those three the damage leads to (a flipped byte that a format without
  checksums cannot notice may well be clean).
"""

from __future__ import annotations

import json
import os
import shutil
import struct
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from graspctl.core.camera import CameraIntrinsics
from graspctl.grippers.registry import load_gripper
from graspctl.io.bag_writer import BagWriteOptions, write_mcap, write_rosbag1, write_rosbag2
from graspctl.io.folder import write_folder
from graspctl.pipeline.planning import PlanRequest, plan_source
from tests.conftest import synthetic_capture

SMALL = CameraIntrinsics.from_focal(160, 120, 154.0, 154.0, 80.0, 60.0)
CAPTURE_IDS = [f"{i:06d}" for i in range(4)]
DETECTIONS = ".detections.json"
GRASPS = ".grasps.json"


@dataclass
class Fault:
    name: str
    args: list[str]
    expect: str
    cwd: str
    out: str | None = None
    names: str | None = None
    lost: list[str] | None = None
    captures: list[str] | None = None
    suffix: str = DETECTIONS
    env: dict[str, str] = field(default_factory=dict)
    marker: str | None = None  # a file that exists only if code from the data ran
    file_size_limit: int | None = None  # bytes: a full disk, as RLIMIT_FSIZE makes larger writes fail

    def to_dict(self) -> dict:
        return asdict(self)


class Corpus:
    """Builds faults one folder each; `base` holds the intact inputs they are made from."""

    def __init__(self, root: Path, shared: Path) -> None:
        self.root, self.shared = root, shared
        self.base = root / "base"
        self.faults: list[Fault] = []
        self._build_base()

    # --- helpers ------------------------------------------------------------------------------------

    def folder(self, name: str) -> Path:
        path = self.root / "faults" / f"{len(self.faults):03d}-{name}"
        path.mkdir(parents=True)
        return path

    def add(
        self, name: str, here: Path, args: list[str | Path], expect: str, quiet: bool = True, **kw
    ) -> None:
        out = here / "out"
        tail = ["-o", str(out)] + (["-q"] if quiet else [])
        self.faults.append(Fault(name, [str(a) for a in args] + tail, expect, str(here), str(out), **kw))

    def add_raw(self, name: str, here: Path, args: list[str | Path], expect: str, **kw) -> None:
        """A fault whose arguments already say where (or whether) to write."""
        self.faults.append(Fault(name, [str(a) for a in args], expect, str(here), **kw))

    def _build_base(self) -> None:
        rng = np.random.default_rng(11)
        captures = [synthetic_capture(i, rng, SMALL) for i in range(4)]
        chunks = BagWriteOptions(chunk_bytes=60_000)
        self.base.mkdir(parents=True)
        write_folder(self.base / "folder", captures)
        write_rosbag1(self.base / "a.bag", captures, chunks)
        write_rosbag2(self.base / "sqlite", captures, chunks, storage="sqlite3")
        write_rosbag2(self.base / "mcap2", captures, chunks, storage="mcap")
        write_mcap(self.base / "a.mcap", captures, chunks)

    def dataset_case(
        self, layout: str, captures: list[str], name: str, change: Callable[[Path], None], expect: str, **kw
    ) -> None:
        """A copy of the shared `layout` folder, changed, segmented; the error names the folder."""
        here = self.folder(name)
        data = self.copy(self.shared / layout, here)
        change(data)
        self.add(name, here, ["segment", data], expect, captures=captures, names=str(data), **kw)

    def copy(self, source: Path, here: Path, name: str | None = None) -> Path:
        target = here / (name or source.name)
        if source.is_dir():
            shutil.copytree(source, target)
        else:
            shutil.copy(source, target)
        return target


def truncate(path: Path, size: int) -> None:
    with path.open("r+b") as stream:
        stream.truncate(size)


def halve(path: Path) -> None:
    truncate(path, path.stat().st_size // 2)


def flip(path: Path, offset: int, count: int = 16) -> None:
    data = bytearray(path.read_bytes())
    offset = max(0, min(offset, len(data) - count))
    for i in range(offset, offset + count):
        data[i] ^= 0xA5
    path.write_bytes(bytes(data))


def edit_json(path: Path, change: Callable[[dict], None]) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


# --- containers ----------------------------------------------------------------------------------------

CONTAINERS = {"rosbag1": "a.bag", "rosbag2-sqlite": "sqlite", "rosbag2-mcap": "mcap2", "mcap": "a.mcap"}


def _storage_file(container: Path) -> Path:
    if container.is_file():
        return container
    return next(p for p in sorted(container.iterdir()) if p.suffix in (".db3", ".mcap"))


def container_faults(c: Corpus) -> None:
    for kind, name in CONTAINERS.items():
        for share in (0.1, 0.5, 0.9):
            here = c.folder(f"{kind}-cut-{share}")
            container = c.copy(c.base / name, here)
            target = _storage_file(container)
            truncate(target, int(target.stat().st_size * share))
            c.add(
                f"{kind} cut at {share:.0%}",
                here,
                ["segment", container],
                "either",
                names=str(container),
                captures=None,  # what lay past the cut is lost unnumbered: only what is written is checked
            )
        here = c.folder(f"{kind}-cut-last-byte")
        container = c.copy(c.base / name, here)
        target = _storage_file(container)
        truncate(target, target.stat().st_size - 1)
        c.add(
            f"{kind} without its last byte",
            here,
            ["segment", container],
            "either",
            names=str(container),
            captures=None,  # what lay past the cut is lost unnumbered: only what is written is checked
        )
        for where, share in (
            ("header", 0.0),
            ("record", 0.004),
            ("early", 0.3),
            ("middle", 0.5),
            ("late", 0.7),
            ("index", 0.995),
        ):
            here = c.folder(f"{kind}-flip-{where}")
            container = c.copy(c.base / name, here)
            target = _storage_file(container)
            flip(target, int(target.stat().st_size * share))
            c.add(
                f"{kind} bytes flipped in its {where}",
                here,
                ["segment", container],
                "either",
                names=str(container),
                captures=CAPTURE_IDS,
            )
    # MCAP chunks carry CRCs: a flipped payload byte must be a named loss, never a wrong image
    from mcap.reader import make_reader

    with (c.base / "a.mcap").open("rb") as stream:
        chunks = sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda i: i.chunk_start_offset)
    for number in (2, 4):
        here = c.folder(f"mcap-chunk-{number}-crc")
        container = c.copy(c.base / "a.mcap", here)
        chunk = chunks[number]
        flip(container, chunk.chunk_start_offset + chunk.chunk_length // 2)
        c.add(
            f"mcap chunk {number} with a payload that fails its CRC",
            here,
            ["segment", container],
            "named_loss",
            captures=CAPTURE_IDS,
        )
    for option, value in (("--color-topic", "/nope"), ("--depth-topic", "/nope"), ("--info-topic", "/nope")):
        here = c.folder(f"bag-topic{option}")
        c.add_raw(
            f"bag with {option} naming no topic",
            here,
            ["inspect", c.base / "a.bag", option, value],
            "refused",
            names=str(c.base / "a.bag"),
        )


# --- capture folders -----------------------------------------------------------------------------------


def _png_chunk_offset(path: Path, kind: bytes) -> int:
    data = path.read_bytes()
    offset = 8
    while offset < len(data):
        (length,) = struct.unpack(">I", data[offset : offset + 4])
        if data[offset + 4 : offset + 8] == kind:
            return offset
        offset += 12 + length
    raise ValueError(f"{path} has no {kind!r} chunk")


def folder_faults(c: Corpus) -> None:
    def folder_case(name: str, change: Callable[[Path], None], expect: str, **kw) -> None:
        here = c.folder(name)
        folder = c.copy(c.base / "folder", here)
        change(folder)
        if "names" in kw and kw["names"] is not None and not os.path.isabs(kw["names"]):
            kw["names"] = str(folder / kw["names"])
        c.add(name, here, ["segment", folder], expect, captures=CAPTURE_IDS, **kw)

    for share in (0.05, 0.5, 0.95):
        folder_case(
            f"depth png of 000001 cut at {share:.0%}",
            lambda f, s=share: truncate(
                f / "000001.depth.png", int((f / "000001.depth.png").stat().st_size * s)
            ),
            "named_loss",
            lost=["000001"],
        )
    folder_case(
        "colour png of 000002 cut in half",
        lambda f: halve(f / "000002.color.png"),
        "named_loss",
        lost=["000002"],
    )
    folder_case(
        "depth png of 000003 empty",
        lambda f: truncate(f / "000003.depth.png", 0),
        "named_loss",
        lost=["000003"],
    )
    folder_case(
        "depth png of 000001 with flipped IDAT bytes",
        lambda f: flip(f / "000001.depth.png", _png_chunk_offset(f / "000001.depth.png", b"IDAT") + 40),
        "named_loss",
        lost=["000001"],
    )

    def lying_ihdr(f: Path) -> None:
        path = f / "000002.depth.png"
        data = bytearray(path.read_bytes())
        data[16:24] = struct.pack(">II", 100_000, 100_000)
        path.write_bytes(bytes(data))

    folder_case("depth png whose header claims 100000x100000", lying_ihdr, "named_loss", lost=["000002"])

    def jpeg_cut(f: Path) -> None:
        import cv2

        image = cv2.imread(str(f / "000001.color.png"))
        (f / "000001.color.png").unlink()
        cv2.imwrite(str(f / "000001.color.jpg"), image)
        halve(f / "000001.color.jpg")

    folder_case("colour jpeg cut in half", jpeg_cut, "named_loss", lost=["000001"])

    def eight_bit_depth(f: Path) -> None:
        import cv2

        cv2.imwrite(str(f / "000002.depth.png"), np.full((120, 160), 200, np.uint8))

    folder_case("8-bit depth png", eight_bit_depth, "named_loss", lost=["000002"])

    def wrong_size_depth(f: Path) -> None:
        import cv2

        cv2.imwrite(str(f / "000003.depth.png"), np.full((60, 80), 700, np.uint16))

    folder_case("depth half the colour size", wrong_size_depth, "named_loss", lost=["000003"])

    def npy_depth(dtype: str) -> Callable[[Path], None]:
        def change(f: Path) -> None:
            (f / "000001.depth.png").unlink()
            if dtype == "object":
                array = np.empty((), dtype=object)
                array[()] = {"depth": 1}
                np.save(f / "000001.depth.npy", array, allow_pickle=True)
            else:
                np.save(f / "000001.depth.npy", np.full((120, 160), 700, dtype=dtype))

        return change

    folder_case("depth npy of int64", npy_depth("int64"), "named_loss", lost=["000001"])
    folder_case("depth npy holding a pickled object", npy_depth("object"), "named_loss", lost=["000001"])
    folder_case(
        "colour png of 000000 missing",
        lambda f: (f / "000000.color.png").unlink(),
        "named_loss",
        lost=["000000"],
    )

    camera_values = [
        ("fx NaN", lambda d: d["K"][0].__setitem__(0, float("nan"))),
        ("fx zero", lambda d: d["K"][0].__setitem__(0, 0.0)),
        ("fx negative", lambda d: d["K"][0].__setitem__(0, -154.0)),
        ("fy a string", lambda d: d["K"][1].__setitem__(1, "abc")),
        ("cx inf", lambda d: d["K"][0].__setitem__(2, float("inf"))),
        ("width zero", lambda d: d.__setitem__("width", 0)),
        ("width huge", lambda d: d.__setitem__("width", 10**9)),
        ("height negative", lambda d: d.__setitem__("height", -120)),
        ("depth_scale zero", lambda d: d.__setitem__("depth_scale", 0)),
        ("depth_scale negative", lambda d: d.__setitem__("depth_scale", -0.001)),
        ("depth_scale NaN", lambda d: d.__setitem__("depth_scale", float("nan"))),
        ("depth_scale a string", lambda d: d.__setitem__("depth_scale", "x")),
        ("K missing", lambda d: d.pop("K")),
        ("K 2x2", lambda d: d.__setitem__("K", [[1, 0], [0, 1]])),
    ]
    for label, change in camera_values:
        folder_case(
            f"camera.json {label}",
            lambda f, ch=change: edit_json(f / "camera.json", ch),
            "refused",
            names="camera.json",
        )
    folder_case(
        "camera.json cut in half",
        lambda f: halve(f / "camera.json"),
        "refused",
        names="camera.json",
    )
    folder_case(
        "camera.json a list",
        lambda f: (f / "camera.json").write_text("[1, 2]"),
        "refused",
        names="camera.json",
    )

    def frames(change: Callable[[list], None]) -> Callable[[Path], None]:
        return lambda f: edit_json(f / "frames.json", lambda d: change(d["frames"]))

    frame_values = [
        ("a frame without an id", lambda fr: fr[1].pop("id")),
        ("an id ../escaped", lambda fr: fr[1].__setitem__("id", "../escaped")),
        ("an id with a slash", lambda fr: fr[1].__setitem__("id", "a/b")),
        ("an id with a newline", lambda fr: fr[1].__setitem__("id", "a\nb")),
        ("an absolute id", lambda fr: fr[1].__setitem__("id", "/tmp/x")),
        ("a duplicate id", lambda fr: fr[2].__setitem__("id", "000001")),
        ("an id of 300 characters", lambda fr: fr[1].__setitem__("id", "x" * 300)),
    ]
    for label, change in frame_values:
        folder_case(f"frames.json with {label}", frames(change), "refused", names="frames.json")
    folder_case(
        "frames.json cut in half",
        lambda f: halve(f / "frames.json"),
        "refused",
        names="frames.json",
    )
    folder_case(
        "frames.json frames not a list",
        lambda f: (f / "frames.json").write_text('{"frames": 3}'),
        "refused",
        names="frames.json",
    )
    folder_case(
        "frames.json stamp not a number",
        frames(lambda fr: fr[2].__setitem__("stamp_ns", "abc")),
        "named_loss",
        lost=["000002"],
    )
    folder_case(
        "frames.json pose with NaN",
        frames(lambda fr: fr[3].__setitem__("T_world_camera", [[float("nan")] * 4] * 4)),
        "either",
        names="frames.json",
    )
    folder_case(
        "frames.json pose not 4x4",
        frames(lambda fr: fr[3].__setitem__("T_world_camera", [1, 2, 3])),
        "either",
        names="frames.json",
    )

    here = c.folder("empty-folder")
    empty = here / "frames"
    empty.mkdir()
    (empty / "camera.json").write_text((c.base / "folder" / "camera.json").read_text())
    c.add("a capture folder without frames", here, ["segment", empty], "refused", names=str(empty))


# --- dataset layouts -----------------------------------------------------------------------------------


def dataset_faults(c: Corpus) -> None:
    from scipy.io import loadmat, savemat

    def ycb_case(name: str, change: Callable[[Path], None], expect: str, **kw) -> None:
        def second_frame_then(ycb: Path) -> None:  # a second frame, so that one can be lost alone
            for path in sorted(ycb.glob("000001-*")):
                shutil.copy(path, ycb / path.name.replace("000001", "000002"))
            change(ycb)

        c.dataset_case("ycb-video", ["000001", "000002"], name, second_frame_then, expect, **kw)

    def meta(change: Callable[[dict], None]) -> Callable[[Path], None]:
        def apply(ycb: Path) -> None:
            data = {k: v for k, v in loadmat(str(ycb / "000002-meta.mat")).items() if not k.startswith("__")}
            change(data)
            savemat(str(ycb / "000002-meta.mat"), data)

        return apply

    ycb_case(
        "ycb-video depth cut in half",
        lambda y: halve(y / "000002-depth.png"),
        "named_loss",
        lost=["000002"],
    )
    ycb_case(
        "ycb-video factor_depth zero",
        meta(lambda d: d.__setitem__("factor_depth", np.array([[0.0]]))),
        "named_loss",
        lost=["000002"],
    )
    ycb_case(
        "ycb-video factor_depth NaN",
        meta(lambda d: d.__setitem__("factor_depth", np.array([[np.nan]]))),
        "named_loss",
        lost=["000002"],
    )
    ycb_case(
        "ycb-video unknown class id",
        meta(lambda d: d.__setitem__("cls_indexes", np.full_like(d["cls_indexes"], 99))),
        "named_loss",
        lost=["000002"],
    )
    ycb_case(
        "ycb-video class id zero",
        meta(lambda d: d.__setitem__("cls_indexes", np.zeros_like(d["cls_indexes"]))),
        "named_loss",
        lost=["000002"],
    )
    ycb_case(
        "ycb-video meta cut in half",
        lambda y: halve(y / "000002-meta.mat"),
        "named_loss",
        lost=["000002"],
    )
    ycb_case(
        "ycb-video label image missing",
        lambda y: (y / "000002-label.png").unlink(),
        "named_loss",
        lost=["000002"],
    )
    ycb_case("ycb-video without classes.txt", lambda y: (y / "classes.txt").unlink(), "refused")

    arc_case = partial(c.dataset_case, "arc2017-bin", ["input-0", "input-1"])

    arc_case(
        "arc depth of camera 1 cut in half",
        lambda a: halve(a / "input-1.depth.png"),
        "named_loss",
        lost=["input-1"],
    )
    arc_case(
        "arc pose of camera 1 not rigid",
        lambda a: (a / "camera-1.pose.txt").write_text("2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"),
        "named_loss",
        lost=["input-1"],
    )
    arc_case(
        "arc intrinsics of camera 0 2x2",
        lambda a: (a / "camera-0.intrinsics.txt").write_text("1 0\n0 1\n"),
        "named_loss",
        lost=["input-0"],
    )
    arc_case(
        "arc intrinsics of camera 0 NaN",
        lambda a: (a / "camera-0.intrinsics.txt").write_text("nan 0 320\n0 600 240\n0 0 1\n"),
        "named_loss",
        lost=["input-0"],
    )

    dexnet_case = partial(c.dataset_case, "dexnet-clutter", ["0", "1"])

    dexnet_case(
        "dexnet depth cut in half",
        lambda d: halve(d / "depth_1.npy"),
        "named_loss",
        lost=["1"],
    )
    dexnet_case(
        "dexnet depth 1-D",
        lambda d: np.save(d / "depth_1.npy", np.ones(100, np.float32)),
        "named_loss",
        lost=["1"],
    )
    dexnet_case(
        "dexnet depth in millimetres as float",
        lambda d: np.save(d / "depth_1.npy", np.load(d / "depth_1.npy") * 1000),
        "named_loss",
        lost=["1"],
    )
    dexnet_case(
        "dexnet depth as int32 millimetres",
        lambda d: np.save(d / "depth_1.npy", np.round(np.load(d / "depth_1.npy") * 1000).astype(np.int32)),
        "clean",
    )
    dexnet_case(
        "dexnet colour cut in half",
        lambda d: halve(d / "color_0.png"),
        "named_loss",
        lost=["0"],
    )

    graspnet_case = partial(c.dataset_case, "6dof-graspnet", ["cheezit", "mustard"])

    graspnet_case(
        "6-dof graspnet scene cut in half",
        lambda g: halve(g / "mustard.npy"),
        "named_loss",
        lost=["mustard"],
    )

    def pickled(g: Path, value: dict) -> None:
        array = np.empty((), dtype=object)
        array[()] = value
        np.save(g / "mustard.npy", array, allow_pickle=True)

    graspnet_case(
        "6-dof graspnet 1-D depth",
        lambda g: pickled(g, {"depth": np.ones(10, np.float32), "image": np.zeros((4, 4, 3), np.uint8)}),
        "named_loss",
        lost=["mustard"],
    )
    here = c.folder("graspnet-code")
    scenes = c.copy(c.shared / "6dof-graspnet", here)
    marker = here / "ran"
    array = np.empty((), dtype=object)
    array[()] = {"depth": _Payload(str(marker))}
    np.save(scenes / "mustard.npy", array, allow_pickle=True)
    c.add(
        "6-dof graspnet scene whose pickle would run code",
        here,
        ["segment", scenes],
        "named_loss",
        lost=["mustard"],
        captures=["cheezit", "mustard"],
        marker=str(marker),
    )

    here = c.folder("graspnet1b-depth-cut")
    example = c.copy(c.shared / "graspnet-example", here)
    halve(example / "depth.png")
    c.add("graspnet-1billion depth cut in half", here, ["segment", example], "refused", names=str(example))


class _Payload:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


# --- three-view sets -----------------------------------------------------------------------------------


def view_set_faults(c: Corpus) -> None:
    def sets_case(name: str, change: Callable[[Path], None], expect: str, **kw) -> None:
        here = c.folder(name)
        sets = here / "sets"
        sets.mkdir()
        for path in sorted((c.shared / "sorour-3view").glob("mug_*")) + sorted(
            (c.shared / "sorour-3view").glob("banana_*")
        ):
            shutil.copy(path, sets / path.name)
        change(sets)
        c.add(
            name,
            here,
            ["plan", sets, "--planner", "spheres", "--gripper", "panda"],
            expect,
            captures=["banana", "mug"],
            suffix=GRASPS,
            names=str(sets),
            **kw,
        )

    sets_case(
        "view set with a garbage tf file",
        lambda s: (s / "banana_tf.txt").write_text("not numbers\n"),
        "named_loss",
        lost=["banana"],
    )
    sets_case(
        "view set with a view cut in half",
        lambda s: halve(s / "banana_1.pcd"),
        "named_loss",
        lost=["banana"],
    )

    def lying_points(s: Path) -> None:
        text = (s / "banana_2.pcd").read_text().replace("\nPOINTS ", "\nPOINTS 9", 1)
        (s / "banana_2.pcd").write_text(text)

    sets_case("view set whose PCD header lies about its points", lying_points, "named_loss", lost=["banana"])

    def inf_points(s: Path) -> None:
        lines = (s / "mug_1.pcd").read_text().splitlines()
        start = next(i for i, line in enumerate(lines) if line.startswith("DATA")) + 1
        for k in range(10):
            lines[start + 997 * k] = "inf inf inf" if k % 2 else "inf 0.1 -inf"
        (s / "mug_1.pcd").write_text("\n".join(lines) + "\n")

    sets_case("view set with inf points", inf_points, "clean")


# --- options, gripper files, reports, output folders ---------------------------------------------------


def option_faults(c: Corpus) -> None:
    demo = Path(__file__).resolve().parents[2] / "graspctl" / "data" / "demo"
    tabletop = demo / "tabletop"
    params = [
        ("multimodal", "stride_m=0"),
        ("multimodal", "ring_step_m=1e-5"),
        ("multimodal", "free_share=nan"),
        ("multimodal", "modalities=teleport"),
        ("multimodal", "max_grasps_per_object=-1"),
        ("multimodal", "eta_deg=inf"),
        ("multimodal", "bogus_key=1"),
        ("multimodal", "stride_m=abc"),
        ("msc-net", "device=tpu9"),
        ("msc-net", "checkpoint=/nonexistent/net.pt"),
        ("msc", "stride_m=-1"),
        ("msc-net", "batch=2"),
    ]
    for planner, setting in params:
        here = c.folder(f"param-{planner}-{setting.split('=')[0]}")
        gripper = "msc4" if planner.startswith("msc") else "hcg"
        source = demo / "msc-bin" if planner.startswith("msc") else tabletop
        c.add(
            f"plan {planner} --param {setting}",
            here,
            ["plan", source, "--planner", planner, "--gripper", gripper, "--param", setting]
            + ([] if planner == "msc-net" else ["--gt-detections"]),
            "refused",
            names="/nonexistent/net.pt" if "nonexistent" in setting else "--param",
        )
    for setting in ("positions=-5", "grid_steps=0", "power=nan", "sampling=bogus"):
        here = c.folder(f"param-spheres-{setting.split('=')[0]}")
        c.add(
            f"plan spheres --param {setting}",
            here,
            ["plan", demo / "single-3view", "--planner", "spheres", "--gripper", "panda", "--param", setting],
            "refused",
            names="--param",
        )

    hcg = (Path(__file__).resolve().parents[2] / "graspctl" / "data" / "grippers" / "hcg.yaml").read_text()
    gripper_values = [
        ("cup diameters a string", "cup_diameters_m:", 'cup_diameters_m: "abc"'),
        ("a negative cup", "cup_diameters_m:", "cup_diameters_m: [-0.03]"),
        ("a NaN cup", "cup_diameters_m:", "cup_diameters_m: [.nan]"),
        ("a negative opening", "max_opening_m:", "max_opening_m: -0.1"),
        ("a NaN finger width", "finger_width_m:", "finger_width_m: .nan"),
        ("fingertip size a number", "fingertip_size_m:", "fingertip_size_m: -1"),
        ("an unknown kind", "kind:", "kind: teleporter"),
        ("an unknown field", "magnet:", "magnet: true\nwheels: 4"),
        ("a YAML syntax error", "magnet:", "magnet: [true"),
    ]
    for label, key, line in gripper_values:
        here = c.folder(f"gripper-{label.replace(' ', '-')}")
        lines = [line if row.startswith(key) else row for row in hcg.splitlines()]
        path = here / "bad.yaml"
        path.write_text("\n".join(lines) + "\n")
        shutil.copy(Path(__file__).resolve().parents[2] / "graspctl" / "data" / "grippers" / "hcg.urdf", here)
        c.add(
            f"gripper file with {label}",
            here,
            ["plan", tabletop, "--gt-detections", "--gripper", path],
            "refused",
            names=str(path),
        )
    here = c.folder("gripper-not-a-mapping")
    (here / "bad.yaml").write_text("- 1\n- 2\n")
    c.add(
        "gripper file holding a list",
        here,
        ["plan", tabletop, "--gt-detections", "--gripper", here / "bad.yaml"],
        "refused",
        names=str(here / "bad.yaml"),
    )

    for label, option, value in (
        ("--min-height NaN", "--min-height", "nan"),
        ("--min-height -1", "--min-height", "-1"),
    ):
        here = c.folder(f"segment{option}{value}")
        c.add(
            f"segment {label}",
            here,
            ["segment", c.base / "folder", option, value],
            "refused",
            names="segment options",
        )
    here = c.folder("jobs-zero")
    c.add("segment --jobs 0", here, ["segment", c.base / "folder", "--jobs", "0"], "refused", names="--jobs")
    for value in ("abc", "0", "-5"):
        here = c.folder(f"max-pixels-{value}")
        c.add(
            f"GRASPCTL_MAX_PIXELS={value}",
            here,
            ["segment", c.base / "folder"],
            "refused",
            names="GRASPCTL_MAX_PIXELS",
            env={"GRASPCTL_MAX_PIXELS": value},
        )
    here = c.folder("max-pixels-small")
    c.add(
        "every capture over GRASPCTL_MAX_PIXELS",
        here,
        ["segment", c.base / "folder"],
        "refused",
        names=str(c.base / "folder"),
        env={"GRASPCTL_MAX_PIXELS": "1000"},
    )

    # evaluate: options, baselines, results of another dataset
    grasps = c.root / "tabletop-grasps"  # planned here, once: the evaluate faults read it
    plan_source(tabletop, PlanRequest("multimodal", load_gripper("hcg")), grasps)
    for label, option, value in (
        ("--min-iou -1", "--min-iou", "-1"),
        ("--min-iou 2", "--min-iou", "2"),
        ("--max-drop NaN", "--max-drop", "nan"),
        ("--max-slowdown 0", "--max-slowdown", "0"),
    ):
        here = c.folder(f"evaluate{option}{value}")
        c.add(
            f"evaluate {label}",
            here,
            ["evaluate", grasps, "--labels", tabletop, option, value],
            "refused",
            quiet=False,
            names="evaluate options",
        )
    baselines = [
        ("not JSON", "not json"),
        ("another schema", '{"schema": "x"}'),
        ("rows a string", '{"schema": "graspctl.report/1", "rows": "x"}'),
        ("a row a number", '{"schema": "graspctl.report/1", "rows": [3]}'),
        (
            "a success rate string",
            '{"schema": "graspctl.report/1", "rows": [{"kind": "grasps", "success_rate": "x"}]}',
        ),
        ("calibration negative", '{"schema": "graspctl.report/1", "rows": [], "calibration_s": -1}'),
    ]
    for label, text in baselines:
        here = c.folder(f"baseline-{label.replace(' ', '-')}")
        (here / "base.json").write_text(text)
        c.add(
            f"evaluate --baseline with {label}",
            here,
            ["evaluate", grasps, "--labels", tabletop, "--baseline", here / "base.json"],
            "refused",
            quiet=False,
            names=str(here / "base.json"),
        )
    here = c.folder("evaluate-other-labels")
    c.add(
        "evaluate against another dataset's labels",
        here,
        ["evaluate", grasps, "--labels", demo / "double"],
        "refused",
        quiet=False,
        names=str(demo / "double"),
    )
    here = c.folder("evaluate-nan-grasp")
    results = here / "results"
    results.mkdir()
    (results / "000000.grasps.json").write_text(
        '{"schema": "graspctl.grasps/1", "capture": "000000", "grasps": [NaN]}'
    )
    c.add(
        "evaluate a grasp file of the wrong shape",
        here,
        ["evaluate", results, "--labels", tabletop],
        "refused",
        quiet=False,
        names=str(results / "000000.grasps.json"),
    )

    # checkpoints
    import torch

    here = c.folder("checkpoint-code")
    marker = here / "ran"
    torch.save({"schema": "graspctl.msc-net/1", "payload": _Payload(str(marker))}, here / "evil.pt")
    c.add(
        "a checkpoint whose pickle would run code",
        here,
        [
            "plan",
            demo / "msc-bin",
            "--planner",
            "msc-net",
            "--gripper",
            "msc4",
            "--param",
            f"checkpoint={here / 'evil.pt'}",
        ],
        "refused",
        names=str(here / "evil.pt"),
        marker=str(marker),
    )
    here = c.folder("checkpoint-cut")
    shipped = Path(__file__).resolve().parents[2] / "graspctl" / "data" / "msc_net.pt"
    shutil.copy(shipped, here / "cut.pt")
    truncate(here / "cut.pt", shipped.stat().st_size // 2)
    c.add(
        "a checkpoint cut in half",
        here,
        [
            "plan",
            demo / "msc-bin",
            "--planner",
            "msc-net",
            "--gripper",
            "msc4",
            "--param",
            f"checkpoint={here / 'cut.pt'}",
        ],
        "refused",
        names=str(here / "cut.pt"),
    )

    # output folders
    for command, source, extra, names in (
        ("segment", c.base / "folder", [], ".detections.json"),
        ("plan", tabletop, ["--gt-detections"], ".grasps.json"),
        ("synth", None, ["--preset", "tabletop", "--count", "1"], "out/captures/000000."),
    ):
        here = c.folder(f"disk-full-{command}")
        args = [command, *([source] if source else []), *extra]
        c.add(
            f"{command} onto a disk that fills after 100 bytes",
            here,
            args,
            "refused",
            names=names,
            file_size_limit=100,
        )
    here = c.folder("out-is-a-file")
    (here / "taken").write_text("x")
    c.add_raw(
        "-o names a file",
        here,
        ["segment", c.base / "folder", "-o", here / "taken", "-q"],
        "refused",
        names=str(here / "taken"),
    )
    c.add_raw(
        "-o lies under a file",
        here,
        ["segment", c.base / "folder", "-o", here / "taken" / "sub", "-q"],
        "refused",
        names=str(here / "taken"),
    )
    here = c.folder("detections-hostile-mask")
    detections = here / "detections"
    detections.mkdir()
    for capture in CAPTURE_IDS:
        record = {
            "schema": "graspctl.detections/1",
            "capture": capture,
            "detector": "segment",
            "detections": [],
        }
        if capture == "000000":
            record["masks"] = "../../../../../etc/passwd"
        (detections / f"{capture}.detections.json").write_text(json.dumps(record))
    c.add(
        "a detection file whose mask path leaves its folder",
        here,
        ["plan", c.base / "folder", "--detections", detections],
        "named_loss",
        lost=["000000"],
        captures=CAPTURE_IDS,
        suffix=GRASPS,
    )


BUILDERS = (container_faults, folder_faults, dataset_faults, view_set_faults, option_faults)


def build_corpus(root: Path, shared: Path) -> Corpus:
    corpus = Corpus(root, shared)
    for builder in BUILDERS:
        builder(corpus)
    return corpus
