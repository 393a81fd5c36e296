"""The package's layers point one way: cli -> reports -> pipeline -> grippers / synth -> io -> core. Every
import of a graspctl module, at the top of a file or inside a function, is checked against that order."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "graspctl"
# the rank of each top-level part; a module may import its own part or any part of lower rank
RANK = {"core": 0, "errors": 0, "io": 1, "grippers": 2, "synth": 2, "pipeline": 3, "reports": 4, "cli": 5}
TOP = {"__init__": 0, "__main__": 6}
PEERS = {"grippers", "synth"}


def _imports(path: Path) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("graspctl."):
            found.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith("graspctl.")]
    return found


def upward_imports() -> list[str]:
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        part = parts[0]
        rank = RANK.get(part, TOP.get(part, 0))
        for line, module in _imports(path):
            target = module.split(".")[1]
            target_rank = RANK.get(target, 0)
            sideways = target != part and {target, part} == PEERS  # grippers and synth stay apart
            if target_rank > rank or sideways:
                wrong.append(f"{path.relative_to(PACKAGE.parent)}:{line} ({part}) imports {module}")
    return wrong


def test_no_import_points_up_or_sideways():
    assert upward_imports() == []


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    """The walker itself: a module of `io` importing `pipeline` is reported."""
    fake = tmp_path / "graspctl"
    (fake / "io").mkdir(parents=True)
    (fake / "io" / "bad.py").write_text("def f():\n    from graspctl.pipeline.batch import run_per_capture\n")
    (fake / "core").mkdir()
    (fake / "core" / "fine.py").write_text("import numpy\nfrom graspctl.errors import InputError\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", fake)
    assert upward_imports() == ["graspctl/io/bad.py:2 (io) imports graspctl.pipeline.batch"]
