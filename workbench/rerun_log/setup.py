"""Importing rerun, and opening a recording stream from rerun's standard script flags."""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path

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

    @classmethod
    def of(cls, args: argparse.Namespace) -> Sink:
        return cls(**{f.name: getattr(args, f.name) for f in dataclasses.fields(cls)})

    @classmethod
    def file(cls, path: str | Path) -> Sink:
        return cls(save=str(path))


def add_args(parser: argparse.ArgumentParser) -> None:
    """The flags of :class:`Sink`, the same as rerun's ``script_add_args`` adds, declared
    here so building the parser does not import rerun (a second on every command's start);
    without rerun, ``log`` fails with the install hint when it runs."""
    parser.add_argument("--headless", action="store_true", help="Don't show GUI")
    parser.add_argument("--connect", action="store_true", help="Connect to an external viewer")
    parser.add_argument("--serve", action="store_true", help="Host a GRPC & web server and "
                        "open a web viewer connecting to it.")  # fmt: skip
    parser.add_argument("--url", help="Connect to this Rerun URL")
    parser.add_argument("--save", help="Save data to a .rrd file at this path")
    parser.add_argument("--stdout", action="store_true", help="Log data to standard output, "
                        "to be piped into a Rerun Viewer")  # fmt: skip
    parser.add_argument("--spawn", action="store_true", help="Spawn a Rerun viewer (the default "
                        "when no other sink is given and not --headless)")  # fmt: skip


def check_sink(sink: Sink) -> None:
    """Refuse a ``--save`` path that cannot be written, or ``--serve`` ports that are
    taken (rerun's gRPC 9876 and web 9090), before any work is done."""
    import os

    sinks = ("save", "serve", "connect", "url", "stdout", "headless")
    if not any(getattr(sink, k, None) for k in sinks):
        # rerun's default is to spawn a viewer; on a machine without a screen that
        # would log into nothing, so say what to use instead.
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise InputError("--spawn", "no display to open a viewer on: use --save OUT.rrd, "
                             "--serve or --connect")  # fmt: skip
    if sink.serve:
        from ..ports import check_port

        for port in (SERVE_GRPC_PORT, SERVE_WEB_PORT):
            check_port("0.0.0.0", port)
    if sink.save:
        out = Path(sink.save)
        if out.suffix != ".rrd":
            raise InputError(out, "a recording is saved as .rrd")
        if not out.parent.is_dir():
            raise InputError(out, "its folder does not exist")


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
        uri = rec.serve_grpc(default_blueprint=blueprint)
        rr.serve_web_viewer(open_browser=False, connect_to=uri)
        from urllib.parse import quote

        print(
            f"semanticflow: web viewer at http://localhost:9090/?url={quote(uri, safe='')}",
            flush=True,
        )
    elif sink.connect or sink.url:
        rec.connect_grpc(sink.url, default_blueprint=blueprint)
    elif sink.save:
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
            _serve_until_interrupted()
    finally:  # a Ctrl-C anywhere still stops the servers, or their threads keep us alive
        rec.disconnect()
    if sink.save:
        tmp = _partial(sink.save)
        if ok and os.path.exists(tmp):
            os.replace(tmp, sink.save)
        elif os.path.exists(tmp):
            os.remove(tmp)


def _serve_until_interrupted() -> None:
    """Keep the gRPC and web servers up (they live in this process) until Ctrl-C."""
    import signal
    import time

    def stop(signum, frame):
        raise KeyboardInterrupt

    # SIGTERM stops it as Ctrl-C does (a server started with nohup or & ignores SIGINT).
    signal.signal(signal.SIGTERM, stop)
    try:  # the message inside: a Ctrl-C right after it must land in this handler
        print("semanticflow: serving the recording; press Ctrl-C to stop", flush=True)
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
