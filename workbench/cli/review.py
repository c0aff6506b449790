"""``semanticflow review SCENE.h5``: where the pseudo-labels (or predictions) fail most.

Prints the top entries and the per-frame ranking as Markdown tables, with the commands
that open each frame in Rerun (``semanticflow log``) and Viser (``semanticflow view``);
``--json`` writes the whole report. The ranking itself is the core's
(:mod:`semanticflow_core.review.report`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from semanticflow_core.errors import InputError

from .common import Bar, add_drop_invalid
from .review_commands import (  # noqa: F401 (re-exported: the tune page, log)
    ab_commands,
    cell,
    check_predictions_scene,
    log_args,
    open_commands,
    pred_checkpoint,
    predictions_scene,
)
from .review_dataset import add_dataset_flags

if TYPE_CHECKING:
    from semanticflow_core.coarse.labels_file import LabelsFile
    from semanticflow_core.review.report import ReviewEntry, ReviewReport


def register(sub) -> None:
    p = sub.add_parser(
        "review", help="rank the frames and clusters where the pseudo-labels or predictions fail"
    )
    p.add_argument(
        "scene",
        type=Path,
        nargs="*",
        metavar="SCENE|DIR",
        help="the scene file (.h5), or folders of scenes (a dataset: one review as tracks, "
        "with triage; docs/review.md)",
    )
    p.add_argument(
        "--labels",
        type=Path,
        help="pseudo-label sidecar (default: SCENE.labels.h5 when it exists, else the coarse "
        "stage runs in memory with the default config)",
    )
    p.add_argument("--pred", type=Path, help="predictions file (semanticflow infer)")
    p.add_argument(
        "--compare",
        type=Path,
        metavar="B.h5",
        help="model B's predictions: rank where B is worse than --pred's model A",
    )
    p.add_argument(
        "--improved", action="store_true", help="with --compare: where B is better than A"
    )
    p.add_argument("--frames", help="A:B, the frames to review (default: all)")
    p.add_argument("--config", type=Path, help="a ReviewConfig as JSON (thresholds)")
    p.add_argument(
        "--top", type=int, default=20, help="entries and frames to print (default %(default)s)"
    )
    p.add_argument("--json", type=Path, help="write the whole report as JSON here")
    add_drop_invalid(p)
    add_dataset_flags(p)
    p.set_defaults(func=run, outputs=("json", "export", "plot"))


def resolve_labels(scene_path: Path, given: Path | None, scene) -> LabelsFile | None:
    """The labels file to use: ``given``, else the default sidecar when it exists, else None
    (the caller computes them)."""
    from semanticflow_core.coarse.labels_file import default_labels_path, open_labels

    path = given if given is not None else default_labels_path(scene_path)
    if given is None and not path.exists():
        return None
    return open_labels(path, scene)


def entry_checkpoint(e: ReviewEntry, checkpoint: str | None) -> str | None:
    """``checkpoint`` for an entry about the predictions, None for one about the labels."""
    return checkpoint if e.source != "labels" else None


def run(args: argparse.Namespace) -> int:
    from semanticflow_core.atomic import atomic_path
    from semanticflow_core.data import open_scene
    from semanticflow_core.data.scene_range import parse_frames
    from semanticflow_core.review.report import ReviewConfig
    from semanticflow_core.review.scene import ReviewInputs, review_scene

    from .review_dataset import is_dataset_run, run_dataset

    if is_dataset_run(args):
        return run_dataset(args)
    args.scene = args.scene[0]
    if args.top < 1:
        raise InputError("--top", f"must be at least 1, got {args.top}")
    if args.improved and args.compare is None:
        raise InputError("--improved", "needs --compare B.h5")
    cfg = ReviewConfig.load(args.config) if args.config else ReviewConfig()
    with open_scene(args.scene, args.drop_invalid) as scene:
        labels = resolve_labels(args.scene, args.labels, scene)
        frames = parse_frames(args.frames, len(scene))
        for pred in (args.pred, args.compare):
            check_predictions_scene(pred, scene, frames)
        bar = Bar(f"review {args.scene.name}")
        try:
            inputs = ReviewInputs(labels, args.pred, args.compare, frames, improved=args.improved)
            rep = review_scene(scene, cfg, inputs, progress=bar)
        finally:
            bar.close()
    labels_path = labels.path if labels is not None else None
    ck = pred_checkpoint(args.pred)
    ck_b = pred_checkpoint(args.compare)
    flags = ("--drop-invalid",) if args.drop_invalid else ()  # the commands read it so too
    print(format_report(rep, args.top, labels_path, ck, ck_b, flags))
    if args.json:
        with atomic_path(args.json) as tmp:
            doc = report_json(rep, labels_path, ck, ck_b, flags)
            tmp.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"\nreport: {args.json}")
    return 0


def _commands(
    rep: ReviewReport, frame: int, labels, checkpoint, ck_b, e=None, flags=()
) -> dict[str, str]:
    """What opens ``frame`` (for entry ``e``): both models in an A/B review, else the one
    behind the predictions where they are reviewed."""
    if rep.compare is not None and rep.pred is not None:  # A/B: both files reviewed
        return ab_commands(rep.scene, frame, labels, rep.pred, rep.compare, checkpoint, ck_b, flags)
    ck = checkpoint if e is None else entry_checkpoint(e, checkpoint)
    return open_commands(rep.scene, frame, labels, ck, flags=flags)


def report_json(
    rep: ReviewReport,
    labels: Path | None,
    checkpoint: str | None = None,
    ck_b: str | None = None,
    flags: tuple[str, ...] = (),
) -> dict:
    """The core report's JSON, each entry and frame with the commands that open it
    (with ``checkpoint``, the model behind the predictions, where they are reviewed;
    ``ck_b``, model B's in an A/B review)."""
    out = rep.to_json()
    for row, e in zip(out["entries"], rep.entries, strict=True):
        row["commands"] = _commands(rep, e.frame, labels, checkpoint, ck_b, e, flags)
    for row in out["frames"]:
        row["commands"] = _commands(rep, row["frame"], labels, checkpoint, ck_b, flags=flags)
    index = {id(e): i for i, e in enumerate(rep.entries)}
    out["objects"] = [  # the table's rows: an object's entries over frames, worst first
        {"frames": list(g.frames), "entries": [index[id(e)] for e in g.entries]}
        for g in rep.top_objects(len(rep.entries))
    ]
    return out


def frame_runs(frames: tuple[int, ...]) -> str:
    """Frame indices as runs: (2, 4, 5, 6) -> "2, 4–6"."""
    runs: list[list[int]] = []
    for f in frames:
        if runs and f == runs[-1][1] + 1:
            runs[-1][1] = f
        else:
            runs.append([f, f])
    return ", ".join(str(a) if a == b else f"{a}–{b}" for a, b in runs)


def _kind(e: ReviewEntry) -> str:
    return e.kind.replace("_", " ")


def format_report(
    rep: ReviewReport,
    top: int,
    labels: Path | None,
    checkpoint: str | None = None,
    ck_b: str | None = None,
    flags: tuple[str, ...] = (),
) -> str:
    with_gt = sum(f.ground_truth for f in rep.frames)
    preds = f"predictions: {rep.pred or 'none'}"
    if rep.compare is not None:
        preds = f"A: {rep.pred}; B: {rep.compare}"
    lines = [
        f"review of {rep.scene}: {len(rep.frames)} frames ({with_gt} with ground truth), "
        f"{len(rep.entries)} entries",
        f"labels: {rep.labels}; {preds}",
        "severity = badness × log2(1 + affected points); frame score = sum of its severities",
        "",
    ]
    if not rep.entries:
        lines.append("no failures found with these thresholds")
    else:
        shown = rep.top_objects(top)
        lines += [
            f"top {len(shown)} failures (an object's entries over several frames are one row; "
            "the reason is its worst frame's)",
            "",
            "| rank | frames | kind | source | id | points | severity | reason |",
            "|---:|---|---|---|---:|---:|---:|---|",
        ]
        for r, g in enumerate(shown, start=1):
            e = g.first
            lines.append(
                f"| {r} | {frame_runs(g.frames)} | {_kind(e)} | {e.source} | {e.object_id} | "
                f"{e.points} | {e.severity:.2f} | {cell(e.reason)} |"
            )
    lines += [
        "",
        "frames",
        "",
        "| rank | frame | score | entries | by kind |",
        "|---:|---:|---:|---:|---|",
    ]
    frames = rep.frames[:top]
    for r, f in enumerate(frames, start=1):
        kinds = ", ".join(f"{k.replace('_', ' ')} {n}" for k, n in sorted(f.counts.items()))
        gt = "" if f.ground_truth else " (no ground truth)"
        lines.append(f"| {r} | {f.frame} | {f.score:.2f} | {f.entries} | {kinds or '-'}{gt} |")
    lines += ["", "open a frame"]
    for f in frames:
        if f.entries:
            c = _commands(rep, f.frame, labels, checkpoint, ck_b, flags=flags)
            lines.append(f"- frame {f.frame}: `{c['rerun']}` or `{c['viser']}`")
    return "\n".join(lines)
