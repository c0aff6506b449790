"""``semanticflow tune``: the Streamlit app for tuning the coarse-stage thresholds."""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
from pathlib import Path

from semanticflow_core.errors import InputError

from ..ports import add_bind_arg, bind_of, check_port, warn_if_exposed

APP = Path(__file__).resolve().parent.parent / "tune" / "app.py"


def register(sub) -> None:
    p = sub.add_parser(
        "tune",
        help="Streamlit app: tune the coarse-stage thresholds against the ground truth",
    )
    p.add_argument(
        "--data", type=Path, default=Path("sample_logs"), help="folder of scene files (.h5)"
    )
    add_bind_arg(p, "serve on")
    p.add_argument("--port", type=int, default=8501, help="port to serve on (default %(default)s)")
    p.set_defaults(func=run)


def streamlit_command(data: Path, host: str, port: int) -> list[str]:
    """The ``streamlit run`` command line (headless unless there is a display to open)."""
    headless = "false" if os.environ.get("DISPLAY") else "true"
    return [
        sys.executable, "-m", "streamlit", "run", str(APP),
        "--server.headless", headless,
        "--server.address", host,
        "--server.port", str(port),
        "--browser.gatherUsageStats", "false",
        "--client.toolbarMode", "minimal",
        "--", "--data", str(data),
    ]  # fmt: skip


def run(args: argparse.Namespace) -> int:
    # A missing folder or one without scenes fails before the app (and torch) starts;
    # semanticflow_core.data imports neither torch nor streamlit.
    from .common import find_scenes

    if not args.data.exists():
        raise InputError(args.data, "no such folder")
    if not args.data.is_dir():
        raise InputError(args.data, "not a folder (give the folder holding the scene files)")
    find_scenes([args.data])  # its note and a line per broken file; the app lists the rest
    host, flag = bind_of(args)
    warn_if_exposed(host, flag)
    check_port(host, args.port, flag)
    if importlib.util.find_spec("streamlit") is None or importlib.util.find_spec("plotly") is None:
        raise InputError(
            "semanticflow tune", "needs streamlit and plotly: pip install -e '.[viewers]'"
        )
    print(f"tune: http://{host}:{args.port}  (data {args.data}; Ctrl-C stops)", flush=True)
    cmd = streamlit_command(args.data.resolve(), host, args.port)
    # Become the server (no child to forward Ctrl-C or SIGTERM to, none left behind).
    os.execv(cmd[0], cmd)
    return 0  # not reached
