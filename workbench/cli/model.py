"""``semanticflow train``, ``infer``, ``select``, ``export-checkpoint`` and ``curves``."""

from __future__ import annotations

import argparse
from pathlib import Path

from semanticflow_core.config import field_choices
from semanticflow_core.errors import InputError

from .common import Bar, add_drop_invalid, find_scenes, frames_text

#: Validation interval when ``--val`` is given and the config sets none.
VAL_EVERY = 250


def register(sub) -> None:
    from semanticflow_core.train.config import PRESETS, TrainConfig  # torch-free

    t = sub.add_parser("train", help="train SemanticFlow (self-supervised or supervised)")
    t.add_argument(
        "--data",
        type=Path,
        nargs="+",
        required=True,
        help="scene files or folders of them (pooled)",
    )
    t.add_argument(
        "--data-share",
        type=float,
        nargs="+",
        metavar="SHARE",
        help="the share of training pairs drawn from each --data root, in order (e.g. "
        "--data sim/ kitti.h5 --data-share 0.7 0.3); default: every pair alike",
    )
    t.add_argument("--preset", default="tiny", help=f"one of: {', '.join(PRESETS)}")
    t.add_argument("--config", type=Path, help="a TrainConfig as JSON (instead of --preset)")
    t.add_argument("--out", type=Path, required=True, help="run folder")
    t.add_argument("--steps", type=int, help="override the preset's number of steps")
    t.add_argument("--resume", action="store_true", help="continue the run in --out")
    t.add_argument(
        "--init",
        type=Path,
        metavar="CHECKPOINT",
        help="start from these network weights (fine-tuning; the network must match)",
    )
    t.add_argument(
        "--teacher",
        type=Path,
        metavar="CHECKPOINT",
        help="distil this model's refined, verified flow into the student beside the "
        'self-supervised terms (docs/model.md, "Distillation")',
    )
    t.add_argument("--device", help="cpu, cuda, cuda:1 ... (default: cuda when present)")
    t.add_argument(
        "--val",
        type=Path,
        nargs="+",
        help="validation scenes with ground truth (files or folders, pooled), scored every "
        "--val-every steps into metrics.jsonl; the best is kept as best.pt",
    )
    t.add_argument(
        "--val-every",
        type=int,
        help=f"override the config's val_every (default {VAL_EVERY} with --val)",
    )
    t.add_argument(
        "--rerun",
        nargs="?",
        const="",
        metavar="SINK",
        help="live view in Rerun: loss curves, and a validation frame's predictions every "
        "--rerun-every steps; SINK: nothing (spawn a viewer), OUT.rrd, or a rerun+http:// URL",
    )
    t.add_argument("--rerun-every", type=int, default=50, help="steps between predictions")
    t.add_argument("--rerun-val", type=Path, help="validation scene (default: the first one)")
    t.add_argument("--rerun-frame", type=int, help="validation frame (default: the middle)")
    t.set_defaults(func=train)

    i = sub.add_parser(
        "infer",
        help="predict flow, mask labels and moving instances for a scene",
        description="Writes flow, label (argmax of the masks), instance (the mask head's "
        "foreground grouped by distance and flow, docs/model.md) and their scores per frame.",
    )
    i.add_argument("scene", type=Path)
    i.add_argument("--checkpoint", type=Path, required=True)
    i.add_argument("--out", type=Path, required=True, help="predictions file (.h5)")
    i.add_argument("--preset", help="refuse a checkpoint from another preset")
    i.add_argument("--device", default="cpu")
    i.add_argument(
        "--refine",
        choices=("rigid",),
        help="rigid: replace each moving instance's flow by an ICP fit seeded by it",
    )
    i.add_argument(
        "--gate",
        choices=("off", "foreground", "instance", "verified"),
        default="off",
        help="do no harm: keep the network's residual flow only where its mask head calls "
        "the point foreground, or on its moving instances, or (verified) on its foreground "
        "and the instances whose motion explains t+1 better than standing still; elsewhere "
        "the ego flow "
        "(docs/model.md; default %(default)s)",
    )
    i.add_argument(
        "--walkers",
        action="store_true",
        help="give the slow movers the network leaves still (walking people) their motion "
        "and an instance: person-sized clusters off its instances, fitted to the 4 frames "
        'on each side (docs/model.md, "Walkers")',
    )
    add_drop_invalid(i)
    i.set_defaults(func=infer, outputs=("out",))

    e = sub.add_parser(
        "export-checkpoint", help="a shippable checkpoint: weights and config, no optimizer state"
    )
    e.add_argument("src", type=Path)
    e.add_argument("dst", type=Path)
    e.set_defaults(func=export, outputs=("dst",))

    sel = sub.add_parser(
        "select",
        help="score runs' saved checkpoints on validation scenes and export the best",
        description="Scores every ckpt_*.pt of the run folders (or the checkpoint files) "
        "given with training's validation scores and exports the lowest --key to --out.",
    )
    sel.add_argument("runs", type=Path, nargs="+", help="run folders or checkpoint files")
    sel.add_argument(
        "--val",
        type=Path,
        nargs="+",
        required=True,
        help="validation scenes with ground truth (files or folders, pooled)",
    )
    sel.add_argument("--out", type=Path, required=True, help="the best checkpoint, exported")
    sel.add_argument(
        "--key",
        choices=field_choices(TrainConfig, "select_by"),
        default=TrainConfig().select_by,
        help="the score that picks (lower is better; default %(default)s)",
    )
    sel.add_argument(
        "--pairs", type=int, default=3, help="first pairs per scene, 0 = all (default %(default)s)"
    )
    sel.add_argument("--json", type=Path, help="also write every candidate's scores here")
    sel.add_argument("--device", default="cpu")
    sel.set_defaults(func=select, outputs=("out", "json"))

    c = sub.add_parser("curves", help="draw training runs' learning curves into a PNG")
    c.add_argument("runs", type=Path, nargs="+", help="run folders (with metrics.jsonl)")
    c.add_argument("--out", type=Path, required=True, help="output .png")
    c.add_argument("--smooth", type=int, default=50, help="moving-average window (steps)")
    c.set_defaults(func=curves, outputs=("out",))


