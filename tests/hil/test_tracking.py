"""Tracker estimation, tracker health, joint corrections and the ADS tracker path, end to end."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rtctl.examples import TIP_Z_MM, thesis_cut_path
from rtctl.recording import load_recording
from rtctl.summary import summarize
from rtctl.testing.plugin import shared_machine_cell, shared_machine_config

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = str(REPO / "examples" / "thesis-cut.path")
NOMINAL_YZ = np.array([float(thesis_cut_path().points_mm_deg[0, 1]), TIP_Z_MM])
FAST = ("--feed-scale", "5")


def deviation(truth: dict[str, list[list[float]]]) -> np.ndarray:
    """|true tool − nominal line| in y, z for cycles inside the pass (x 1482…1568 mm)."""
    tool, cmd = np.array(truth["true_tool"]), np.array(truth["commanded"])
    inside = (cmd[:, 0] > 1482) & (cmd[:, 0] < 1568) & (tool[:, 0] > 1482)
    return np.linalg.norm(tool[inside][:, 1:3] - NOMINAL_YZ, axis=1)


def cut(
    rtctl_cell: Any,
    rtctl_daemon: Any,
    *cell_args: str,
    config: dict | None = None,
    inject: str | None = None,
    tracker_kind: str = "at960",
) -> dict[str, Any]:
    cell = rtctl_cell(*shared_machine_cell(*cell_args), tracker_kind=tracker_kind)
    daemon = rtctl_daemon(cell, "--path", EXAMPLE, *FAST, config=shared_machine_config(config))
    daemon.wait_state("running", "cut", timeout_s=60)
    if inject:
        time.sleep(0.3)
        assert cell.tracker(inject).startswith("ok")
    daemon.wait_state("done", timeout_s=120)
    cell.request("rsi_off")
    out = {"truth": cell.request("truth"), "robot": cell.request("stats"), "status": daemon.status()}
    daemon.stop()
    out["cols"] = load_recording(daemon.recording())
    out["summary"] = summarize(out["cols"])
    return out


def test_estimator_tracks_better_than_raw_samples(rtctl_cell, rtctl_daemon) -> None:  # type: ignore[no-untyped-def]
    raw = cut(rtctl_cell, rtctl_daemon, config={"control": {"estimator": False}})
    est = cut(rtctl_cell, rtctl_daemon, config={"control": {"estimator": True}})
    d_raw, d_est = deviation(raw["truth"]), deviation(est["truth"])
    rms_raw, rms_est = float(np.sqrt(np.mean(d_raw**2))), float(np.sqrt(np.mean(d_est**2)))
    print(f"true path error RMS: raw samples {rms_raw:.4f} mm, estimator {rms_est:.4f} mm")
    assert rms_est <= 0.1 and rms_raw <= 0.1
    assert rms_est < rms_raw
    # Both ran with the defaults: most replies were prepared before their packet (all but the
    # fallbacks; a stalling machine makes more of them), and every packet was answered.
    for run in (raw, est):
        link, replies = run["status"]["link"], run["status"]["replies"]
        print(f"replies {replies}; reply watch {run['status']['reply_watch']}")
        assert replies["prepared"] >= link["received"] // 2 > 0
        assert link["replied"] == link["received"]


def test_injected_outliers_never_reach_the_robot(rtctl_cell, rtctl_daemon) -> None:  # type: ignore[no-untyped-def]
    out = cut(rtctl_cell, rtctl_daemon, inject="outliers 30 3.0")
    d = deviation(out["truth"])
    rejected = np.nanmax(out["cols"]["est_rejected"])
    print(f"outliers rejected by the estimator: {rejected:.0f}; worst true deviation {d.max():.4f} mm")
    assert rejected >= 30
    assert d.max() < 0.1  # a 3 mm outlier fed raw would push ~0.1 mm in one cycle (clamped step)


def test_joint_correction_mode_follows_as_well_as_cartesian(rtctl_cell, rtctl_daemon) -> None:  # type: ignore[no-untyped-def]
    out = cut(rtctl_cell, rtctl_daemon, "--correction", "joint", config={"rsi": {"correction": "joint"}})
    d = deviation(out["truth"])
    rms = float(np.sqrt(np.mean(d**2)))
    print(f"joint mode: true path error RMS {rms:.4f} mm over {len(d)} cycles")
    assert len(d) > 1000 and rms <= 0.1
    assert out["robot"]["rsi_timeouts"] == 0
    replies = out["status"]["replies"]
    assert replies["prepared"] == 0 and replies["joint"] > 1000  # joint mode: computed on arrival


@pytest.mark.parametrize("then", ["resume", "stop"])
def test_beam_break_holds_within_one_cycle_then_resume_or_abort(rtctl_cell, rtctl_daemon, then: str) -> None:  # type: ignore[no-untyped-def]
    cell = rtctl_cell(*shared_machine_cell())
    daemon = rtctl_daemon(cell, "--path", EXAMPLE, *FAST, config=shared_machine_config())
    daemon.wait_state("running", "cut", timeout_s=60)
    time.sleep(0.3)
    assert cell.tracker("beam_break 1.0").startswith("ok")
    st = daemon.wait_state("hold", timeout_s=5)
    assert any("BEAM_BROKEN" in a["message"] for a in st["alarms"])
    time.sleep(1.5)  # beam back
    reply = daemon.api(then)
    assert reply["ok"], reply
    if then == "resume":
        daemon.wait_state("done", timeout_s=120)
    else:
        assert daemon.status()["state"] == "idle"
        time.sleep(0.3)
    cell.request("rsi_off")
    robot = cell.request("stats")
    daemon.stop()
    cols = load_recording(daemon.recording())
    status = cols["tracker_status"].astype(int)  # -1: the cycle used no sample (a 'watch' row)
    broken = (status >= 0) & ((status & 0x01) != 0)
    first = int(np.argmax(broken))
    # The first cycle that sees the broken beam already answers with hold and no motion.
    assert cols["state"][first] == "hold"
    corr = np.stack([cols[f"corr_{k}"] for k in "xyzabc"], axis=1)
    assert np.all(corr[broken] == 0.0)
    assert robot["rsi_timeouts"] == 0


def test_ads_tracker_path_passes_the_same_checks(rtctl_cell, rtctl_daemon) -> None:  # type: ignore[no-untyped-def]
    out = cut(rtctl_cell, rtctl_daemon, tracker_kind="ads")
    d = deviation(out["truth"])
    rms = float(np.sqrt(np.mean(d**2)))
    print(f"ADS tracker: true path error RMS {rms:.4f} mm, recorded {out['summary']['error_cut_mm']}")
    assert len(d) > 1000 and rms <= 0.1
    assert out["robot"]["rsi_timeouts"] == 0
