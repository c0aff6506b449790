"""``semanticflow label``: coarse pseudo-labels into a sidecar, with a quality report."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from semanticflow_core.errors import InputError

from .batch import add_ray_flag
from .common import Bar, add_coarse_flags, add_drop_invalid, coarse_config, find_scenes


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


def _check_out(out: Path | None, many: bool) -> None:
    """Refuse an ``--out`` that cannot hold what is written, before any work."""
    if out is None:
        return
    if many and (out.suffix == ".h5" or out.is_file()):
        raise InputError(out, "with several scenes --out must be a folder")
    if not many and out.is_dir():
        raise InputError(out, "is a folder; with one scene --out names the label file (.h5)")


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
    from semanticflow_core.coarse.labels_file import (
        ANOTHER_SCENE,
        STALE,
        UP_TO_DATE,
        labels_status,
        open_labels,
    )
    from semanticflow_core.coarse.report import quality_report
    from semanticflow_core.data import Scene, open_scene

    from .batch import report_failures, run_batch

    cfg = coarse_config(args.config, args.preset)
    if args.jobs < 1:
        raise InputError("--jobs", f"must be at least 1, got {args.jobs}")
    # a folder: its scenes; sidecars and predictions (a glob's catch) skipped with a note
    scenes, broken = find_scenes(args.scenes)
    many = len(scenes) > 1 or any(r.is_dir() for r in args.scenes)  # --out is a folder
    _check_out(args.out, many)
    jobs = [(s, _out_path(s, args.out, many)) for s in scenes]
    results: list[tuple[str, Path, dict]] = []
    todo: list[tuple[Path, Path]] = []
    for s, o in jobs:  # fail before any work on a bad argument
        with open_scene(s, args.drop_invalid) as scene:  # the dropped points' warning
            status = "forced" if args.force else labels_status(o, scene, cfg)
        if status == ANOTHER_SCENE:  # never overwrite another scene's labels unasked
            raise InputError(
                o, f"is the label file of another scene, not of {s.name}: give another "
                "--out, or --force to overwrite it",
            )  # fmt: skip
        if status == UP_TO_DATE:  # no worker, no Ray for it
            results.append((UP_TO_DATE, o, {}))
            continue
        if status == STALE:
            print(f"stale: {o} (the scene's points or poses changed since): relabelling")
        todo.append((s, o))
    batch = None
    # force: the status above was just checked (the worker would read every frame again)
    if not many and args.ray is None:  # one scene: its own bar, frames per pass
        results += [label_one(s, o, cfg, True, True, args.drop_invalid) for s, o in todo]
    elif todo:  # a dataset: one bar over the scenes, and a failed scene does not stop the rest
        work = [(s, o, cfg, True, False, args.drop_invalid) for s, o in todo]
        batch = run_batch(label_one, work, args.jobs, "label", "scene", args.ray)
        results += batch.done
    for status, path, seconds in sorted(results, key=lambda r: str(r[1])):
        note = "nothing to do" if status == UP_TO_DATE else _fmt_seconds(seconds)
        print(f"{status}: {path} (config {cfg.digest()}) {note}")
        for line in open_labels(path).warnings:  # found while labelling, kept in the file
            print(f"semanticflow: warning: {path}: {line}", file=sys.stderr)
    failures = 0 if batch is None else report_failures(batch, len(jobs), "scenes")
    if broken:
        failures = 2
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
