"""Headless Chromium for the tests of the demo's HTML report (Debian's ``chromium``).

The browser runs with every network route closed (a dead proxy, no name resolves), so anything
the page fetched from outside would be missing; each embedded figure is found in the screenshot
by the frame rtctl/demo/report.py draws around it, and must hold a drawn plot.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from matplotlib import image as mpimg
from scipy import ndimage

CHROMIUM = shutil.which("chromium")
FRAME_RGB = (0, 90, 160)  # rtctl/demo/report.py: the border drawn around every figure
WINDOW = (1400, 3000)  # taller than the report: the screenshot holds the whole page


def chromium(url: str, *args: str) -> subprocess.CompletedProcess[str]:
    if CHROMIUM is None:
        raise FileNotFoundError("chromium not installed (apt-get install chromium)")
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run(
            [
                CHROMIUM,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                f"--user-data-dir={profile}",
                # The network is unreachable for this browser: every request goes to a dead proxy
                # and no name resolves, so anything the page fetched from outside would be missing.
                "--proxy-server=http://127.0.0.1:9",
                "--host-resolver-rules=MAP * ~NOTFOUND",
                f"--window-size={WINDOW[0]},{WINDOW[1]}",
                *args,
                url,
            ],
            capture_output=True,
            text=True,
            timeout=90,
        )


def figure_frames(png: Path) -> list[np.ndarray]:
    """The screenshot's pixels inside each figure frame (frames at least 100 x 100 px)."""
    rgb = mpimg.imread(png)[:, :, :3]
    mask = np.all(np.abs(rgb - np.array(FRAME_RGB) / 255.0) < 0.5 / 255.0, axis=2)
    labels, _ = ndimage.label(mask)
    out = []
    for sl in ndimage.find_objects(labels):
        ys, xs = sl
        if ys.stop - ys.start >= 100 and xs.stop - xs.start >= 100:
            out.append(rgb[ys.start + 4 : ys.stop - 4, xs.start + 4 : xs.stop - 4])
    return out


def drawn(region: np.ndarray) -> bool:
    """A plot, not a blank: a good share of non-white pixels in many different colours."""
    ink = np.any(region < 0.9, axis=2).mean()
    colours = len(np.unique((region * 255).astype(np.uint8).reshape(-1, 3), axis=0))
    return bool(ink > 0.05 and colours > 50)


def screenshot(file: Path, tmp_path: Path) -> Path:
    shot = tmp_path / "shot.png"
    r = chromium(file.as_uri(), f"--screenshot={shot}")
    if r.returncode != 0 or not shot.is_file():
        raise RuntimeError(f"chromium took no screenshot of {file}: {r.stderr[-2000:]}")
    return shot
