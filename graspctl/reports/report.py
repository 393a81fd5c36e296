"""The evaluation report: `report.json` (`graspctl.report/1`), CSV tables, `report.md`, `report.html`
and its plots (`plots/*.png`).

One row per planner x gripper x scenario with `n`, `success_rate`, `time_median_s`, `time_p95_s` and the
metric columns of that kind of result; detail tables (one line per object, per grasp...) go to CSV.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from graspctl.io.atomic import atomic_path, output_folder, write_text_atomic

SCHEMA = "graspctl.report/1"


@dataclass
class Report:
    rows: list[dict]
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    inputs: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    figures: dict[str, bytes] = field(default_factory=dict)  # PNG plots and overlays, by name
    calibration_s: float | None = None  # the fixed workload's time on the machine that made the report

    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA,
            "inputs": self.inputs,
            "calibration_s": self.calibration_s,
            "rows": [_clean(r) for r in self.rows],
            "notes": self.notes,
        }


def _clean(row: dict) -> dict:
    """JSON has no NaN: missing measurements are null."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()}


def write_report(folder: str | Path, report: Report) -> Path:
    folder = Path(folder)
    output_folder(folder)
    write_text_atomic(folder / "report.json", json.dumps(report.to_dict(), indent=1) + "\n")
    _write_csv(folder / "rows.csv", pd.DataFrame(report.rows))
    for name, table in report.tables.items():
        _write_csv(folder / f"{name}.csv", table)
    write_text_atomic(folder / "report.md", to_markdown(report))
    plots = folder / "plots"
    for stale in plots.glob("*.png") if plots.is_dir() else []:  # an earlier report's, not this one's
        if stale.stem not in report.figures:
            stale.unlink()
    if report.figures:
        plots.mkdir(exist_ok=True)
        for name, png in report.figures.items():
            with atomic_path(plots / f"{name}.png") as tmp:
                tmp.write_bytes(png)
    from graspctl.reports.html import to_html

    write_text_atomic(folder / "report.html", to_html(report))
    return folder


def _write_csv(path: Path, table: pd.DataFrame) -> None:
    with atomic_path(path) as tmp:
        table.to_csv(tmp, index=False)


def to_markdown(report: Report) -> str:
    lines = ["# graspctl evaluation", ""]
    for key, value in report.inputs.items():
        lines.append(f"- {key}: `{value}`")
    lines.append("")
    kinds = dict.fromkeys(r["kind"] for r in report.rows)
    for kind in kinds:
        rows = [r for r in report.rows if r["kind"] == kind]
        columns = list(dict.fromkeys(k for r in rows for k in r if k != "kind"))
        lines += [f"## {kind}", "", markdown_table(rows, columns), ""]
    lines += [f"- {note}" for note in report.notes]
    return "\n".join(lines).rstrip() + "\n"


def markdown_table(rows: list[dict], columns: list[str]) -> str:
    def cell(value: object) -> str:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return "-"
        if isinstance(value, float):
            return f"{value:.4g}"
        return str(value)

    head = "| " + " | ".join(columns) + " |"
    rule = "| " + " | ".join("---" for _ in columns) + " |"
    body = ["| " + " | ".join(cell(r.get(c)) for c in columns) + " |" for r in rows]
    return "\n".join([head, rule, *body])
