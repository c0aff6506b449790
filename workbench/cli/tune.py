"""``semanticflow tune``: the Streamlit app for tuning the coarse-stage thresholds."""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
from pathlib import Path

from semanticflow_core.errors import InputError

from ..ports import check_port, warn_if_exposed

APP = Path(__file__).resolve().parent.parent / "tune" / "app.py"


def register(sub) -> None:
    p = sub.add_parser(
        "tune",
        help="Streamlit app: tune the coarse-stage thresholds against the ground truth",
    )
    p.add_argument(
        "--data", type=Path, default=Path("sample_logs"), help="folder of scene files (.h5)"
    )
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default %(default)s)")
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
    from ..tune.compute import scene_files

    scene_files(args.data)  # a missing folder or one without scenes: fail before starting
    warn_if_exposed(args.host)
    check_port(args.host, args.port)
    if importlib.util.find_spec("streamlit") is None or importlib.util.find_spec("plotly") is None:
        raise InputError(
            "semanticflow tune", "needs streamlit and plotly: pip install -e '.[viewers]'"
        )
    print(f"tune: http://{args.host}:{args.port}  (data {args.data}; Ctrl-C stops)", flush=True)
    cmd = streamlit_command(args.data.resolve(), args.host, args.port)
    # Become the server (no child to forward Ctrl-C or SIGTERM to, none left behind).
    os.execv(cmd[0], cmd)
    return 0  # not reached