def _config(args: argparse.Namespace):
    import dataclasses

    from semanticflow_core.train.config import TrainConfig, preset

    if args.resume and (args.out / "config.json").is_file() and not args.config:
        cfg = TrainConfig.load(args.out / "config.json")
    elif args.config:
        cfg = TrainConfig.load(args.config)
    else:
        cfg = preset(args.preset)
    if args.steps is not None:
        cfg = dataclasses.replace(cfg, steps=args.steps)
    if getattr(args, "init", None) is not None:
        cfg = dataclasses.replace(cfg, init=str(args.init))
    if getattr(args, "teacher", None) is not None:
        cfg = dataclasses.replace(cfg, teacher=str(args.teacher))
    if getattr(args, "data_share", None) is not None:
        cfg = dataclasses.replace(cfg, data_shares=tuple(args.data_share))
    if getattr(args, "val_every", None) is not None:
        cfg = dataclasses.replace(cfg, val_every=args.val_every)
    elif getattr(args, "val", None) is not None and not cfg.val_every:
        cfg = dataclasses.replace(cfg, val_every=VAL_EVERY)
    return cfg


def train(args: argparse.Namespace) -> int:
    import os

    from tqdm import tqdm

    from semanticflow_core.train.loop import train as run

    cfg = _config(args)
    quiet = int(os.environ.get("RANK", "0")) != 0
    # a folder's sidecars and predictions are skipped with a note, and a broken member
    # with its error line: training goes on with the rest and exits 2 at the end
    scenes, broken = find_scenes(args.data)
    data = [r for r in args.data if r.is_dir() or r in scenes]
    live = None if quiet or args.rerun is None else _live_view(args, cfg)
    bar = None if quiet else Bar(f"train {cfg.preset}", unit="step", leave=True)

    def both(step: int, total: int, logs: dict) -> None:
        if bar is not None:
            terms = {k: f"{v:.3f}" for k, v in logs.items() if k not in ("step", "seconds")}
            bar(step, total, terms)
        if live is not None:
            live.progress(step, total, logs)

    try:
        res = run(
            cfg,
            data,
            args.out,
            resume=args.resume,
            device=args.device,
            progress=both,
            message=None if quiet else tqdm.write,
            on_step=None if live is None else live.on_step,
            val_data=args.val,
            skip_broken=True,
        )
    finally:
        if bar is not None:
            bar.close()
        if live is not None:
            live.rec.flush()
            live.rec.disconnect()
    if not quiet:
        print(
            f"run {res.run_dir}: {res.steps} steps, final loss {res.final_loss:.4f}"
            + ("" if res.ddp_identical is None else f", ranks identical: {res.ddp_identical}")
        )
    return 2 if broken else 0


def _live_view(args: argparse.Namespace, cfg):
    from semanticflow_core.data.scene import Scene, pooled_scene_files

    from ..rerun_log.live import LiveView, open_live_stream

    val = args.rerun_val or pooled_scene_files(args.data)[0]
    with Scene(val) as s:
        frame = args.rerun_frame if args.rerun_frame is not None else s.num_pairs // 2
    device = args.device or "cpu"
    rec = open_live_stream(args.rerun or None)
    try:
        return LiveView(rec, cfg, val, frame, args.rerun_every, device)
    except BaseException:
        rec.disconnect()
        raise


