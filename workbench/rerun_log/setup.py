"""Importing rerun, and opening a recording stream from rerun's standard script flags."""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from semanticflow_core.atomic import check_output_file
from semanticflow_core.errors import InputError

APP_ID = "semanticflow"
HINT = "the Rerun logger needs rerun-sdk 0.41: pip install -e '.[viewers]'"
SERVE_GRPC_PORT, SERVE_WEB_PORT = 9876, 9090  # rerun's defaults for --serve


def import_rerun():
    try:
        import rerun as rr
    except ImportError:
        raise InputError("rerun", HINT) from None
    return rr


@dataclass(frozen=True)
class Sink:
    """Where a recording goes: rerun's standard script flags (``rr.script_add_args``) and
    ``--spawn``, as values. :meth:`of` reads them from parsed flags; :meth:`file` is a
    ``--save`` for callers that are not the command line (``demo``)."""

    save: str | None = None
    serve: bool = False
    connect: bool = False
    url: str | None = None
    stdout: bool = False
    headless: bool = False
    spawn: bool = False
    #: ``--serve``'s address and ports (None: loopback, rerun's 9876 and 9090)
    bind: str | None = None
    port: int | None = None
    web_viewer_port: int | None = None

    @classmethod
    def of(cls, args: argparse.Namespace) -> Sink:
        values: dict[str, Any] = {
            f.name: getattr(args, f.name, f.default) for f in dataclasses.fields(cls)
        }
        return cls(**values)

    @property
    def address(self) -> str:
        """Where ``--serve`` listens: ``--bind``, else loopback only."""
        from ..ports import LOOPBACK

        return self.bind or LOOPBACK

    @property
    def ports(self) -> tuple[int, int]:
        """``--serve``'s gRPC and web viewer ports."""
        grpc = SERVE_GRPC_PORT if self.port is None else self.port
        web = SERVE_WEB_PORT if self.web_viewer_port is None else self.web_viewer_port
        return grpc, web

    @classmethod
    def file(cls, path: str | Path) -> Sink:
        return cls(save=str(path))


def add_args(parser: argparse.ArgumentParser) -> None:
    """The flags of :class:`Sink`, the same as rerun's ``script_add_args`` adds, declared
    here so building the parser does not import rerun (a second on every command's start);
    without rerun, ``log`` fails with the install hint when it runs."""
    parser.add_argument("--headless", action="store_true", help="Don't show GUI")
    parser.add_argument("--connect", action="store_true", help="Connect to an external viewer")
    parser.add_argument("--serve", action="store_true", help="Host a gRPC server and a web "
                        "viewer connecting to it, on 127.0.0.1 unless --bind")  # fmt: skip
    parser.add_argument("--url", help="Connect to this Rerun URL")
    parser.add_argument("--save", help="Save data to a .rrd file at this path")
    parser.add_argument("--stdout", action="store_true", help="Log data to standard output, "
                        "to be piped into a Rerun Viewer")  # fmt: skip
    parser.add_argument("--spawn", action="store_true", help="Spawn a Rerun viewer (the default "
                        "when no other sink is given and not --headless)")  # fmt: skip
    parser.add_argument("--bind", metavar="ADDRESS", help="with --serve: the address to listen "
                        "on (default 127.0.0.1, this machine only; 0.0.0.0 opens it to the "
                        "network, without authentication)")  # fmt: skip
    parser.add_argument("--port", type=int, help="with --serve: the gRPC server's port "
                        f"(default {SERVE_GRPC_PORT})")  # fmt: skip
    parser.add_argument("--web-viewer-port", type=int, help="with --serve: the web viewer's "
                        f"port (default {SERVE_WEB_PORT})")  # fmt: skip


