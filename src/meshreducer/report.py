"""The HTML report of a batch: one self-contained page (styles inline, pictures as base64 PNG).

Per model, the strip of LOD0..n drawn in one pose (made by the batch's workers with the headless
renderer) and the table of its levels. Of a LOD set: triangles, vertices, the worst posed Hausdorff
and the RMS distance to LOD0 (relative to its diagonal, and in model units), and the switch
thresholds: Source's ``$lod`` value and the screen-height share (as ``meshreducer lod`` prints them),
with the QC fragment's file. Of plain reductions: the target asked for, triangles, vertices and the
method's error estimate (and the measured Hausdorff and RMS distances with ``--measure``). Above them,
the models that failed and why. Each model's section carries
``data-model`` (its path below the sources' folder) so that a browser test can find every one.
"""

from __future__ import annotations

import base64
import html
import time
from pathlib import Path
from typing import TYPE_CHECKING

from ._atomic import atomic_write
from .simplify.api import seams_said

if TYPE_CHECKING:
    from .batch import BatchResult, Outcome, Plan

_STYLE = """
body { font: 14px/1.4 system-ui, sans-serif; margin: 24px; color: #1d1f24; background: #fafafa; }
h1 { font-size: 22px; margin: 0 0 4px; }
.summary { color: #50545c; margin-bottom: 20px; }
.failures { background: #fdecec; border: 1px solid #e5a5a5; padding: 8px 16px; margin-bottom: 24px; }
.failures li { font-family: ui-monospace, monospace; font-size: 13px; white-space: pre-wrap; }
section.model { background: #fff; border: 1px solid #dcdfe4; border-radius: 6px; padding: 12px 16px;
  margin-bottom: 16px; }
section.model h2 { font-size: 16px; margin: 0 0 8px; font-family: ui-monospace, monospace; }
.status { font-size: 12px; padding: 1px 6px; border-radius: 3px; margin-left: 8px; font-family: sans-serif; }
.made { background: #dff3e4; } .skipped { background: #e8eaee; } .failed { background: #f8d4d4; }
img.strip { display: block; max-width: 100%; margin-bottom: 8px; border: 1px solid #dcdfe4; }
.nopicture { color: #80848c; font-style: italic; margin-bottom: 8px; }
table { border-collapse: collapse; font-size: 13px; }
th, td { padding: 3px 10px; text-align: right; border-bottom: 1px solid #eceef1; }
th:first-child, td:first-child, th:last-child, td.files { text-align: left; }
td.files, span.files { font-family: ui-monospace, monospace; font-size: 12px; }
.error { color: #a11; font-family: ui-monospace, monospace; white-space: pre-wrap; }
"""


def _percent(x: float | None) -> str:
    return "" if x is None else f"{100 * x:.3g}%"


def _target(target: dict) -> str:
    if "ratio" in target:
        return f"{100 * target['ratio']:.3g}% of the triangles"
    if "triangles" in target:
        return f"{target['triangles']:,} triangles"
    return ", ".join(f"{k} {v}" for k, v in target.items())


def _picture(out: Path, record: dict | None) -> str:
    from .batch import thumbnail_path

    if not record or not record.get("key"):
        return '<div class="nopicture">no picture</div>'
    path = out / thumbnail_path(record)
    try:
        data = path.read_bytes()
    except OSError:
        return '<div class="nopicture">no picture (no OpenGL where it was made?)</div>'
    encoded = base64.b64encode(data).decode("ascii")
    return f'<img class="strip" alt="LOD0 to LOD{len(record.get("levels", []))}" src="data:image/png;base64,{encoded}">'


def _cells(cells: list[str]) -> str:
    return "".join(f"<td>{html.escape(c)}</td>" for c in cells)


def _distance(relative: float | None, units: float | None) -> str:
    if relative is None:
        return ""
    return _percent(relative) + ("" if units is None else f" ({units:.4g})")


