"""``semanticflow demo``: the main job on a folder of scenes (``make demo``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from semanticflow_core.errors import InputError

from .common import frames_text, rerun_exe


def register(sub) -> None:
    d = sub.add_parser("demo", help="the main job on a folder of scenes (used by make demo)")
    d.add_argument("data", type=Path, nargs="?", default=Path("sample_logs"))
    d.add_argument("--out", type=Path, default=Path("demo_out"))
    d.add_argument(
        "--checkpoint",
        type=Path,
        help="a trained model to run and score (make demo passes the shipped checkpoints/tiny.pt)",
    )
    d.set_defaults(func=demo)


def demo(args: argparse.Namespace) -> int:
    """The main job on a folder of scenes: each scene's summary and ground-truth statistics,
    a top-down picture, and the coarse pseudo-labels with their quality report."""
    from semanticflow_core.coarse.config import CoarseConfig
    from semanticflow_core.coarse.labels_file import open_labels
    from semanticflow_core.coarse.report import quality_report
    from semanticflow_core.data import open_scene, scene_files
    from semanticflow_core.data.summary import summarize

    from ..plots import topdown_png
    from ..rerun_log.setup import Sink
    from .data import format_summary
    from .label import format_report, label_one
    from .log import log_scene

    if not Path(args.data).is_dir():
        raise InputError(args.data, "no scene files (*.h5) here; run 'make sample-logs'")
    try:
        scenes = scene_files(args.data)
    except InputError:
        raise InputError(args.data, "no scene files (*.h5) here; run 'make sample-logs'") from None
    cfg = CoarseConfig()
    for path in scenes:
        with open_scene(path) as scene:
            print(format_summary(summarize(scene)))
            if scene.num_pairs:
                k = scene.num_pairs // 2
                png = Path(args.out) / f"{path.stem}_topdown.png"
                topdown_png(scene.pair(k), png, title=f"{path.name}, frame {k}")
                print(f"picture      {png}")
        labels = Path(args.out) / f"{path.stem}.labels.h5"
        status, _, seconds = label_one(path, labels, cfg, force=False, show_progress=True)
        print(f"pseudo-labels {labels} ({status})")
        with open_scene(path) as scene:
            rep = quality_report(scene, open_labels(labels, scene))
        if rep is not None:
            print("\ncoarse pseudo-labels against ground truth:\n")
            print(format_report(rep.summary()))
        if args.checkpoint is not None:
            print("\n" + flow_table(path, args.checkpoint))
        print()
    rrds = [str(Path(args.out) / f"{p.stem}.rrd") for p in scenes]
    for path, rrd in zip(scenes, rrds, strict=True):
        n = log_scene(path, Sink.file(rrd), checkpoint=args.checkpoint)
        print(f"recording    {rrd} ({frames_text(n)})")
    print(f"\nstep through every stage in Rerun: {rerun_exe()} {' '.join(rrds)}")
    return 0


def flow_table(scene_path: Path, checkpoint: Path) -> str:
    """3-way EPE of the trained model beside the ego-motion-only flow, as markdown."""
    from semanticflow_core.data import open_scene
    from semanticflow_core.eval.scoring import ego_only, score_scene
    from semanticflow_core.model.infer import predict_pair
    from semanticflow_core.train.checkpoint import load_model

    model, cfg, state = load_model(checkpoint)

    def model_flow(pair):
        return predict_pair(model, pair, cfg.inference_crop_m, cfg.data.remove_ground).flow

    rows = []
    with open_scene(scene_path) as scene:
        for name, fn in (
            (f"SemanticFlow {cfg.preset} (step {state['step']})", model_flow),
            ("ego motion only", ego_only),
        ):
            s = score_scene(scene, fn).summary()
            rows.append(
                f"| {name} | {s['bs']:.4f} | {s['fs']:.4f} | {s['fd']:.4f} | {s['three_way']:.4f} |"
            )
    head = [
        "3-way EPE (m), 70 m box, ground excluded:",
        "",
        "| flow | BS | FS | FD | 3-way |",
        "|---|---:|---:|---:|---:|",
    ]
    return "\n".join(head + rows)
