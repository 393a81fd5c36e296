"""Reading and writing MultipleCupSuctionNet checkpoints: weights, network configuration, the
gripper it was trained for, training state for resuming, and the history of losses."""

from __future__ import annotations

import pickle
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from graspctl.errors import InputError
from graspctl.io.atomic import atomic_path
from graspctl.pipeline.msc.net.model import MultipleCupSuctionNet, NetConfig

SCHEMA = "graspctl.msc-net/1"
PACKAGED = Path(__file__).resolve().parents[3] / "data" / "msc_net.pt"


def resolve_device(device: str) -> str:
    """`device` as torch names it: "auto" is the GPU when there is one, else the CPU."""
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return device


# torch's intra-op threads while a network runs on the CPU. graspctl's networks are small and run
# between numpy stages; on the 2-core reference machine (OMP_WAIT_POLICY=PASSIVE, graspctl's default) a
# segmenter pass took 55 ms on torch's default two threads and 35 ms on one, a whole `segment --method
# net` capture 0.249 s against 0.207 s, an msc-net plan 0.109 s against 0.087 s. Captures run in
# parallel as processes (`--jobs`), not as threads inside one network pass.
INFERENCE_THREADS = 1


@contextmanager
def inference_threads(device: str) -> Iterator[None]:
    """While inside, torch uses `INFERENCE_THREADS` threads on the CPU (none changed on a GPU); the
    number it had is restored after."""
    if device != "cpu":
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(INFERENCE_THREADS)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def plain(value: Any) -> Any:
    """`value` with numpy scalars and arrays turned into Python numbers and tensors, so that the file
    loads with `torch.load(weights_only=True)`, which admits only tensors and plain data."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    if isinstance(value, dict):
        return {key: plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(plain(item) for item in value)
    return value


def save_checkpoint(
    path: Path, model: MultipleCupSuctionNet | torch.nn.Module, meta: dict, schema: str = SCHEMA
) -> None:
    """Weights, the network's `config` and `meta`, written atomically as plain data."""
    config = cast(NetConfig, model.config)
    content = {"schema": schema, "config": config.to_dict(), "state": model.state_dict()} | meta
    with atomic_path(path) as temporary:
        torch.save(plain(content), temporary)


def read_checkpoint(
    path: Path | None, schema: str | tuple[str, ...] = SCHEMA, packaged: Path = PACKAGED, trainer: str = "msc"
) -> dict:
    """The checkpoint's entries (loaded weights-only), `packaged` when `path` is None; an input error
    names the file when it is missing, holds more than tensors and plain data, or is not a `schema`
    checkpoint (or of one of several schemas; `trainer` names the `graspctl train` model that makes
    one)."""
    schemas = (schema,) if isinstance(schema, str) else schema
    path = Path(path) if path is not None else packaged
    if not path.is_file():
        hint = f" (train one with graspctl train {trainer})" if path == packaged else ""
        raise InputError(path, f"checkpoint not found{hint}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        found = re.search(r"GLOBAL (\S+)", str(err))
        what = f" ({found.group(1)})" if found else ""
        problem = f"refused: the checkpoint holds more than tensors and plain data{what}"
        raise InputError(path, problem) from None
    except Exception as err:  # torch raises many kinds for a file that is not a checkpoint
        raise InputError(path, f"not a readable checkpoint ({type(err).__name__})") from None
    if not isinstance(data, dict) or data.get("schema") not in schemas:
        raise InputError(path, f"not a {' or '.join(schemas)} checkpoint")
    return data


def load_network(path: Path | None, device: str = "cpu") -> tuple[MultipleCupSuctionNet, dict]:
    """The network in evaluation mode, and the checkpoint's other entries."""
    data = read_checkpoint(path)
    model = MultipleCupSuctionNet(NetConfig.from_dict(data["config"]))
    model.load_state_dict(data["state"])
    return model.to(device).eval(), data
