"""``semanticflow label``: coarse pseudo-labels into a sidecar, with a quality report."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from semanticflow_core.errors import InputError

from .batch import add_ray_flag
from .common import Bar, add_coarse_flags, add_drop_invalid, coarse_config


def register(sub) -> None:
    p = sub.add_parser("label", help="coarse pseudo-labels (ψ, clusters, F_ego) into a sidecar")
    p.add_argument(
        "scenes", type=Path, nargs="+", help="scene files (.h5) or folders of them (a dataset)"
    )
    add_coarse_flags(p)
    p.add_argument(
        "--out",
        type=Path,
        help="label file (one scene) or folder (several); "
        "default: SCENE.labels.h5 beside each scene",
    )
    p.add_argument(
        "--report",
        action="store_true",
        help="score the labels against the scene's ground truth (markdown table)",
    )
    p.add_argument("--json", type=Path, help="write the report as JSON here")
    p.add_argument("--jobs", type=int, default=1, help="label this many scenes in parallel")
    add_ray_flag(p)
    p.add_argument("--force", action="store_true", help="relabel even when up to date")
    add_drop_invalid(p)
    p.set_defaults(func=run, outputs=("json",))


def _out_path(scene: Path, out: Path | None, many: bool) -> Path:
    from semanticflow_core.coarse.labels_file import default_labels_path

    if out is None:
        return default_labels_path(scene)
    if many:
        return out / default_labels_path(scene).name
    return out


def label_one(
    scene_path: Path, out: Path, cfg, force: bool, show_progress: bool, drop_invalid: bool = False
) -> tuple[str, Path, dict]:
    """Label one scene (in this process) with ``cfg`` (a CoarseConfig). Returns (status,
    path, seconds per stage)."""
    from semanticflow_core.coarse.labels_file import up_to_date, write_labels
    from semanticflow_core.coarse.pipeline import label_scene
    from semanticflow_core.data import Scene

    with Scene(scene_path, drop_invalid) as scene:  # run() warned of dropped points
        if not force and up_to_date(out, scene, cfg):
            return "up to date", out, {}
        passes = ("pass 1/2", "pass 2/2")
        bar = Bar(f"label {scene_path.name}", passes) if show_progress else None
        try:
            seconds = write_labels(out, scene, label_scene(scene, cfg, progress=bar), cfg)
        finally:
            if bar:
                bar.close()
    return "labelled", out, seconds


def run(args: argparse.Namespace) -> int:
    from semanticflow_core.atomic import atomic_path
    from semanticflow_core.coarse.labels_file import open_labels, up_to_date
    from semanticflow_core.coarse.report import quality_report
    from semanticflow_core.data import Scene, open_scene
    from semanticflow_core.data.scene import scene_files

    from .batch import report_failures, run_batch

    cfg = coarse_config(args.config, args.preset)
    if args.jobs < 1:
        raise InputError("--jobs", f"must be at least 1, got {args.jobs}")
    scenes = [s for root in args.scenes for s in scene_files(root)]  # a folder: its scenes
    many = len(scenes) > 1
    if many and args.out is not None and args.out.suffix == ".h5":
        raise InputError(args.out, "with several scenes --out must be a folder")
    jobs = [(s, _out_path(s, args.out, many)) for s in scenes]
    results, todo = [], []
    for s, o in jobs:  # fail before any work on a bad argument
        # a sidecar caught by a glob, or no scene at all; the dropped points' warning
        with open_scene(s, args.drop_invalid) as scene:
            if not args.force and up_to_date(o, scene, cfg):  # no worker, no Ray for it
                results.append(("up to date", o, {}))
            else:
                todo.append((s, o))
    batch = None
    if not many and args.ray is None:  # one scene: its own bar, frames per pass
        results += [label_one(s, o, cfg, args.force, True, args.drop_invalid) for s, o in todo]
    elif todo:  # a dataset: one bar over the scenes, and a failed scene does not stop the rest
        work = [(s, o, cfg, args.force, False, args.drop_invalid) for s, o in todo]
        batch = run_batch(label_one, work, args.jobs, "label", "scene", args.ray)
        results += batch.done
    for status, path, seconds in sorted(results, key=lambda r: str(r[1])):
        note = "nothing to do" if status == "up to date" else _fmt_seconds(seconds)
        print(f"{status}: {path} (config {cfg.digest()}) {note}")
    failures = 0 if batch is None else report_failures(batch, len(jobs), "scenes")
    finished = {path for _, path, _ in results}
    if args.report or args.json:
        reports = {}
        for s, o in (job for job in jobs if job[1] in finished):
            with Scene(s, args.drop_invalid) as scene:
                rep = quality_report(scene, open_labels(o, scene))
            if rep is None:
                print(f"\n{s.name}: no ground truth, nothing to score")
                continue
            reports[str(s)] = rep.to_json()
            if args.report:
                print(f"\n{s.name}\n\n{format_report(rep.summary())}")
        if args.json:
            with atomic_path(args.json) as tmp:
                tmp.write_text(
                    json.dumps({"config": cfg.to_dict(), "scenes": reports}, indent=2) + "\n"
                )
            print(f"report: {args.json}")
    return failures


def _fmt_seconds(seconds: dict) -> str:
    total = sum(seconds.values())
    parts = ", ".join(f"{k} {v * 1e3:.0f}" for k, v in sorted(seconds.items()))
    return f"[{total * 1e3:.0f} ms/frame: {parts}]"


def format_report(s: dict) -> str:
    def f(v, digits=3):
        return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"

    rows = [
        ("ψ dynamic IoU", f(s["psi_iou"])),
        ("ψ precision", f(s["psi_precision"])),
        ("ψ recall", f(s["psi_recall"])),
        ("cluster precision (IoU ≥ 0.5)", f(s["cluster_precision"])),
        ("cluster recall", f(s["cluster_recall"])),
        ("cluster F1", f(s["cluster_f1"])),
        ("cluster F1 before consensus", f(s["cluster_f1_before_consensus"])),
        ("cluster PQ", f(s["cluster_pq"])),
        ("Rand index", f(s["rand_index"])),
        ("ego translation error, mean (m)", f(s["ego_trans_err_m"], 4)),
        ("ego translation error, max (m)", f(s["ego_trans_err_max_m"], 4)),
        ("ego rotation error, mean (°)", f(s["ego_rot_err_deg"], 4)),
        ("ego rotation error, max (°)", f(s["ego_rot_err_max_deg"], 4)),
    ]
    lines = [f"| metric ({s['frames']} pairs) | value |", "|---|---:|"]
    lines += [f"| {k} | {v} |" for k, v in rows]
    return "\n".join(lines)
