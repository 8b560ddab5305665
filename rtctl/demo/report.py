"""One self-contained HTML report of a ``rtctl demo`` run, to open in any browser, offline.

Built from what the demo already writes: its results dictionary (``results.json``: the table of
the thesis's tables 4.7/4.8, the loop figures per thickness, the feed scale and wall time) and
the PNG figures it lists under ``plots``.  The report is generic over both: the table's columns
are whatever strategies the rows carry, the loop table's columns whatever keys the loop entries
carry, and every listed figure is embedded.  Images go in as base64 ``data:`` URLs and a
Content-Security-Policy forbids every other source, so the file loads with no network and can be
mailed or archived as it is.
"""

from __future__ import annotations

import base64
import datetime as dt
import html
import platform
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from rtctl import __version__

REPORT_NAME = "report.html"
# Nothing but inline styles and data: images; no script, no fetch, no font, no frame.
CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"

STYLE = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 0; background: #eef1f4; color: #1b1f24; }
main { max-width: 1320px; margin: 0 auto; padding: 16px 24px 40px; }
h1 { font-size: 22px; margin: 8px 0 4px; } h2 { font-size: 17px; margin: 28px 0 8px; }
p.note { color: #4a5560; margin: 4px 0 10px; }
table { border-collapse: collapse; background: #f7f9fb; margin: 6px 0; }
th, td { border: 1px solid #c5ccd3; padding: 3px 9px; text-align: right; white-space: nowrap; }
th { background: #dde3e9; } td.text, th.text { text-align: left; white-space: normal; }
td.bad { color: #a4161a; font-weight: 600; }
figure { margin: 14px 0; } figcaption { color: #4a5560; font-size: 13px; }
figure img { display: block; max-width: 100%; height: auto; border: 3px solid rgb(0, 90, 160); }
"""


def _e(v: object) -> str:
    return html.escape(str(v))


def _num(v: object, spec: str, unit: str = "") -> str:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return "-" if v is None else _e(v)
    if isinstance(v, int) and spec.endswith("g"):
        return f"{v:d}{unit}"  # counts in full: 28998 cycles, not 2.9e+04
    return format(v, spec) + unit


def strategy_columns(rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """Strategies in first-seen order: every key of a row whose value is a per-cut mapping."""
    cols: list[str] = []
    for r in rows:
        cols += [k for k, v in r.items() if isinstance(v, Mapping) and k not in cols]
    return cols


def part_error_table(table: Mapping[str, Any]) -> str:
    """Part error (mm) and improvement (%) per strategy and thickness, as tables 4.7/4.8."""
    rows = list(table.get("rows", []))
    cols = strategy_columns(rows)
    head = "".join(f"<th>{_e(c)}</th>" for c in cols)
    body = []
    for r in rows:
        cells = []
        for c in cols:
            cut = r.get(c) or {}
            if cut.get("programmed_doc_mm") is None and "programmed_doc_mm" in cut:
                cells.append(f'<td class="text" title="{_e(cut.get("note", ""))}">not compensable</td>')
                continue
            err, imp = cut.get("error_mm"), cut.get("improvement_pct")
            text = _num(err, "+.3f")
            if imp is not None:
                text += f" &nbsp; {_num(imp, '.1f', ' %')}"
            worse = isinstance(imp, int | float) and imp < 0
            cells.append(f"<td{' class=bad' if worse else ''}>{text}</td>")
        body.append(f"<tr><th>{_num(r.get('thickness_mm'), 'g')}</th>{''.join(cells)}</tr>")
    depth = []
    for r in rows:
        parts = []
        for c in cols:
            cut = r.get(c) or {}
            d = cut.get("programmed_doc_mm")
            tilt = cut.get("tilt_deg")
            parts.append(f"<td>{_num(d, '.3f')}{f' [{tilt:.3f}°]' if tilt else ''}</td>")
        depth.append(f"<tr><th>{_num(r.get('thickness_mm'), 'g')}</th>{''.join(parts)}</tr>")
    return (
        f'<p class="note">Part error (mm): {_e(table.get("error_sign", ""))}; improvement over the '
        f"non-compensated cut: {_e(table.get('improvement', ''))}.</p>"
        f'<table id="part-error"><tr><th>t (mm)</th>{head}</tr>{"".join(body)}</table>'
        '<p class="note">Programmed radial depth (mm) [tilt]:</p>'
        f'<table id="programmed-depth"><tr><th>t (mm)</th>{head}</tr>{"".join(depth)}</table>'
    )


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out |= _flatten(v, f"{prefix}{k} ")
        else:
            out[prefix + k] = v
    return out


def loop_table(loop: Iterable[Mapping[str, Any]]) -> str:
    """One column per thickness, one row per (flattened) key the loop entries carry."""
    flat = [_flatten(x) for x in loop]
    keys: list[str] = []
    for f in flat:
        keys += [k for k in f if k not in keys and k != "thickness_mm"]
    head = "".join(f"<th>{_num(f.get('thickness_mm'), 'g')} mm</th>" for f in flat)
    body = []
    for k in keys:
        cells = []
        for f in flat:
            v = f.get(k)
            bad = (k == "late_replies" and isinstance(v, int) and v > 0) or (k == "rsi_stopped" and v is True)
            cells.append(f"<td{' class=bad' if bad else ''}>{_num(v, '.4g')}</td>")
        body.append(f'<tr><th class="text">{_e(k.replace("_", " "))}</th>{"".join(cells)}</tr>')
    return f'<table id="loop"><tr><th class="text">plate</th>{head}</tr>{"".join(body)}</table>'


def figure_html(file: Path, index: int) -> str:
    data = base64.b64encode(file.read_bytes()).decode("ascii")
    return (
        f'<figure id="figure-{index}"><img alt="{_e(file.name)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{_e(file.name)}</figcaption></figure>"
    )


def render(summary: Mapping[str, Any], run: Mapping[str, Any]) -> str:
    """The HTML text: the summary as the demo writes it, ``run`` = what was run (key → value)."""
    figures = [Path(p) for p in summary.get("plots", []) if str(p).endswith(".png") and Path(p).is_file()]
    k = summary.get("feed_scale", 1.0)
    quick = "" if k == 1.0 else f" (feed x{k:g}: a quick run, the tool moved faster than programmed)"
    info = "".join(
        f'<tr><th class="text">{_e(n)}</th><td class="text">{_e(v)}</td></tr>' for n, v in run.items()
    )
    return (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">'
        f"<title>rtctl demo report</title><style>{STYLE}</style></head><body><main>"
        f"<h1>rtctl demo: the thesis's experiment on the virtual cell</h1>"
        f'<p class="note">Wall time {_num(summary.get("wall_s"), ".0f", " s")}{_e(quick)}.</p>'
        "<h2>Part error and improvement (thesis tables 4.7/4.8)</h2>"
        f"{part_error_table(summary.get('table', {}))}"
        "<h2>The loop: cycles, late replies, reply latency (µs), tracking error (mm)</h2>"
        f"{loop_table(summary.get('loop', []))}"
        "<h2>Figures: surface error from the scans, tracking over the cut</h2>"
        + "".join(figure_html(f, i) for i, f in enumerate(figures))
        + f'<h2>What was run</h2><table id="run">{info}</table>'
        "</main></body></html>\n"
    )


def write_report(summary: Mapping[str, Any], out_dir: Path, command: str = "") -> Path:
    """Write ``out_dir/report.html`` for a demo's summary; returns its absolute path."""
    run: dict[str, Any] = {
        "command": command or "-",
        "finished (UTC)": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M:%S"),
        "rtctl": __version__,
        "python": platform.python_version(),
        "host": platform.node(),
        "feed scale": summary.get("feed_scale"),
        "thicknesses (mm)": ", ".join(
            f"{r.get('thickness_mm'):g}" for r in summary.get("table", {}).get("rows", [])
        ),
        "wall time (s)": summary.get("wall_s"),
    }
    for lp in summary.get("loop", []):
        run[f"{lp.get('thickness_mm'):g} mm plate (s)"] = lp.get("wall_s")
    file = out_dir.resolve() / REPORT_NAME
    tmp = file.with_name(file.name + ".tmp")
    tmp.write_text(render(summary, run), encoding="utf-8")
    tmp.replace(file)  # a browser refreshing the old report never sees half a file
    return file
