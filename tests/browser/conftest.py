"""Browser tests: Playwright for Python driving Debian's chromium against the real
servers (the tune app, the Viser viewer, Rerun's web viewer).

Playwright's own browser download cannot work on these machines, so it launches
``/usr/bin/chromium`` (``.ci/run`` installs it). WebGL runs on SwiftShader, chromium's
software rasteriser, so the 3D canvases draw without a GPU.
"""

from __future__ import annotations

import contextlib
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_logs" / "scene_000.h5"
# generous: the 2-core CI machine is slow to start a server and to draw in software
TIMEOUT_MS = 180_000


@pytest.fixture(scope="module")  # closed after each module: idle, it still costs CPU
def browser():
    if not CHROMIUM.exists():
        pytest.skip("needs /usr/bin/chromium (apt-get install chromium; .ci/run does)")
    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="needs playwright (pip install -e '.[dev]')"
    )
    sync_api.expect.set_options(timeout=TIMEOUT_MS)  # expect's own default is 5 s
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(
            executable_path=str(CHROMIUM),
            args=["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"],
        )
        yield b
        b.close()


@pytest.fixture
def page(browser):
    p = browser.new_page(viewport={"width": 1400, "height": 1000})
    p.set_default_timeout(TIMEOUT_MS)
    yield p
    p.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def server(args: list[str], url: str, log: Path, timeout_s: float = 120) -> Iterator[None]:
    """``semanticflow ARGS`` in the background until ``url`` answers 200; killed after."""
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "workbench.cli", *args],
            stdout=out,
            stderr=subprocess.STDOUT,
            # a suite started with `&` or nohup ignores SIGINT; give the server the default
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            assert proc.poll() is None, log.read_text()
            try:
                with urllib.request.urlopen(url, timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            assert time.monotonic() < deadline, f"{url} did not answer in {timeout_s} s"
            time.sleep(0.5)
        yield
    finally:
        proc.kill()  # a test server: no need to wait for its shutdown
        proc.wait()


def screenshot_rgb(page, clip: dict | None = None) -> np.ndarray:
    """The page (or ``clip``) as an H×W×3 uint8 array."""
    import io

    import matplotlib.image

    png = page.screenshot(clip=clip) if clip else page.screenshot()
    return (matplotlib.image.imread(io.BytesIO(png), format="png")[..., :3] * 255).astype(np.uint8)
