"""Every server the project starts listens on loopback unless ``--bind`` opens it: the
listening sockets read from /proc/net/tcp{,6}, for ``log --serve`` (gRPC and web viewer)
and ``view``; SIGTERM stops them, the web viewer's child process too."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.workbench.test_cli import _one_line_error, run
from workbench.cli import build_parser, main
from workbench.ports import bind_of

REPO = Path(__file__).resolve().parents[2]
SCENE = REPO / "sample_logs" / "scene_000.h5"

pytestmark = pytest.mark.skipif(
    not Path("/proc/net/tcp").exists(), reason="reads the listening sockets from /proc/net"
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("0.0.0.0", 0))  # free on every interface, so --bind 0.0.0.0 can take it
        return s.getsockname()[1]


def _hex_address(text: str) -> str:
    """/proc/net/tcp's address (little-endian 32-bit words of hex) as an IP string."""
    raw = bytes.fromhex(text)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
    family = socket.AF_INET if len(raw) == 4 else socket.AF_INET6
    return socket.inet_ntop(family, words)


def listening(port: int) -> set[str]:
    """The addresses a socket is listening on at ``port`` (TCP, IPv4 and IPv6)."""
    out = set()
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        path = Path(name)
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, hexport = local.rsplit(":", 1)
            if state == "0A" and int(hexport, 16) == port:  # 0A: LISTEN
                out.add(_hex_address(addr))
    return out


def _wait_for(proc: subprocess.Popen, text: str, timeout_s: float = 240) -> list[str]:
    lines, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if text in line:
            return lines
    raise AssertionError(f"no {text!r} in the output: {lines} (exit {proc.poll()})")


def _stop(proc: subprocess.Popen) -> int:
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=120)
    finally:
        proc.kill()


def _serve(*extra: str) -> tuple[subprocess.Popen, int, int]:
    grpc, web = _free_port(), _free_port()
    argv = [sys.executable, "-m", "workbench.cli", "log", str(SCENE), "--frames", "3",
            "--context", "1", "--serve", "--port", str(grpc), "--web-viewer-port", str(web),
            *extra]  # fmt: skip
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return proc, grpc, web


def test_log_serve_listens_on_loopback_by_default():
    proc, grpc, web = _serve()
    try:
        lines = _wait_for(proc, "serving the recording")
        assert listening(grpc) == {"127.0.0.1"}, lines
        assert listening(web) == {"127.0.0.1"}, lines
        text = "".join(lines)
        assert f"serving on 127.0.0.1: gRPC port {grpc}, web viewer port {web}" in text
        assert f"web viewer at http://localhost:{web}/?url=rerun" in text
        assert "warning" not in text
        assert _stop(proc) == 0
    finally:
        proc.kill()
    assert listening(grpc) == set() and listening(web) == set()  # the child stopped too


def test_log_serve_bind_opens_it_to_every_interface():
    proc, grpc, web = _serve("--bind", "0.0.0.0")
    try:
        lines = _wait_for(proc, "serving the recording")
        assert listening(grpc) == {"0.0.0.0"}, lines
        assert listening(web) == {"0.0.0.0"}, lines
        text = "".join(lines)
        assert "--bind 0.0.0.0: the server is reachable beyond this machine" in text
        assert "serving on 0.0.0.0 (reachable from the network)" in text
        assert _stop(proc) == 0
    finally:
        proc.kill()
    assert listening(grpc) == set() and listening(web) == set()


def test_log_serve_web_viewer_dies_with_a_killed_logger():
    """SIGKILL leaves no handler to run: the web viewer child still goes (PDEATHSIG)."""
    proc, grpc, web = _serve()
    try:
        _wait_for(proc, "serving the recording")
        assert listening(web) == {"127.0.0.1"}
    finally:
        proc.kill()
        proc.wait()
    deadline = time.monotonic() + 20
    while listening(web) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert listening(web) == set()


def test_log_bind_flags_are_checked_before_any_work(tmp_path):
    out = tmp_path / "x.rrd"
    _one_line_error(run("log", SCENE, "--bind", "0.0.0.0", "--save", out), "--bind",
                    "only applies with --serve")  # fmt: skip
    _one_line_error(run("log", SCENE, "--port", "9000", "--save", out), "--port", "--serve")
    port = _free_port()
    _one_line_error(run("log", SCENE, "--serve", "--port", port, "--web-viewer-port", port),
                    "--web-viewer-port", "gRPC --port too")  # fmt: skip
    with socket.socket() as s:  # the port is taken on the bind address: named as such
        s.bind(("127.0.0.1", 0))
        s.listen()
        taken = s.getsockname()[1]
        _one_line_error(
            run("log", SCENE, "--serve", "--port", taken, "--web-viewer-port", _free_port()),
            f"127.0.0.1:{taken}",
            "in use",
        )
    assert list(tmp_path.iterdir()) == []


def test_view_listens_on_loopback_by_default():
    port = _free_port()
    argv = [sys.executable, "-m", "workbench.cli", "view", str(SCENE), "--context", "0",
            "--port", str(port)]  # fmt: skip
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = _wait_for(proc, "Ctrl-C to stop")
        assert listening(port) == {"127.0.0.1"}, lines
        assert f"at http://127.0.0.1:{port}" in lines[-1]
        assert _stop(proc) == 0
    finally:
        proc.kill()
    assert listening(port) == set()


@pytest.mark.parametrize("command", ["view", "tune"])
def test_bind_is_the_flag_and_host_its_old_name(command):
    scene = ["x.h5"] if command == "view" else []
    parse = build_parser().parse_args
    assert bind_of(parse([command, *scene])) == ("127.0.0.1", "--bind")
    assert bind_of(parse([command, *scene, "--bind", "0.0.0.0"])) == ("0.0.0.0", "--bind")
    assert bind_of(parse([command, *scene, "--host", "0.0.0.0"])) == ("0.0.0.0", "--host")


def test_bind_and_host_that_disagree_are_one_line(capsys):
    argv = ["view", str(SCENE), "--bind", "0.0.0.0", "--host", "127.0.0.1", "--port", "0"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--host: is the old name of --bind" in err[0], err
