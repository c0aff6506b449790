"""Regenerate docs/tune.png: the tuning app on sample_logs with an eps sweep, in headless
Chromium (``.venv/bin/python scripts/tune_screenshot.py``; needs /usr/bin/chromium).

Each visit is a fresh session; the sweep's points are cached server-side, so a few visits
fill it. The picture with the most colours (the complete page) is kept.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import matplotlib.image
import numpy as np

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "tune.png"


def main() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = [sys.executable, "-m", "workbench.cli", "tune", "--data", str(REPO / "sample_logs"),
           "--port", str(port)]  # fmt: skip
    server = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}/"
    best, best_colours = None, 0
    tmp = Path(tempfile.mkdtemp())
    try:
        while True:
            try:
                with urllib.request.urlopen(base + "_stcore/health", timeout=2) as r:
                    if r.read() == b"ok":
                        break
            except OSError:
                time.sleep(0.5)
        for k in range(14):
            png = tmp / f"shot{k}.png"
            subprocess.run(
                ["/usr/bin/chromium", "--headless", "--no-sandbox", "--disable-gpu",
                 "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={tempfile.mkdtemp()}", "--window-size=1400,1350",
                 "--virtual-time-budget=30000", "--run-all-compositor-stages-before-draw",
                 f"--screenshot={png}", base + "?sweep=cluster.eps_m&n=5"],
                capture_output=True, check=False, timeout=120,
            )  # fmt: skip
            if not png.exists():
                continue
            img = (matplotlib.image.imread(png)[..., :3] * 255).astype(np.uint8)
            colours = len(np.unique(img.reshape(-1, 3), axis=0))
            print(f"visit {k}: {colours} colours", flush=True)
            if colours > best_colours:
                best, best_colours = png, colours
    finally:
        server.kill()
        server.wait()
    if best is None:
        print("no screenshot was taken", file=sys.stderr)
        return 1
    shutil.copy(best, OUT)
    print(f"wrote {OUT} ({best_colours} colours)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
