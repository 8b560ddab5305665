"""Summaries of a recording: what an engineer checks after a cut."""

from __future__ import annotations

import numpy as np


def summarize(cols: dict[str, np.ndarray]) -> dict[str, object]:
    n = len(cols["ipoc"])
    out: dict[str, object] = {"cycles": n}
    if n == 0:
        return out
    lat_us = (cols["t_tx_ns"] - cols["t_rx_ns"]) / 1000.0
    lat_us = lat_us[cols["t_tx_ns"] > 0]
    if len(lat_us):
        out["processing_us"] = {f"p{p}": round(float(np.percentile(lat_us, p)), 1) for p in (50, 99, 99.9)}
        out["processing_us"]["max"] = round(float(lat_us.max()), 1)  # type: ignore[index]
    states, counts = np.unique(cols["state"], return_counts=True)
    out["cycles_by_state"] = {str(s): int(c) for s, c in zip(states, counts, strict=True)}
    ipoc = cols["ipoc"]
    out["ipoc_gaps"] = int(np.sum(np.diff(ipoc) > np.median(np.diff(ipoc)))) if n > 2 else 0
    out["robot_late_count"] = int(np.nanmax(cols["robot_delay"]))
    cut = cols["phase"] == "cut"
    e = np.stack([cols["e_x"], cols["e_y"], cols["e_z"]], axis=1)
    en = np.linalg.norm(e, axis=1)
    for label, mask in (("cut", cut & ~np.isnan(en)),):
        if mask.any():
            out[f"error_{label}_mm"] = {
                "rms": float(np.sqrt(np.mean(en[mask] ** 2))),
                "max": float(np.max(en[mask])),
                "n": int(mask.sum()),
            }
    return out
