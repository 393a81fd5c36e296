"""The report's summary plots (matplotlib, PNG bytes): success rates, planning-time distributions and
modality counts, one bar or box per planner x gripper x scenario row."""

from __future__ import annotations

import io

import numpy as np
from matplotlib.figure import Figure

from graspctl.core.grasp import MODALITIES
from graspctl.reports.report import Report

PLANNED_MODALITIES = [m for m in MODALITIES if m not in ("multi_cup", "hand")]


def _label(row: dict) -> str:
    parts = [row["planner"], row.get("gripper") or "-", row["scenario"]]
    if row.get("detections"):
        parts.append(str(row["detections"]))
    return " / ".join(parts)


def _png(figure: Figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(figure)
    return buffer.getvalue()


def summary_figures(report: Report) -> dict[str, bytes]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = {}
    rows = [r for r in report.rows if r.get("success_rate") is not None]
    if rows:
        figure, axes = plt.subplots(figsize=(8, 0.45 * len(rows) + 1.2))
        labels = [f"{r['kind']}: {_label(r)}" for r in rows]
        values = [r["success_rate"] for r in rows]
        axes.barh(labels, values, color="#3b7dd8")
        for y, value in enumerate(values):
            axes.text(
                min(value, 0.98), y, f" {value:.1%}", va="center", ha="right" if value > 0.9 else "left"
            )
        axes.set_xlim(0, 1)
        axes.set_xlabel("success rate")
        axes.invert_yaxis()
        figures["success_rate"] = _png(figure)
    captures = report.tables.get("grasp_captures")
    if captures is not None and len(captures) and captures["time_s"].notna().any():
        groups = list(captures.groupby(["planner", "gripper", "detections"], sort=True))
        figure, axes = plt.subplots(figsize=(8, 0.45 * len(groups) + 1.2))
        data = [group["time_s"].dropna().to_numpy() for _, group in groups]
        axes.boxplot(
            data, orientation="horizontal", tick_labels=[" / ".join(map(str, key)) for key, _ in groups]
        )
        axes.set_xlabel("planning time per capture (s)")
        axes.invert_yaxis()
        figures["planning_time"] = _png(figure)
    grasp_rows = [r for r in report.rows if r["kind"] == "grasps"]
    if grasp_rows:
        figure, axes = plt.subplots(figsize=(8, 0.45 * len(grasp_rows) + 1.6))
        left = np.zeros(len(grasp_rows))
        names = [_label(r) for r in grasp_rows]
        tab10 = plt.get_cmap("tab10")
        palette = [tab10(i) for i in range(tab10.N)]
        for modality, color in zip(PLANNED_MODALITIES, palette, strict=False):
            counts = np.array([r.get(f"n_{modality}", 0) for r in grasp_rows], dtype=float)
            axes.barh(names, counts, left=left, label=modality.replace("_", " "), color=color)
            left += counts
        axes.set_xlabel("captures whose chosen grasp uses the modality")
        axes.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
        axes.invert_yaxis()
        figures["modalities"] = _png(figure)
    physical = [r for r in grasp_rows if r.get("physics_n")]
    if physical:
        figures["physics"] = _physics_figure(physical)
    return figures


def _physics_figure(rows: list[dict]) -> bytes:
    """Geometric beside physical success, one pair of bars per row evaluated with --physics."""
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(8, 0.6 * len(rows) + 1.4))
    y = np.arange(len(rows))
    axes.barh(y - 0.2, [r["success_rate"] for r in rows], height=0.4, color="#3b7dd8", label="geometric")
    physics = [r["physics_success_rate"] for r in rows]
    axes.barh(y + 0.2, physics, height=0.4, color="#d8763b", label="physics (MuJoCo)")
    axes.set_yticks(y, [_label(r) for r in rows])
    axes.set_xlim(0, 1)
    axes.set_xlabel("success rate")
    axes.legend(loc="lower right", fontsize="small")
    axes.invert_yaxis()
    return _png(figure)
