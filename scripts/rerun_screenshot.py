"""Screenshot a recording in Rerun's web viewer (for docs/): Xvfb + Chromium + ImageMagick.

    python scripts/rerun_screenshot.py demo.rrd docs/rerun.png [--wait 75] [--blueprint V.rbl]

``--blueprint`` opens the recording with another layout (a ``.rbl`` in the recording's
folder, e.g. from ``scripts/instances_blueprint.py``) instead of its own.

Needs Debian's xvfb, chromium and imagemagick. The viewer is the web viewer that
rerun-sdk ships (``rerun --serve-web``), reading the file over HTTP; Chromium renders
it with SwiftShader, in a real (virtual) window, because headless screenshots are taken
before the viewer's WebAssembly has loaded.

Every server listens on loopback only (the rerun web viewer with ``--bind 127.0.0.1``).
Every process it starts runs in a session of its own and is stopped with all its
children at the end (terminated, waited for, killed when it lingers; Chromium starts a
dozen), so no rerun server, Xvfb or Chromium is left behind, even when the capture
fails or the script is stopped with Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from _procs import free_port, start, stop, stop_on_sigterm


class _Cors(http.server.SimpleHTTPRequestHandler):
    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args) -> None:
        pass


def _rerun_binary() -> Path:
    """The viewer binary rerun-sdk ships (not .venv/bin/rerun, a Python wrapper around it)."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.submodule_search_locations:
        exe = Path(next(iter(spec.submodule_search_locations))) / "rerun"
        if exe.is_file():
            return exe
    return Path(sys.executable).with_name("rerun")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--wait", type=float, default=75.0, help="seconds before the capture")
    ap.add_argument("--size", default="1600,1000")
    ap.add_argument("--blueprint", type=Path, help="a .rbl beside the recording")
    args = ap.parse_args()
    if args.blueprint and args.blueprint.resolve().parent != args.rrd.resolve().parent:
        sys.exit("rerun_screenshot: --blueprint must lie in the recording's folder")
    for tool in ("Xvfb", "chromium", "import"):
        if shutil.which(tool) is None:
            sys.exit(
                f"rerun_screenshot: {tool} not found (apt-get install xvfb chromium imagemagick)"
            )
    rerun = _rerun_binary()
    w, h = args.size.split(",")
    display = f":{free_port() % 400 + 100}"
    web, files = free_port(), free_port()
    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", files), functools.partial(_Cors, directory=str(args.rrd.parent.resolve()))
    )
    threading.Thread(target=server.serve_forever, daemon=True).start()
    procs = []
    profile = tempfile.mkdtemp()  # Chromium's profile, removed at the end
    stop_on_sigterm()
    try:
        procs.append(start(["Xvfb", display, "-screen", "0", f"{w}x{h}x24"]))
        procs.append(start(
            [str(rerun), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web),
             "--port", str(free_port())],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        ))  # fmt: skip
        time.sleep(4)
        url = f"http://127.0.0.1:{web}/?url=http://127.0.0.1:{files}/{args.rrd.name}"
        if args.blueprint:
            url += f"&url=http://127.0.0.1:{files}/{args.blueprint.name}"
        procs.append(start(
            ["chromium", "--no-sandbox", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={profile}", f"--window-size={w},{h}", "--window-position=0,0",
             "--kiosk", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", url],
            env={"DISPLAY": display, "PATH": "/usr/bin:/bin"},
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        ))  # fmt: skip
        time.sleep(args.wait)
        subprocess.run(
            ["import", "-display", display, "-window", "root", str(args.out)], check=True
        )
    finally:
        for p in reversed(procs):
            stop(p)
        server.shutdown()
        shutil.rmtree(profile, ignore_errors=True)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
