"""Screenshot the Viser viewer's A/B mode (for docs/viewer_compare.png): Playwright driving
Debian's chromium (software WebGL) against ``semanticflow view SCENE --checkpoint A
--compare B``, after a click on the *B − A* button.

    .venv/bin/python scripts/viewer_ab_screenshot.py SCENE A.pt B.pt OUT.png [--frame I]

The viewer listens on loopback only (``--bind 127.0.0.1``); it runs in a session of its
own and is stopped with its group at the end (terminated, waited for, killed when it
lingers), also when a step fails or the script gets Ctrl-C or SIGTERM. Playwright
closes the browser it launched.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from _procs import free_port, start, stop, stop_on_sigterm


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", type=Path)
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--frame", type=int, default=0)
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    port = free_port()
    cmd = [sys.executable, "-m", "workbench.cli", "view", str(args.scene), "--checkpoint",
           str(args.a), "--compare", str(args.b), "--frame", str(args.frame), "--bind",
           "127.0.0.1", "--port", str(port)]  # fmt: skip
    stop_on_sigterm()
    server = start(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}/"
    try:
        for _ in range(600):
            if server.poll() is not None:
                print(f"the viewer exited ({server.returncode})", file=sys.stderr)
                return 1
            try:
                urllib.request.urlopen(url, timeout=2).close()
                break
            except OSError:
                time.sleep(0.5)
        else:
            print(f"the viewer did not answer at {url}", file=sys.stderr)
            return 1
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path="/usr/bin/chromium",
                args=["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"],
            )
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.set_default_timeout(180_000)
            page.goto(url)
            page.get_by_text("Frame metrics", exact=True).wait_for()
            for name in ("predicted flow", "ground-truth flow"):
                page.get_by_text(name, exact=True).click()
            page.get_by_role("button", name="B − A", exact=True).click()
            page.get_by_text("blue where B is better").first.wait_for()
            page.wait_for_timeout(4000)  # the software rasteriser draws the change
            page.screenshot(path=str(args.out))
            browser.close()
    finally:
        stop(server, 30)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
