"""The ``semanticflow`` command line.

User errors (:class:`InputError`) print one line and exit 2, without a traceback.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

from semanticflow_core import __version__
from semanticflow_core.atomic import check_output_file
from semanticflow_core.errors import InputError

from . import commands, curves, eval_cmd, label, log_cmd, model_cmds, tune_cmd, view_cmd


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="semanticflow",
        description="SemanticFlow: self-supervised scene flow and instance segmentation "
        "of LiDAR point clouds, and the workbench to debug it.",
    )
    p.add_argument("--version", action="version", version=f"semanticflow {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("simulate", help="simulate LiDAR traffic scenes with exact ground truth")
    s.add_argument("out_dir", type=Path, help="folder for scene_000.h5, scene_001.h5, ...")
    s.add_argument("--scenes", type=int, default=1, help="number of scenes (default 1)")
    s.add_argument(
        "--config",
        type=Path,
        help="a SimConfig as JSON (any field: density, counts, speeds); flags override it",
    )
    s.add_argument("--frames", type=int, help="frames per scene (default 20)")
    s.add_argument("--seed", type=int, help="random seed (default 0)")
    s.add_argument("--beams", type=int, help="LiDAR beams (default 32)")
    s.add_argument("--azimuth-steps", type=int, help="firings per revolution (default 1800)")
    s.add_argument(
        "--sensor", help="a named LiDAR close to a dataset's: vlp32 (default), av2, kitti"
    )
    s.add_argument(
        "--vary",
        action="store_true",
        help="draw each scene's sensor, noise, traffic density and speeds from its seed "
        "(training data)",
    )
    s.set_defaults(func=commands.simulate)

    c = sub.add_parser("convert", help="convert a dataset log into a scene file")
    csub = c.add_subparsers(dest="dataset", required=True, metavar="DATASET")
    av2 = csub.add_parser("av2", help="an Argoverse 2 sensor-dataset log")
    av2.add_argument("log_dir", type=Path, help="the log folder (with sensors/lidar/)")
    av2.add_argument("out", type=Path, help="output scene file (.h5)")
    av2.set_defaults(func=commands.convert_av2, outputs=("out",))
    kitti = csub.add_parser("kitti", help="a KITTI odometry sequence (velodyne/*.bin, poses)")
    kitti.add_argument("seq_dir", type=Path, help="the sequence folder (with velodyne/)")
    kitti.add_argument("out", type=Path, help="output scene file (.h5)")
    kitti.add_argument("--poses", type=Path, help="cam0 poses (default: SEQ/../../poses/<SEQ>.txt)")
    kitti.add_argument("--calib", type=Path, help="calib.txt with Tr (default: SEQ/calib.txt)")
    kitti.set_defaults(func=commands.convert_kitti, outputs=("out",))

    i = sub.add_parser("info", help="print a scene's summary and ground-truth statistics")
    i.add_argument("scene", type=Path)
    i.add_argument(
        "--metadata-only",
        action="store_true",
        help="do not read frames (no validation, no ground-truth statistics)",
    )
    i.set_defaults(func=commands.info)

    pl = sub.add_parser("plot", help="write a top-down picture of one frame and its flow")
    pl.add_argument("scene", type=Path)
    pl.add_argument("--frame", type=int, default=0, help="frame index (default 0)")
    pl.add_argument("--out", type=Path, required=True, help="output .png")
    pl.add_argument("--extent", type=float, default=50.0, help="half width of the view (m)")
    pl.add_argument(
        "--pred",
        type=Path,
        help="predictions file (semanticflow infer): draw where its flow is wrong instead",
    )
    pl.add_argument(
        "--instances",
        action="store_true",
        help="with --pred: draw the true moving objects, the mask argmax and the predicted "
        "instances instead of the flow error",
    )
    pl.set_defaults(func=commands.plot, outputs=("out",))

    label.add_parser(sub)
    model_cmds.add_parsers(sub)
    curves.add_parser(sub)
    eval_cmd.add_parser(sub)
    eval_cmd.add_bench_parser(sub)
    __import__("workbench.review_cmd", fromlist=["add_parser"]).add_parser(sub)
    tune_cmd.add_parser(sub)
    view_cmd.add_parser(sub)
    log_cmd.add_parser(sub)

    d = sub.add_parser("demo", help="the main job on a folder of scenes (used by make demo)")
    d.add_argument("data", type=Path, nargs="?", default=Path("sample_logs"))
    d.add_argument("--out", type=Path, default=Path("demo_out"))
    d.add_argument(
        "--checkpoint",
        type=Path,
        help="a trained model to run and score (make demo passes the shipped checkpoints/tiny.pt)",
    )
    d.set_defaults(func=commands.demo)
    return p


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"semanticflow: warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    warnings.showwarning = _one_line_warning
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        for name in getattr(args, "outputs", ()):  # refuse before hours of work, not after
            check_output_file(getattr(args, name))
        return func(args) or 0
    except InputError as e:
        print(f"semanticflow: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("semanticflow: interrupted (no partial output was left)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
