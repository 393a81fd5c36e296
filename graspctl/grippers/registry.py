"""Grippers by name (the built-ins in graspctl/data/grippers) or by the path of a user's YAML file."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import yaml

from graspctl.errors import InputError
from graspctl.grippers.spec import GripperSpec

BUILTIN_DIR = Path(__file__).resolve().parents[1] / "data" / "grippers"
ROBOT_DATA_PREFIX = "example-robot-data:"


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.yaml"))


def load_gripper(name_or_path: str | Path) -> GripperSpec:
    """A built-in by name, or a YAML file; errors name the file and the field."""
    path = Path(name_or_path)
    if not path.suffix and (BUILTIN_DIR / f"{name_or_path}.yaml").exists():
        path = BUILTIN_DIR / f"{name_or_path}.yaml"
    if not path.exists():
        known = ", ".join(builtin_names())
        raise InputError(path, f"no such gripper file, and not a built-in gripper ({known})")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise InputError(path, f"not a readable YAML file ({str(err).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise InputError(path, "a gripper file must hold a mapping of fields")
    try:
        spec = GripperSpec.from_dict(data)
    except (TypeError, ValueError, KeyError, IndexError) as err:
        raise InputError(path, str(err).splitlines()[0] if str(err) else type(err).__name__) from None
    spec.source = str(path)
    if spec.urdf is not None:
        spec.urdf = str(resolve_urdf(spec.urdf, path.parent))
    return spec


def resolve_urdf(reference: str, base: Path) -> Path:
    """`example-robot-data:<path under robots/>`, an absolute path, or a path relative to the YAML."""
    if reference.startswith(ROBOT_DATA_PREFIX):
        path = robot_data_root() / "robots" / reference[len(ROBOT_DATA_PREFIX) :]
    else:
        path = Path(reference) if Path(reference).is_absolute() else base / reference
    if not path.exists():
        raise InputError(path, "URDF not found")
    return path


def robot_data_root() -> Path:
    """The installed example-robot-data share folder (package:// URIs resolve against its parent)."""
    try:
        dist = distribution("example-robot-data")
    except PackageNotFoundError:
        raise InputError(
            Path("example-robot-data"), "the example-robot-data package is not installed"
        ) from None
    marker = next(
        (f for f in dist.files or [] if str(f).endswith("robots/panda_description/urdf/panda.urdf")), None
    )
    if marker is None:
        raise InputError(Path("example-robot-data"), "the package holds no robots folder")
    return Path(str(dist.locate_file(marker))).parents[3]
