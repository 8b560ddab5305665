"""Plots of a ``rtctl demo`` run: surface error maps from the scans, tracking error over the cuts.

The error map is what the scanner saw: at each milled point, the nominal depth minus the local
depth below the planed face's least-squares plane (> 0: wall left too thick there), so the tilt
and the entry/exit effects of the thin wall show up as the thesis's figure 3.9 shows them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rtctl.compensation.measure import fit_plane, load_point_cloud
from rtctl.demo.experiment import NO_TRACKER, ThicknessResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def local_error_mm(planed_file: str, milled_file: str, nominal_doc_mm: float = 1.0) -> np.ndarray:
    """(N, 3): x, z and the local thickness error at each milled point."""
    plane = fit_plane(load_point_cloud(planed_file))
    pts = load_point_cloud(milled_file)
    c, n = plane.centroid_mm, plane.normal
    # The planed plane's y at each milled point's (x, z); depth = milled y − that (material at +y).
    y_plane = c[1] - (n[0] * (pts[:, 0] - c[0]) + n[2] * (pts[:, 2] - c[2])) / n[1]
    return np.stack([pts[:, 0], pts[:, 2], nominal_doc_mm - (pts[:, 1] - y_plane)], axis=1)


def surface_error_figure(r: ThicknessResult) -> Figure | None:
    """One panel per scanned cut: the local thickness error map; None if nothing was scanned."""
    import matplotlib.pyplot as plt

    cuts = [c for c in r.cuts if c.scan_file]
    if not cuts:
        return None
    maps = [local_error_mm(r.planed_scan, c.scan_file) for c in cuts]
    lim = max(0.05, max(float(np.percentile(np.abs(m[:, 2]), 99)) for m in maps))
    # Constrained layout keeps the figure title above the two-line panel titles and the x
    # labels inside the canvas (a plain layout drew them over each other and cut them off).
    fig, axes = plt.subplots(
        1, len(cuts), figsize=(3.2 * len(cuts) + 0.8, 3.8), sharey=True, squeeze=False, layout="constrained"
    )
    for ax, c, m in zip(axes[0], cuts, maps, strict=True):
        tc = ax.tricontourf(m[:, 0], m[:, 1], m[:, 2], levels=21, cmap="coolwarm", vmin=-lim, vmax=lim)
        ax.set_title(f"{c.strategy}\nmean {c.error_mm:+.3f} mm", fontsize=9)
        ax.set_xlabel("x (mm, base)")
    axes[0][0].set_ylabel("z (mm, base)")
    fig.colorbar(tc, ax=axes[0].tolist(), label="thickness error (mm, > 0: too thick)")
    fig.suptitle(f"{r.thickness_mm:g} mm plate: surface error from the scans", fontsize=10)
    return fig


def write_plots(results: list[ThicknessResult], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files: list[Path] = []
    for r in results:
        cuts = [c for c in r.cuts if c.scan_file]
        fig = surface_error_figure(r)
        if fig is None:
            continue
        f = out / f"surface-error-{r.thickness_mm:g}mm.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)

        fig, ax = plt.subplots(figsize=(8.4, 3.4), layout="constrained")
        for c in cuts:
            if c.tracking_trace_mm:
                tr = np.array(c.tracking_trace_mm)
                # A cut without the tracker has no tracker figure: its trace is the twin's truth.
                truth = c.strategy == NO_TRACKER
                label = c.strategy + (" (twin's true tool, over the plate)" if truth else "")
                ax.plot(np.linspace(0, 100, tr.size), tr, lw=0.8, label=label)
        if r.open_loop_tracking_mm:
            ax.axhline(
                r.open_loop_tracking_mm["rms"],
                color="k",
                ls="--",
                lw=0.8,
                label="no feedback, no local model (air pass, RMS)",
            )
        ax.set_xlabel("progress along the cut (%)")
        ax.set_ylabel("tracking error |e| (mm)")
        ax.set_yscale("log")
        fig.legend(fontsize=7, loc="outside right upper")  # beside the traces, never over them
        ax.set_title(f"{r.thickness_mm:g} mm plate: tool path error", fontsize=10)
        f = out / f"tracking-{r.thickness_mm:g}mm.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
    return files
