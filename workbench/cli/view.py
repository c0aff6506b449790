"""``semanticflow view``: the Viser viewer of one scene (see docs/viewer.md)."""

from __future__ import annotations

import argparse
import signal
import time
from pathlib import Path

from semanticflow_core.errors import InputError

from .common import add_drop_invalid


def register(sub) -> None:
    p = sub.add_parser(
        "view", help="browse a scene's frames, layers and coarse thresholds in a Viser viewer"
    )
    p.add_argument("scene", type=Path, help="the scene file (.h5)")
    p.add_argument("--checkpoint", type=Path, help="a trained model: flow, labels, losses, EPE")
    p.add_argument("--compare", type=Path, metavar="B.pt", help="model B: flip the layers "
                   "between A (--checkpoint), B and the delta colouring B − A")  # fmt: skip
    p.add_argument("--preset", help="refuse a checkpoint from another preset")
    p.add_argument(
        "--labels", type=Path, help="a label sidecar (default: coarse labels computed on the fly)"
    )
    p.add_argument(
        "--frame", type=int, default=0, help="the frame shown first (default %(default)s)"
    )
    p.add_argument(
        "--context",
        type=int,
        default=2,
        help="frames each side the coarse stage sees when it labels on the fly "
        "(default %(default)s)",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default %(default)s)")
    p.add_argument("--port", type=int, default=8080, help="port to listen on (default %(default)s)")
    add_drop_invalid(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from semanticflow_core.data import open_scene

    from ..ports import check_port, warn_if_exposed
    from ..viewer.server import import_viser

    import_viser()
    warn_if_exposed(args.host)
    check_port(args.host, args.port)  # before the slow loading, so a taken port fails fast
    if args.context < 0:
        raise InputError("--context", f"must be >= 0, got {args.context}")
    scene = open_scene(args.scene, args.drop_invalid)
    labels = model = compare = None
    if args.compare is not None and args.checkpoint is None:
        raise InputError("--compare", "needs model A: --checkpoint A.pt")
    if args.labels is not None:
        from semanticflow_core.coarse.labels_file import open_labels

        labels = open_labels(args.labels, scene)
    if args.checkpoint is not None:
        from semanticflow_core.inspect import load_setup

        model = load_setup(args.checkpoint, preset=args.preset)
        if args.compare is not None:
            compare = load_setup(args.compare, preset=args.preset)
    elif args.preset is not None:
        raise InputError("--preset", "only applies with --checkpoint")
    from ..viewer import ViewerApp

    app = ViewerApp(scene, model, labels, args.frame, args.context, args.host, args.port,
                    compare=compare)  # fmt: skip
    url = f"http://{args.host}:{app.server.get_port()}"
    print(f"semanticflow view: serving {args.scene.name} at {url} (Ctrl-C to stop)", flush=True)
    # SIGTERM stops as Ctrl-C does (dufomap installs a handler that dumps a stack trace).
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
    return 0


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt
