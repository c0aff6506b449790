"""Regenerate docs/tune.png: the tuning app on sample_logs with an eps sweep, in headless
Chromium (``.venv/bin/python scripts/tune_screenshot.py``; needs /usr/bin/chromium).

Each visit is a fresh session; the sweep's points are cached server-side, so a few visits
fill it. The picture with the most colours (the complete page) is kept.

The app listens on loopback only (``--bind 127.0.0.1``). Every process it starts (the
app, each Chromium with its helpers) runs in a session of its own and is stopped with
its whole group (terminated, waited for, killed when it lingers), also when a step
fails or the script gets Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import matplotlib.image
import numpy as np
from _procs import free_port, start, stop, stop_on_sigterm

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "tune.png"


def main() -> int:
    port = free_port()
    cmd = [sys.executable, "-m", "workbench.cli", "tune", "--data", str(REPO / "sample_logs"),
           "--bind", "127.0.0.1", "--port", str(port)]  # fmt: skip
    stop_on_sigterm()
    server = start(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}/"
    best, best_colours = None, 0
    tmp = Path(tempfile.mkdtemp())
    try:
        deadline = time.monotonic() + 300
        while True:
            if server.poll() is not None:
                print(f"the tune app exited ({server.returncode})", file=sys.stderr)
                return 1
            if time.monotonic() > deadline:
                print("the tune app did not answer in 300 s", file=sys.stderr)
                return 1
            try:
                with urllib.request.urlopen(base + "_stcore/health", timeout=2) as r:
                    if r.read() == b"ok":
                        break
            except OSError:
                time.sleep(0.5)
        for k in range(14):
            png = tmp / f"shot{k}.png"
            browser = start(
                ["/usr/bin/chromium", "--headless", "--no-sandbox", "--disable-gpu",
                 "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={tmp / f'profile{k}'}", "--window-size=1400,1350",
                 "--virtual-time-budget=30000", "--run-all-compositor-stages-before-draw",
                 f"--screenshot={png}", base + "?sweep=cluster.eps_m&n=5"],
            )  # fmt: skip
            try:
                browser.wait(timeout=120)
            except subprocess.TimeoutExpired:
                pass
            finally:
                stop(browser)  # its helpers too, also when the shot timed out
            if not png.exists():
                continue
            img = (matplotlib.image.imread(png)[..., :3] * 255).astype(np.uint8)
            colours = len(np.unique(img.reshape(-1, 3), axis=0))
            print(f"visit {k}: {colours} colours", flush=True)
            if colours > best_colours:
                best, best_colours = png, colours
        if best is not None:
            shutil.copy(best, OUT)
    finally:
        stop(server)
        shutil.rmtree(tmp, ignore_errors=True)
    if best is None:
        print("no screenshot was taken", file=sys.stderr)
        return 1
    print(f"wrote {OUT} ({best_colours} colours)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