def check_sink(sink: Sink) -> None:
    """Refuse a ``--save`` path that cannot be written, or ``--serve`` ports that are
    taken on the ``--bind`` address (rerun's gRPC 9876 and web 9090 on loopback by
    default), before any work is done."""
    import os

    if not sink.serve:
        for flag, value in (("--bind", sink.bind), ("--port", sink.port),
                            ("--web-viewer-port", sink.web_viewer_port)):  # fmt: skip
            if value is not None:
                raise InputError(flag, "only applies with --serve")

    sinks = ("save", "serve", "connect", "url", "stdout", "headless")
    if not any(getattr(sink, k, None) for k in sinks):
        # rerun's default is to spawn a viewer; on a machine without a screen that
        # would log into nothing, so say what to use instead.
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise InputError("--spawn", "no display to open a viewer on: use --save OUT.rrd, "
                             "--serve or --connect")  # fmt: skip
    if sink.serve:
        from ..ports import check_port, warn_if_exposed

        grpc, web = sink.ports
        for flag, port in (("--port", grpc), ("--web-viewer-port", web)):
            if port == 0:  # the viewer's link must name the port
                raise InputError(flag, "must be in 1..65535, got 0")
        if grpc == web:
            raise InputError("--web-viewer-port", f"is the gRPC --port too ({grpc})")
        warn_if_exposed(sink.address, "--bind")
        for flag, port in (("--port", grpc), ("--web-viewer-port", web)):
            check_port(sink.address, port, "--bind", flag)
    if sink.save:
        out = Path(sink.save)
        if out.suffix != ".rrd":
            raise InputError(out, "a recording is saved as .rrd")
        check_output_file(out)  # a missing folder is made, as for every other output


def open_stream(sink: Sink, blueprint, recording_id: str | None = None):
    """The recording stream the flags ask for (``rr.script_setup``'s choice of sink).

    ``--save`` writes to a temporary name that :func:`close_stream` renames, so an
    interrupted run leaves no half recording behind.
    """
    rr = import_rerun()
    check_sink(sink)
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    if sink.stdout:
        rec.stdout(default_blueprint=blueprint)
    elif sink.serve:
        _serve(rr, rec, sink, blueprint)
    elif sink.connect or sink.url:
        rec.connect_grpc(sink.url, default_blueprint=blueprint)
    elif sink.save:
        Path(sink.save).parent.mkdir(parents=True, exist_ok=True)
        rec.save(_partial(sink.save), default_blueprint=blueprint)
    elif sink.spawn or not sink.headless:
        rec.spawn(default_blueprint=blueprint)
    return rec


def _partial(path: str) -> str:
    return f"{path}.partial"


def close_stream(rec, sink: Sink, ok: bool) -> None:
    """Flush and close; a saved recording is renamed into place only when ``ok``."""
    import os

    rec.flush()
    try:
        if ok and sink.serve:
            _serve_until_interrupted(_WEB_VIEWERS.get(id(rec)))
    finally:  # a Ctrl-C anywhere still stops the servers, or their threads keep us alive
        try:
            rec.disconnect()
        finally:
            _stop(_WEB_VIEWERS.pop(id(rec), None))
    if sink.save:
        tmp = _partial(sink.save)
        if ok and os.path.exists(tmp):
            os.replace(tmp, sink.save)
        elif os.path.exists(tmp):
            os.remove(tmp)


def _serve_until_interrupted(web=None) -> None:
    """Keep the gRPC server (in this process) and the web viewer (``web``, the child
    process) up until Ctrl-C or SIGTERM, or until the web viewer dies."""
    import signal
    import sys
    import time

    # SIGTERM stops it as Ctrl-C does (a server started with nohup or & ignores SIGINT).
    signal.signal(signal.SIGTERM, _sigterm)
    try:  # the message inside: a Ctrl-C right after it must land in this handler
        print("semanticflow: serving the recording; press Ctrl-C to stop", flush=True)
        while web is None or web.poll() is None:
            time.sleep(1.0)
        print(f"semanticflow: the web viewer stopped (exit {web.returncode})", file=sys.stderr)
    except KeyboardInterrupt:
        pass


def _sigterm(signum, frame):
    raise KeyboardInterrupt


# --serve's web viewers (child processes), by id() of the recording stream they serve
_WEB_VIEWERS: dict[int, object] = {}


def _url_host(address: str) -> str:
    """How a browser names ``address``: localhost for loopback, this machine's name for
    every interface, IPv6 in brackets."""
    import socket

    if address in ("127.0.0.1", "localhost"):
        return "localhost"
    if address in ("0.0.0.0", "::", ""):
        address = socket.gethostname()
    return f"[{address}]" if ":" in address else address


