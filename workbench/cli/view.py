"""``semanticflow view``: the Viser viewer of one scene (see docs/viewer.md)."""

from __future__ import annotations

import argparse
import signal
import time
from pathlib import Path

from semanticflow_core.errors import InputError

from ..ports import add_bind_arg, bind_of
from .common import add_drop_invalid


def register(sub) -> None:
    p = sub.add_parser(
        "view", help="browse a scene's frames, layers and coarse thresholds in a Viser viewer"
    )
    p.add_argument("scene", type=Path, help="the scene file (.h5)")
    p.add_argument("--checkpoint", type=Path, help="a trained model: flow, labels, losses, EPE")
    p.add_argument(
        "--pred", type=Path, help="a predictions file (infer's) instead of a model: its flow, "
        "instances and tracks (colour by 'predicted track'; a click shows the track)",
    )  # fmt: skip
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
    add_bind_arg(p, "listen on")
    p.add_argument("--port", type=int, default=8080, help="port to listen on (default %(default)s)")
    add_drop_invalid(p)
    p.set_defaults(func=run)


def check_input_files(scenes=(), checkpoints=(), labels=()) -> None:
    """Refuse a missing input file in a blink: before torch, viser or streamlit is
    imported (seconds), not after, in the words of the readers that would refuse it
    later. None entries are skipped."""
    for path in checkpoints:
        if path is None:
            continue
        if path.is_dir():
            inside = "; best.pt is in it" if (path / "best.pt").is_file() else ""
            raise InputError(path, f"a folder, not a checkpoint file (a .pt){inside}")
        if not path.is_file():
            raise InputError(path, "no such checkpoint")
    for path in scenes:
        if path is None:
            continue
        if not path.exists():
            raise InputError(path, "no such file")
        if not path.is_file():
            raise InputError(path, "not a file")
    for path in labels:
        if path is None:
            continue
        if path.is_dir():
            raise InputError(path, "a folder, not a label file (SCENE.labels.h5)")
        if not path.is_file():
            raise InputError(path, "no such label file")


def run(args: argparse.Namespace) -> int:
    from ..ports import check_port, warn_if_exposed

    check_input_files([args.scene], [args.checkpoint, args.compare], [args.labels])
    host, flag = bind_of(args)
    warn_if_exposed(host, flag)
    check_port(host, args.port, flag)  # before the slow loading, so a taken port fails fast
    from semanticflow_core.data import open_scene

    from ..viewer.server import import_viser

    import_viser()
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

    app = ViewerApp(scene, model, labels, args.frame, args.context, host, args.port,
                    compare=compare, predictions=args.pred)  # fmt: skip
    url = f"http://{host}:{app.server.get_port()}"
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
