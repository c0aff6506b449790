"""Importing rerun, and opening a recording stream from rerun's standard script flags."""

from __future__ import annotations

import argparse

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


def add_args(parser: argparse.ArgumentParser) -> None:
    """rerun's standard script arguments (``rr.script_add_args``) plus ``--spawn``.

    Without rerun the parser gets none, so every other command still works and ``log``
    fails with the install hint when it runs.
    """
    try:
        rr = import_rerun()
    except InputError:
        return
    rr.script_add_args(parser)
    parser.add_argument("--spawn", action="store_true", help="Spawn a Rerun viewer (the default "
                        "when no other sink is given and not --headless)")  # fmt: skip


def check_sink(args: argparse.Namespace) -> None:
    """Refuse a ``--save`` path that cannot be written, or ``--serve`` ports that are
    taken (rerun's gRPC 9876 and web 9090), before any work is done."""
    import os

    sinks = ("save", "serve", "connect", "url", "stdout", "headless")
    if not any(getattr(args, k, None) for k in sinks):
        # rerun's default is to spawn a viewer; on a machine without a screen that
        # would log into nothing, so say what to use instead.
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise InputError("--spawn", "no display to open a viewer on: use --save OUT.rrd, "
                             "--serve or --connect")  # fmt: skip
    if getattr(args, "serve", False):
        from ..ports import check_port

        for port in (SERVE_GRPC_PORT, SERVE_WEB_PORT):
            check_port("0.0.0.0", port)
    if args.save:
        from pathlib import Path

        out = Path(args.save)
        if out.suffix != ".rrd":
            raise InputError(out, "a recording is saved as .rrd")
        if not out.parent.is_dir():
            raise InputError(out, "its folder does not exist")


def open_stream(args: argparse.Namespace, blueprint, recording_id: str | None = None):
    """The recording stream the flags ask for (``rr.script_setup``'s choice of sink).

    ``--save`` writes to a temporary name that :func:`close_stream` renames, so an
    interrupted run leaves no half recording behind.
    """
    rr = import_rerun()
    check_sink(args)
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    if args.stdout:
        rec.stdout(default_blueprint=blueprint)
    elif args.serve:
        uri = rec.serve_grpc(default_blueprint=blueprint)
        rr.serve_web_viewer(open_browser=False, connect_to=uri)
        from urllib.parse import quote

        print(
            f"semanticflow: web viewer at http://localhost:9090/?url={quote(uri, safe='')}",
            flush=True,
        )
    elif args.connect or args.url:
        rec.connect_grpc(args.url, default_blueprint=blueprint)
    elif args.save:
        rec.save(_partial(args.save), default_blueprint=blueprint)
    elif args.spawn or not args.headless:
        rec.spawn(default_blueprint=blueprint)
    return rec


def _partial(path: str) -> str:
    return f"{path}.partial"


def close_stream(rec, args: argparse.Namespace, ok: bool) -> None:
    """Flush and close; a saved recording is renamed into place only when ``ok``."""
    import os

    rec.flush()
    if ok and getattr(args, "serve", False):
        _serve_until_interrupted()
    rec.disconnect()
    if args.save:
        tmp = _partial(args.save)
        if ok and os.path.exists(tmp):
            os.replace(tmp, args.save)
        elif os.path.exists(tmp):
            os.remove(tmp)


def _serve_until_interrupted() -> None:
    """Keep the gRPC and web servers up (they live in this process) until Ctrl-C."""
    import time

    print("semanticflow: serving the recording; press Ctrl-C to stop", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
