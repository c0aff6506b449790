"""The two servers under load, on 127.0.0.1 (the reliability issue).

Viser viewer (`semanticflow view`, sample scene 0 with the shipped checkpoint): first 1
client, then 8 at once, each a websocket client that speaks Viser's own wire protocol
(msgpack in, zstd-framed msgpack out). Each one moves the frame slider to another frame,
waits until the status line names that frame (the server sends it after the frame's point
clouds), pauses 0.2 s and goes again. The scene is shared and the viewer computes only the
newest request (latest wins), so with 8 clients a request can be superseded: not drawn
within 30 s, it is counted as superseded, not as a response.

Tune app (`semanticflow tune`, the sample logs): 1 browser session, then 4 in one headless
chromium, each moving the `ratio_tau` slider one step with the keyboard and waiting for
the page's config digest to change (the pseudo-labels relabelled and re-scored).

For both: the server's resident memory (from /proc) every 2 s, its growth over the second
half of the loaded phase, and any traceback in its log. The ratio is each loaded phase's
median response against the single client's of the same run.

Usage: python benchmarks/bench_servers.py [--seconds 60] [--clients 8] [--sessions 4]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import random
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

from _common import table

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "sample_logs" / "scene_000.h5"
CKPT = REPO / "checkpoints" / "tiny.pt"
CHROMIUM = Path("/usr/bin/chromium")
CAMERA = {
    "type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": (0.0, 0.0, 30.0),
    "fov": 1.0, "near": 0.01, "far": 1000.0, "image_height": 720, "image_width": 1280,
    "look_at": (0.0, 0.0, 0.0), "up_direction": (0.0, 0.0, 1.0),
}  # fmt: skip
UNANSWERED_S = 30.0  # a frame not drawn within this was superseded (latest wins)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


@contextlib.contextmanager
def server(args: list[str], url: str, log: Path):
    """``semanticflow ARGS`` until ``url`` answers; yields the process; stopped after."""
    out = log.open("w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "workbench.cli", *args], stdout=out, stderr=subprocess.STDOUT
    )
    try:
        deadline = time.monotonic() + 300
        while True:
            if proc.poll() is not None:
                raise SystemExit(f"bench_servers: the server exited: {log.read_text()[-2000:]}")
            try:
                with urllib.request.urlopen(url, timeout=2):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise SystemExit(f"bench_servers: {url} never answered") from None
                time.sleep(0.5)
        yield proc
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
        out.close()


class Memory:
    """Samples a process's resident memory every 2 s in a thread."""

    def __init__(self, pid: int):
        self.pid, self.samples, self._stop = pid, [], threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.wait(2.0):
            self.samples.append((time.monotonic(), rss_mb(self.pid)))

    def mark(self) -> int:
        return len(self.samples)

    def stop(self) -> None:
        self._stop.set()
        self._t.join()


def growth(samples: list[tuple[float, float]]) -> tuple[float, float]:
    """(peak MB, MB gained over the second half) of ``samples``."""
    mb = [m for _, m in samples]
    if len(mb) < 2:
        return (mb[-1] if mb else float("nan"), float("nan"))
    return max(mb), mb[-1] - mb[len(mb) // 2]


# --- the Viser viewer ------------------------------------------------------------------


def _decode(raw: bytes) -> list[dict]:
    import msgspec
    import zstandard

    size = int.from_bytes(raw[:8], "little")
    n = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + n], max_output_size=size)
    return msgspec.msgpack.decode(inner)["messages"]


async def viewer_client(url: str, seconds: float, frames: int, seed: int, out: list) -> None:
    import msgspec
    import viser
    import websockets

    rng = random.Random(seed)
    async with websockets.connect(
        url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None
    ) as ws:
        # Viser counts a client as connected (its GUI callbacks run) from its first camera.
        await ws.send(msgspec.msgpack.encode(CAMERA))
        slider = None
        while slider is None:  # the backlog: find the frame slider among the GUI
            for m in _decode(await ws.recv()):
                if m["type"] == "GuiSliderMessage" and m["props"]["label"] == "frame":
                    slider = m["uuid"]
        end, current = time.monotonic() + seconds, 0
        while time.monotonic() < end:
            # Another frame than the slider's last known one: the same value draws nothing.
            value = (current + rng.randrange(1, frames)) % frames
            msg = {"type": "GuiUpdateMessage", "uuid": slider, "updates": {"value": value}}
            t0 = time.monotonic()
            await ws.send(msgspec.msgpack.encode(msg))
            # Drawn: the status line names the frame, sent after its point clouds.
            shown = f"**frame {value}**"
            answered = False
            try:
                while not answered:
                    for m in _decode(await asyncio.wait_for(ws.recv(), timeout=UNANSWERED_S)):
                        up = m.get("updates", {}) if m["type"] == "GuiUpdateMessage" else {}
                        if m.get("uuid") == slider and "value" in up:
                            current = int(up["value"])
                        answered |= str(up.get("_markdown", "")).startswith(shown)
            except TimeoutError:  # superseded: another client's newer frame was drawn instead
                out.append(float("inf"))
                continue
            out.append(time.monotonic() - t0)
            current = value  # the server echoes an update to the other clients only
            await asyncio.sleep(0.2)