def _set_table(record: dict) -> str:
    """A LOD set's table: its levels' figures and switch thresholds (`lod.Lod.facts`)."""
    levels = record.get("levels", [])
    files = _level_files(record)
    measured = html.escape(record.get("measured") or "posed")
    head = [
        "LOD",
        "triangles",
        "kept",
        "vertices",
        f"Hausdorff ({measured})",
        "RMS",
        "$lod",
        "screen",
        "files",
    ]
    rows = ["<tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    base = record.get("triangles") or 0
    first = ["LOD0", f"{base:,}", "100%", f"{record.get('vertices', 0):,}", "-", "-", "-", "-"]
    names = ", ".join(html.escape(p) for p in files.get(0, [])) or "the input"
    rows.append(f'<tr>{_cells(first)}<td class="files">{names}</td></tr>')
    for lv in levels:
        cells = [
            f"LOD{lv['level']}",
            f"{lv['triangles']:,}",
            _percent(lv["triangles"] / base if base else None),
            f"{lv['vertices']:,}",
            _distance(lv.get("hausdorff_rel"), lv.get("hausdorff")),
            _distance(lv.get("rms_rel"), lv.get("rms")),
            "" if lv.get("source_threshold") is None else f"{lv['source_threshold']:.4g}",
            _percent(lv.get("screen_fraction")),
        ]
        names = ", ".join(html.escape(p) for p in files.get(lv["level"], []))
        rows.append(f'<tr class="level">{_cells(cells)}<td class="files">{names}</td></tr>')
    table = "<table>" + "".join(rows) + "</table>"
    if not levels:
        table += "<div>no LOD: the first level would not be 1.5x smaller (or passed the max error)</div>"
    return table + _notes(record)


def _level_files(record: dict) -> dict[int, list[str]]:
    files: dict[int, list[str]] = {}
    for o in record.get("outputs", []):
        if o.get("level") is not None:
            files.setdefault(o["level"], []).append(o["path"])
    return files


def _notes(record: dict) -> str:
    """Below a model's table: the files beside its levels (the QC fragment, the animations a glTF held,
    as SMDs), and a line for each level whose uv seams had to move, in `reduce`'s and `lod`'s words."""
    notes = [
        f'{"QC fragment" if o.get("format") == "qc" else "animation"}: <span class="files">{html.escape(o["path"])}</span>'
        for o in record.get("outputs", [])
        if o.get("level") is None
    ]
    notes += [
        f"LOD{lv['level']}: {html.escape(said)}"
        for lv in record.get("levels", [])
        if (said := seams_said(lv))
    ]
    return "".join(f"<div>{n}</div>" for n in notes)


def _table(record: dict) -> str:
    if "lod" in record.get("settings", {}):
        return _set_table(record)
    levels = record.get("levels", [])
    measured = any("hausdorff" in lv for lv in levels)
    files = _level_files(record)
    head = ["LOD", "target", "triangles", "kept", "vertices", "error (estimate)"]
    if measured:
        head += ["Hausdorff", "RMS"]
    head.append("files")
    rows = ["<tr>" + "".join(f"<th>{h}</th>" for h in head) + "</tr>"]
    base = record.get("triangles") or 0
    first = ["LOD0", "input", f"{base:,}", "100%", f"{record.get('vertices', 0):,}", ""]
    if measured:
        first += ["", ""]
    first.append("")
    rows.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in first) + "</tr>")
    for lv in levels:
        cells = [
            f"LOD{lv['level']}",
            _target(lv.get("target", {})),
            f"{lv['triangles']:,}",
            _percent(lv["triangles"] / base if base else None),
            f"{lv['vertices']:,}",
            _percent(lv.get("error")),
        ]
        if measured:
            cells += [_percent(lv.get("hausdorff")), _percent(lv.get("rms"))]
        row = "".join(f"<td>{html.escape(c)}</td>" for c in cells)
        names = ", ".join(html.escape(p) for p in files.get(lv["level"], []))
        rows.append(f'<tr>{row}<td class="files">{names}</td></tr>')
    return "<table>" + "".join(rows) + "</table>" + _notes(record)


def _section(out: Path, outcome: Outcome, index: int) -> str:
    model_id = html.escape(outcome.model.id)
    status = {"made": "made", "skipped": "unchanged", "failed": "failed"}[outcome.status]
    parts = [
        f'<section class="model" data-model="{model_id}" id="model-{index}">',
        f'<h2>{model_id}<span class="status {outcome.status}">{status}</span></h2>',
    ]
    record = outcome.record or {}
    if outcome.status == "failed":
        parts.append(f'<div class="error">{html.escape(str(record.get("error", outcome.reason)))}</div>')
    else:
        parts.append(_picture(out, record))
        parts.append(_table(record))
        animations = record.get("animations") or []
        if animations:
            parts.append(f"<div>animations: {html.escape(', '.join(animations))}</div>")
    parts.append("</section>")
    return "\n".join(parts)


def render_report(plan: Plan, result: BatchResult) -> str:
    """The page, as text."""
    outcomes = result.outcomes
    made, skipped, failed = (sum(o.status == s for o in outcomes) for s in ("made", "skipped", "failed"))
    levels = plan.settings.describe_levels()
    formats = ", ".join(plan.settings.formats) or "each model's own"
    summary = (
        f"{len(outcomes)} models from {html.escape(str(plan.root))}: {made} made, {skipped} unchanged, "
        f"{failed} failed; levels {html.escape(levels)} ({html.escape(plan.settings.method)}); formats "
        f"{html.escape(formats)}; output {html.escape(str(plan.out))}; {result.seconds:.1f} s; "
        f"{time.strftime('%Y-%m-%d %H:%M')}"
    )
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        "<title>MeshReducer batch report</title>",
        f"<style>{_STYLE}</style></head><body>",
        "<h1>MeshReducer batch report</h1>",
        f'<div class="summary">{summary}</div>',
    ]
    failures = [(i, o) for i, o in enumerate(outcomes) if o.status == "failed"]
    if failures:
        items = "".join(
            f'<li><a href="#model-{i}">{html.escape(o.model.id)}</a>: '
            f"{html.escape(str((o.record or {}).get('error', o.reason)))}</li>"
            for i, o in failures
        )
        parts.append(f'<div class="failures"><h2>Failures ({len(failures)})</h2><ul>{items}</ul></div>')
    parts += [_section(plan.out, o, i) for i, o in enumerate(outcomes)]
    parts.append("</body></html>\n")
    return "\n".join(parts)


def write_report(path: str | Path, plan: Plan, result: BatchResult) -> Path:
    """Write the report (atomically); its path."""

    path = Path(path)
    with atomic_write(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(render_report(plan, result))
    return path
