"""Rerun's web viewer in a real browser: ``log --serve``'s recording loads and the 3D
view draws the points (the viewer is a canvas, so this reads pixels)."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.conftest import SERVE_PORTS

from .conftest import SAMPLE, screenshot_rgb


@pytest.mark.xdist_group(SERVE_PORTS)
def test_the_served_recording_draws_in_the_web_viewer(page):
    proc = subprocess.Popen(
        [sys.executable, "-m", "workbench.cli", "log", str(SAMPLE), "--frames", "3",
         "--context", "1", "--serve"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        url, deadline = None, time.monotonic() + 240
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            url = url or (re.search(r"(http://localhost:9090/\S+)", line) or [None])[0]
            if "serving the recording" in line or not line:
                break
        assert url is not None and "url=rerun" in url, "log --serve printed no viewer URL"
        page.goto(url)
        # The wasm viewer draws into one canvas; give the software rasteriser time to
        # load the recording and draw the 3D view (the left half under the top bar).
        w, h = 1400, 1000
        view = {"x": 0, "y": int(0.08 * h), "width": int(0.55 * w), "height": int(0.85 * h)}
        deadline, img = time.monotonic() + 120, None
        while time.monotonic() < deadline:
            page.wait_for_timeout(3000)
            img = screenshot_rgb(page, view).astype(int)
            saturated = ((img.max(axis=2) - img.min(axis=2)) > 100).mean()
            if saturated > 0.003:
                break
        assert page.locator("canvas").count() >= 1
        # a dark 3D background (not a blank page or an error screen) ...
        assert np.median(img.reshape(-1, 3), axis=0).max() < 60
        # ... with the points drawn: thousands of shades, and instance colours on them
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 1000
        assert saturated > 0.003, f"only {saturated:.4f} of the view in instance colours"
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
