"""``robustness.html``: the distributions of ``rtctl bench robustness`` as one offline page.

Figures (PNG, embedded): per thickness, every plan's improvement over the cells (a box and the
cells as dots, the thesis's table 4.8 range marked); measured against stated error with the
90 % intervals (the cuts the predictive plans did not plan, where "predicted" is a prediction).
Tables: the summary, and each cell's drawn truth.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rtctl.bench.robustness_cell import PLANS, TARGET_PLANS
from rtctl.demo.report import CSP, STYLE, figure_html

THESIS_TABLE_4_8_DATA_DRIVEN_PCT = (73.25, 94.29)  # thesis table 4.8, data-driven, 6-3 mm
VIEW_MM = 0.4  # the interval figure's window: the uncompensated errors and what the plans leave


def _improvement_figure(doc: dict[str, Any], t: str, file: Path) -> Path:
    plans = [p for p in PLANS if t in doc["summary"].get(p, {})]
    fig, ax = plt.subplots(figsize=(9, 3.8))
    data: list[np.ndarray] = []
    for p in plans:
        v: list[float] = [
            r["improvement_pct"]
            for c in doc["cells"]
            for r in c["thicknesses"].get(t, {}).get("plans", [])
            if r["plan"] == p and r["improvement_pct"] is not None
        ]
        data.append(np.clip(np.array(v, float), -100, 100) if v else np.array([np.nan]))
    ax.boxplot(data, widths=0.5, showfliers=False)
    rng = np.random.default_rng(0)
    for i, d in enumerate(data, start=1):
        ax.plot(i + rng.uniform(-0.15, 0.15, len(d)), d, "o", ms=3, alpha=0.6)
    ax.axhspan(
        *THESIS_TABLE_4_8_DATA_DRIVEN_PCT, color="0.85", zorder=0, label="thesis data-driven (table 4.8)"
    )
    ax.axhline(90, ls="--", lw=0.8, color="k")
    ax.set_xticks(
        range(1, len(plans) + 1),
        [p.replace("predictive ", "pred.\n").replace(", ", ",\n") for p in plans],
        fontsize=7,
    )
    ax.set_ylabel("improvement over none (%)\n(clipped to ±100)")
    ax.set_title(f"{t} mm plate: {len(doc['cells'])} drawn cells")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(file, dpi=90)
    plt.close(fig)
    return file


def _interval_figure(doc: dict[str, Any], file: Path) -> Path:
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    pts = [
        (r["predicted_mm"], r["error_mm"], r["interval_mm"], r["in_interval"])
        for c in doc["cells"]
        for td in c["thicknesses"].values()
        for r in td["plans"]
        if r["plan"] not in TARGET_PLANS and r["interval_mm"] is not None and r["error_mm"] is not None
    ]
    if pts:
        a = np.array([(p, e, h) for p, e, h, _ in pts], float)
        ok = np.array([bool(i) for *_, i in pts])
        ax.errorbar(a[ok, 0], a[ok, 1], xerr=a[ok, 2], fmt="o", ms=3, lw=0.6, label="inside")
        ax.errorbar(a[~ok, 0], a[~ok, 1], xerr=a[~ok, 2], fmt="x", ms=4, lw=0.6, color="r", label="outside")
        ax.plot([-VIEW_MM, VIEW_MM], [-VIEW_MM, VIEW_MM], "k-", lw=0.6)
        ax.legend(fontsize=8)
        # The recipe's 3 mm over-cuts (down to −11 mm) would squeeze every other cut into a dot.
        ax.set_xlim(-VIEW_MM, VIEW_MM)
        ax.set_ylim(-VIEW_MM, VIEW_MM)
    ax.set_xlabel("predicted error ± 90 % interval (mm)")
    ax.set_ylabel("measured error (mm)")
    ax.set_title(f"cuts the predictive model did not plan (|error| ≤ {VIEW_MM:g} mm shown)", fontsize=9)
    fig.tight_layout()
    fig.savefig(file, dpi=90)
    plt.close(fig)
    return file


def _num(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def _summary_table(summary: dict[str, Any]) -> str:
    ts = sorted({t for p in summary.values() for t in p}, key=float, reverse=True)
    head = "".join(f"<th colspan=3>{html.escape(t)} mm</th>" for t in ts)
    sub = "<th>median %</th><th>P10 %</th><th>coverage</th>" * len(ts)
    body = []
    for plan, per in summary.items():
        cells = "".join(
            f"<td>{_num(per.get(t, {}).get('median_improvement_pct'), '.1f')}</td>"
            f"<td>{_num(per.get(t, {}).get('p10_improvement_pct'), '.1f')}</td>"
            f"<td>{_num(per.get(t, {}).get('coverage'), '.0%')}</td>"
            for t in ts
        )
        body.append(f'<tr><th class="text">{html.escape(plan)}</th>{cells}</tr>')
    return f'<table id="summary"><tr><th></th>{head}</tr><tr><th></th>{sub}</tr>{"".join(body)}</table>'


def _truth_table(cells: list[dict[str, Any]]) -> str:
    keys = sorted({k for c in cells for k in _flat(c["truth"].get("values", {}))})
    head = "".join(f"<th>{html.escape(k)}</th>" for k in keys)
    rows = []
    for c in cells:
        flat = _flat(c["truth"].get("values", {}))
        tds = "".join(f"<td>{_num(flat.get(k), '.4g')}</td>" for k in keys)
        rows.append(f"<tr><th>{c['seed']}</th>{tds}</tr>")
    table = f'<table id="truth"><tr><th>seed</th>{head}</tr>{"".join(rows)}</table>'
    return f'<div style="overflow-x:auto">{table}</div>'


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        elif isinstance(v, int | float):
            out[f"{prefix}{k}"] = v
    return out


def write_html(doc: dict[str, Any], file: Path) -> Path:
    figs = []
    ts = sorted({t for p in doc["summary"].values() for t in p}, key=float, reverse=True)
    for t in ts:
        figs.append(_improvement_figure(doc, t, file.with_name(f"robustness-improvement-{t}mm.png")))
    figs.append(_interval_figure(doc, file.with_name("robustness-intervals.png")))
    page = (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">'
        f"<title>rtctl robustness</title><style>{STYLE}</style></head><body><main>"
        "<h1>rtctl bench robustness: compensation across drawn cells</h1>"
        f'<p class="note">{html.escape(doc["command"])}: {len(doc["cells"])} cells, '
        f"{doc['wall_s']:.0f} s. Predictive plans' predicted error is their target (~0); "
        "coverage is the share of cuts whose measured error fell inside the 90 % interval "
        "stated before the cut.</p>"
        f"<h2>Summary</h2>{_summary_table(doc['summary'])}"
        "<h2>Distributions</h2>"
        + "".join(figure_html(f, i) for i, f in enumerate(figs))
        + "<h2>The drawn cells (the twin's truth; never read by the planner)</h2>"
        + _truth_table(doc["cells"])
        + "</main></body></html>\n"
    )
    tmp = file.with_name(file.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(file)
    return file.resolve()