def infer(args: argparse.Namespace) -> int:
    import json

    from .view import check_input_files

    check_input_files([args.scene], [args.checkpoint])  # before torch loads (seconds)
    from semanticflow_core.data import open_scene
    from semanticflow_core.data.scene import file_sha256, scene_marks
    from semanticflow_core.model.gate import GateConfig
    from semanticflow_core.model.infer import infer_scene
    from semanticflow_core.model.instances import InstanceConfig
    from semanticflow_core.model.refine import RefineConfig
    from semanticflow_core.model.walkers import WalkerConfig
    from semanticflow_core.train.checkpoint import load_model

    model, cfg, state = load_model(args.checkpoint, args.device, preset=args.preset)
    walkers = WalkerConfig() if args.walkers else None
    with open_scene(args.scene, args.drop_invalid) as scene:
        if scene.num_pairs == 0:
            raise InputError(args.scene, "the scene has only one frame; a pair needs two")
        bar = Bar("infer")
        try:
            n = infer_scene(
                model,
                scene,
                args.out,
                cfg.inference_crop_m,
                cfg.data.remove_ground,
                {
                    "checkpoint": str(args.checkpoint),
                    "preset": cfg.preset,
                    "config_digest": cfg.digest(),
                    "step": state["step"],
                    "scene": scene.path.name,
                    "kind": "semanticflow-predictions",
                    "refine": args.refine or "none",
                    "gate": args.gate,
                    "walkers": json.dumps(walkers.to_dict()) if walkers else "off",
                    "instances": json.dumps(InstanceConfig().to_dict()),
                    "checkpoint_sha256": file_sha256(args.checkpoint)[:16],
                    **scene_marks(scene),
                },
                device=args.device,
                progress=bar,
                coarse=cfg.coarse,
                refine=RefineConfig() if args.refine == "rigid" else None,
                gate=GateConfig(mode=args.gate),
                walkers=walkers,
            )
        finally:
            bar.close()
    print(f"wrote {args.out} ({frames_text(n)})")
    return 0


def export(args: argparse.Namespace) -> int:
    from semanticflow_core.train.checkpoint import export_checkpoint

    out = export_checkpoint(args.src, args.dst)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")
    return 0


def select(args: argparse.Namespace) -> int:
    import json

    from semanticflow_core.atomic import atomic_path
    from semanticflow_core.data.scene import scene_files
    from semanticflow_core.train.checkpoint import export_checkpoint
    from semanticflow_core.train.select import candidates, select_checkpoint

    if args.pairs < 0:
        raise InputError("--pairs", f"must be 0 (all) or more, got {args.pairs}")
    paths = candidates(args.runs)
    scenes = [s for v in args.val for s in scene_files(v)]  # a scene twice scores the same
    bar = Bar("select", unit="checkpoint")
    try:
        sel = select_checkpoint(paths, scenes, args.key, args.pairs, args.device, progress=bar)
    finally:
        bar.close()
    cols = ("three_way", "bs", "fs", "fd", "dynamic_iou", "pq", "f1")
    width = max(len(str(c.path)) for c in sel.candidates)
    print(f"{'checkpoint':<{width}}  {'step':>6}  " + "  ".join(f"{c:>11}" for c in cols))
    for c in sel.candidates:
        mark = "  <- best" if c is sel.best else ""
        vals = "  ".join(f"{c.scores[f'val/{k}']:>11.4f}" for k in cols)
        print(f"{str(c.path):<{width}}  {c.step:>6}  {vals}{mark}")
    out = export_checkpoint(sel.best.path, args.out)
    if args.json is not None:
        rows = [{"path": str(c.path), "step": c.step, **c.scores} for c in sel.candidates]
        doc = {"key": f"val/{sel.key}", "val": [str(s) for s in scenes], "pairs": args.pairs,
               "best": str(sel.best.path), "candidates": rows}  # fmt: skip
        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(doc, indent=2) + "\n")
    best = sel.best.scores[f"val/{sel.key}"]
    print(f"best: {sel.best.path} (step {sel.best.step}, val/{sel.key} {best:.4f}); wrote {out}")
    return 0


def curves(args: argparse.Namespace) -> int:
    from ..curves import curves_png, read_metrics

    if args.smooth < 1:
        raise InputError("--smooth", f"must be at least 1, got {args.smooth}")
    for r in args.runs:
        read_metrics(r)  # fail before drawing anything
    curves_png(args.runs, args.out, args.smooth)
    print(f"wrote {args.out}")
    return 0