def viewer_phase(port: int, clients: int, seconds: float, frames: int) -> tuple[list, int]:
    times: list[float] = []
    errors = 0

    async def main() -> None:
        nonlocal errors
        url = f"ws://127.0.0.1:{port}"
        res = await asyncio.gather(
            *(viewer_client(url, seconds, frames, k, times) for k in range(clients)),
            return_exceptions=True,
        )
        errors = sum(isinstance(r, BaseException) for r in res)
        for r in res:
            if isinstance(r, BaseException):
                print(f"viewer client failed: {r!r}", file=sys.stderr)

    asyncio.run(main())
    return times, errors


# --- the tune app ----------------------------------------------------------------------

CAPTION = re.compile(r"pair\(s\) scored, config (\w+)")


def tune_session(browser, url: str, seconds: float, out: list, errors: list) -> None:
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    page.set_default_timeout(240_000)
    try:
        page.goto(url)
        caption = page.get_by_text(CAPTION)
        caption.wait_for()
        tau = page.get_by_role("slider", name="ratio_tau")
        end, key = time.monotonic() + seconds, "ArrowRight"
        while time.monotonic() < end:
            before = CAPTION.search(caption.inner_text()).group(1)
            t0 = time.monotonic()
            tau.focus()
            tau.press(key)
            page.wait_for_function(
                "b => !document.body.innerText.includes('config ' + b)", arg=before
            )
            out.append(time.monotonic() - t0)
            key = "ArrowLeft" if key == "ArrowRight" else "ArrowRight"
    except Exception as e:  # noqa: BLE001 - reported as a failed session, not raised
        errors.append(repr(e))
    finally:
        page.close()


def tune_phase(url: str, sessions: int, seconds: float) -> tuple[list, int]:
    from playwright.sync_api import sync_playwright

    times: list[float] = []
    errors: list[str] = []

    # Playwright's sync objects belong to one thread: each session gets its own thread,
    # Playwright and browser, so the sessions press their keys at the same time.
    def run_one() -> None:
        with sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
            try:
                tune_session(b, url, seconds, times, errors)
            finally:
                b.close()

    threads = [threading.Thread(target=run_one) for _ in range(sessions)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for e in errors:
        print(f"tune session failed: {e}", file=sys.stderr)
    return times, len(errors)


def _median(times: list) -> float:
    t = np.asarray(times, float)
    return float(np.median(t[np.isfinite(t)])) if np.isfinite(t).any() else float("nan")


def tracebacks(log: Path) -> int:
    return log.read_text(errors="replace").count("Traceback")


def row(name: str, clients: int, times: list, errors: int, base: float, mem) -> list:
    all_ = np.asarray(times, float)
    t = all_[np.isfinite(all_)] if np.isfinite(all_).any() else np.full(1, np.nan)
    med = float(np.median(t))
    peak, gain = mem
    return [
        name,
        clients,
        int(np.isfinite(all_).sum()),
        int((~np.isfinite(all_)).sum()),
        errors,
        f"{med:.2f}",
        f"{np.percentile(t, 95):.2f}",
        f"{t.max():.2f}",
        f"{med / base:.2f}" if base == base else "1.00",
        f"{peak:.0f}",
        f"{gain:+.0f}",
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="the loaded phases' length")
    ap.add_argument("--clients", type=int, default=8, help="viewer clients at once")
    ap.add_argument("--sessions", type=int, default=4, help="tune sessions at once")
    args = ap.parse_args()
    single = max(10.0, args.seconds / 4)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        from semanticflow_core.data import open_scene

        with open_scene(SCENE) as s:
            frames = len(s) - 1
        port = free_port()
        vlog = tmp / "view.log"
        view = ["view", str(SCENE), "--checkpoint", str(CKPT), "--port", str(port)]
        with server(view, f"http://127.0.0.1:{port}/", vlog) as proc:
            mem = Memory(proc.pid)
            one, e1 = viewer_phase(port, 1, single, frames)
            m0 = mem.mark()
            many, e8 = viewer_phase(port, args.clients, args.seconds, frames)
            mem.stop()
            base = _median(one)
            rows.append(row("viewer", 1, one, e1, float("nan"), growth(mem.samples[:m0])))
            rows.append(row("viewer", args.clients, many, e8, base, growth(mem.samples[m0:])))
        vtb = tracebacks(vlog)

        if CHROMIUM.exists():
            port = free_port()
            tlog = tmp / "tune.log"
            url = f"http://127.0.0.1:{port}/"
            tune = ["tune", "--data", str(REPO / "sample_logs"), "--port", str(port)]
            with server(tune, url + "_stcore/health", tlog) as proc:
                mem = Memory(proc.pid)
                one, e1 = tune_phase(url, 1, single)
                m0 = mem.mark()
                many, e4 = tune_phase(url, args.sessions, args.seconds)
                mem.stop()
                base = _median(one)
                rows.append(row("tune", 1, one, e1, float("nan"), growth(mem.samples[:m0])))
                rows.append(row("tune", args.sessions, many, e4, base, growth(mem.samples[m0:])))
            ttb = tracebacks(tlog)
        else:
            ttb = None
            print("bench_servers: no /usr/bin/chromium; the tune app was not loaded")
    table(
        f"servers under load on 127.0.0.1 ({args.seconds:.0f} s loaded, {single:.0f} s single)",
        ["server", "clients", "responses", "superseded", "failed clients", "median s",
         "p95 s", "max s", "median / 1 client", "peak RSS MB", "RSS 2nd half MB"],
        rows,
    )  # fmt: skip
    print(f"\ntracebacks in the logs: viewer {vtb}, tune {ttb if ttb is not None else 'n/a'}")


if __name__ == "__main__":
    main()
