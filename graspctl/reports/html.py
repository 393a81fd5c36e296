"""`report.html`: one self-contained page (plots embedded as PNG) with the rows, the plots, the grasp
overlays and the notes, for a person to open in a browser."""

from __future__ import annotations

import base64
import html
import math

from graspctl.reports.report import Report

STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em; color: #222; max-width: 1200px; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f0f3f8; } td:first-child, th:first-child { text-align: left; }
figure { display: inline-block; margin: 0.5em 1em 1em 0; vertical-align: top; }
figcaption { font-size: 0.85em; color: #555; }
img { max-width: 100%; border: 1px solid #ddd; }
"""


def _cell(value: object) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return html.escape(str(value))


def _table(rows: list[dict]) -> str:
    """Metrics down, rows across (reports have few rows and many metrics)."""
    keys = list(dict.fromkeys(k for r in rows for k in r if k not in ("kind",)))
    head = "".join(f"<th>{html.escape(row_title(r))}</th>" for r in rows)
    body = "".join(
        f"<tr><td>{html.escape(k)}</td>" + "".join(f"<td>{_cell(r.get(k))}</td>" for r in rows) + "</tr>"
        for k in keys
    )
    return f"<table><tr><th>metric</th>{head}</tr>{body}</table>"


def row_title(row: dict) -> str:
    """planner / gripper / scenario [/ detections]: how a report row is named in tables."""
    keys = ("planner", "gripper", "scenario", "detections")
    return " / ".join(str(row.get(k) or "-") for k in keys if k != "detections" or row.get(k))


def _figure(name: str, png: bytes) -> str:
    data = base64.b64encode(png).decode("ascii")
    caption = html.escape(name.replace("_", " "))
    return (
        f'<figure data-file="plots/{html.escape(name)}.png"><img alt="{caption}" '
        f'src="data:image/png;base64,{data}"><figcaption>{caption}</figcaption></figure>'
    )


def to_html(report: Report) -> str:
    head = f"<meta charset='utf-8'><title>graspctl evaluation</title><style>{STYLE}</style>"
    parts = [f"<!DOCTYPE html><html><head>{head}</head><body>"]
    parts.append("<h1>graspctl evaluation</h1><ul>")
    parts += [
        f"<li>{html.escape(k)}: <code>{html.escape(str(v))}</code></li>" for k, v in report.inputs.items()
    ]
    parts.append("</ul>")
    for kind in dict.fromkeys(r["kind"] for r in report.rows):
        parts.append(f"<h2>{html.escape(kind)}</h2>")
        parts.append(_table([r for r in report.rows if r["kind"] == kind]))
    summary = {k: v for k, v in report.figures.items() if not k.startswith("overlay_")}
    if summary:
        parts.append("<h2>plots</h2>")
        parts += [_figure(name, png) for name, png in summary.items()]
    overlays = {k: v for k, v in report.figures.items() if k.startswith("overlay_")}
    if overlays:
        parts.append("<h2>best and worst captures</h2>")
        parts += [_figure(name, png) for name, png in overlays.items()]
    if report.notes:
        parts.append(
            "<h2>notes</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in report.notes) + "</ul>"
        )
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