def _serve(rr, rec, sink: Sink, blueprint) -> None:
    """``--serve``: the recording's gRPC server in this process and rerun's web viewer
    (a child process: the SDK's own ``serve_web_viewer`` and ``serve_grpc`` listen on
    every interface, with no way to say otherwise), both on ``sink.address``."""
    import signal
    import threading
    from urllib.parse import quote

    if threading.current_thread() is threading.main_thread():
        # SIGTERM stops it as Ctrl-C does from here on, so the web viewer is stopped too
        signal.signal(signal.SIGTERM, _sigterm)
    grpc, web = sink.ports
    rec.set_sinks(rr.GrpcServerSink(bind_ip=sink.address, port=grpc), default_blueprint=blueprint)
    host = _url_host(sink.address)
    uri = f"rerun+http://{'127.0.0.1' if host == 'localhost' else host}:{grpc}/proxy"
    try:
        _WEB_VIEWERS[id(rec)] = _start_web_viewer(sink.address, web, uri)
    except BaseException:
        rec.disconnect()
        raise
    from ..ports import is_loopback

    exposed = "" if is_loopback(sink.address) else " (reachable from the network)"
    print(
        f"semanticflow: serving on {sink.address}{exposed}: gRPC port {grpc}, web viewer "
        f"port {web}" + ("; --bind 0.0.0.0 opens it to the network" if not exposed else ""),
        flush=True,
    )
    print(
        f"semanticflow: web viewer at http://{host}:{web}/?url={quote(uri, safe='')}",
        flush=True,
    )


def rerun_binary() -> str:
    """The rerun viewer binary that rerun-sdk ships (``RERUN_CLI_PATH`` overrides it)."""
    import importlib.util
    import os

    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    spec = importlib.util.find_spec("rerun_cli")
    if spec is None or not spec.submodule_search_locations:
        raise InputError("rerun", HINT)
    exe = Path(next(iter(spec.submodule_search_locations))) / "rerun"
    if not exe.is_file():
        raise InputError(exe, f"rerun's viewer binary is missing; {HINT}")
    return str(exe)


def _die_with_parent():
    """A ``preexec_fn`` that has the child SIGTERMed when this process dies, even by
    SIGKILL (Linux's PR_SET_PDEATHSIG); None elsewhere (close_stream and atexit stop it).
    prctl is looked up here, not in the forked child, where a lock could be held."""
    import ctypes
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    return lambda: prctl(1, int(signal.SIGTERM))  # 1: PR_SET_PDEATHSIG


def _start_web_viewer(address: str, port: int, uri: str, timeout_s: float = 60.0):
    """``rerun --serve-web --bind ADDRESS`` serving only the web viewer (it connects to
    ``uri``), once it answers; InputError with its last words when it does not."""
    import atexit
    import socket
    import subprocess
    import tempfile
    import time

    log = tempfile.TemporaryFile()
    argv = [rerun_binary(), "--serve-web", "--bind", address, "--web-viewer-port", str(port),
            uri]  # fmt: skip
    proc = subprocess.Popen(
        argv,
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,  # stopped by us, after the recording, not by the Ctrl-C
        preexec_fn=_die_with_parent(),
    )
    atexit.register(_stop, proc)
    probe = "127.0.0.1" if address in ("0.0.0.0", "") else "::1" if address == "::" else address
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            if proc.poll() is not None:
                log.seek(0)
                words = log.read().decode(errors="replace").strip().splitlines()
                last = words[-1].strip() if words else f"exit {proc.returncode}"
                raise InputError(f"{address}:{port}", f"the web viewer did not start: {last}")
            try:
                socket.create_connection((probe, port), timeout=1.0).close()
                return proc
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise InputError(f"{address}:{port}", f"the web viewer did not answer in "
                                 f"{timeout_s:.0f} s")  # fmt: skip
            time.sleep(0.1)
    except BaseException:
        _stop(proc)
        raise


def _stop(proc) -> None:
    """Terminate a child, wait, kill it if it lingers; nothing when it is gone."""
    import subprocess

    if proc is None or proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)
