"""``semanticflow review DIR [DIR …]``: one review over every scene of a dataset, as
object tracks, with triage that persists.

Each scene's labels are its sidecar (``SCENE.labels.h5`` beside it, else computed in
memory) and its predictions ``SCENE.pred.h5`` beside it or in ``--pred-dir`` (model B's
in ``--compare-dir`` for an A/B review). One progress bar runs over the scenes; a scene
that fails prints its one error line and the rest go on (exit 2 at the end). The tracks
go to the triage database (``DIR/review.sqlite``, the first DIR's, or ``--db``), where
``--mark ID MARK`` and the tune app's Review page set their marks; marked tracks are
hidden unless ``--all``. ``--export`` writes the label bugs as a relabel queue,
``--plot`` the overview figure. The tracks are the core's
(:mod:`semanticflow_core.review.tracks`); this module only reads, prints and draws.
"""

from __future__ import annotations

import argparse
import json
from contextlib import closing
from pathlib import Path

from semanticflow_core.errors import InputError

from .common import find_scenes

#: (The marks, repeated here so that building the parser imports no core module.)
_MARKS = ("label-bug", "model-bug", "sim-bug", "ok")


def add_dataset_flags(p) -> None:
    """The dataset review's and the triage's flags of ``semanticflow review``."""
    g = p.add_argument_group("a dataset (review DIR [DIR …]) and its triage")
    g.add_argument(
        "--pred-dir", type=Path, help="folder of the scenes' predictions (SCENE.pred.h5; "
        "default: beside each scene, when there)",
    )  # fmt: skip
    g.add_argument(
        "--compare-dir", type=Path, help="folder of model B's predictions (SCENE.pred.h5): "
        "the tracks where B is worse than --pred-dir's model A",
    )  # fmt: skip
    g.add_argument(
        "--db", type=Path, help="the triage database (default: review.sqlite in the first DIR)"
    )
    g.add_argument(
        "--mark", nargs=2, metavar=("ID", "MARK"),
        help=f"mark a track: MARK is one of {', '.join(_MARKS)} (marked tracks are hidden)",
    )  # fmt: skip
    g.add_argument(
        "--note", help="with --mark: a note for the relabel queue (without: the earlier note "
        "stays; --note '' clears it)",
    )  # fmt: skip
    g.add_argument("--all", action="store_true", help="show the marked tracks too, with marks")
    g.add_argument(
        "--export", type=Path, metavar="QUEUE.csv",
        help="write the tracks marked label-bug as a relabel queue (scene, frames, track, note)",
    )  # fmt: skip
    g.add_argument("--plot", type=Path, metavar="OUT.png", help="write the overview figure")


def is_dataset_run(args: argparse.Namespace) -> bool:
    """Whether ``review``'s arguments ask for the dataset review or the triage (folders,
    several scenes, or a dataset flag), not the one-scene review."""
    flags = (args.pred_dir, args.compare_dir, args.db, args.mark, args.export, args.plot)
    many = len(args.scene) != 1 or any(p.is_dir() for p in args.scene)
    return many or args.all or args.note is not None or any(f is not None for f in flags)


def db_path(args: argparse.Namespace) -> Path:
    """``--db``, else ``review.sqlite`` in the first folder given (or beside the first
    scene file)."""
    from semanticflow_core.review.triage import DB_NAME

    if args.db is not None:
        return args.db
    if not args.scene:
        raise InputError("--db", "give the dataset folder (review DIR …) or --db PATH")
    first = args.scene[0]
    return (first if first.is_dir() else first.parent) / DB_NAME


def scene_inputs(scene: Path, pred_dir: Path | None, compare_dir: Path | None):
    """``(labels or None, predictions or None, model B's or None)`` of one scene, by name
    (module docstring). A --compare-dir without the scene's file names it in its error."""
    from semanticflow_core.coarse.labels_file import default_labels_path

    name = f"{scene.stem}.pred.h5"
    labels = default_labels_path(scene)
    pred = (pred_dir or scene.parent) / name
    compare = None if compare_dir is None else compare_dir / name
    return (
        labels if labels.is_file() else None,
        pred if pred.is_file() or pred_dir is not None else None,
        compare,
    )


def review_one(
    scene_path: Path,
    pred_dir: Path | None,
    compare_dir: Path | None,
    cfg_json: dict,
    drop_invalid: bool,
    frames: str | None,
) -> dict:
    """One scene's review as JSON-ready tracks (a batch job: a user error fails only
    this scene). With commands that open each track's worst frame."""
    from semanticflow_core.coarse.labels_file import open_labels
    from semanticflow_core.data import open_scene
    from semanticflow_core.data.scene_range import parse_frames
    from semanticflow_core.review.dataset import review_scene_tracks
    from semanticflow_core.review.report import ReviewConfig
    from semanticflow_core.review.scene import ReviewInputs

    from .review_commands import check_predictions_scene

    labels_path, pred, compare = scene_inputs(scene_path, pred_dir, compare_dir)
    if compare is not None and pred is None:
        raise InputError(scene_path, "--compare-dir needs model A's predictions (--pred-dir)")
    with open_scene(scene_path, drop_invalid) as scene:
        labels = open_labels(labels_path, scene) if labels_path is not None else None
        rng = parse_frames(frames, len(scene))
        for p in (pred, compare):
            check_predictions_scene(p, scene, rng)
        inputs = ReviewInputs(labels, pred, compare, rng)
        st = review_scene_tracks(scene, ReviewConfig.from_dict(cfg_json), inputs=inputs)
    return {
        "scene": str(scene_path),
        "labels": st.labels,
        "pred": st.pred,
        "compare": st.compare,
        "frames": st.frames,
        "with_gt": st.with_gt,
        "tracks": [r.to_json() for r in st.rows()],
    }


def track_commands(r, flags: tuple[str, ...] = ()) -> dict[str, str]:
    """The commands that open a track's worst frame in Rerun and Viser (the single-scene
    review's, :func:`.review.open_commands`; both models in an A/B review)."""
    from .review_commands import ab_commands, open_commands, pred_checkpoint

    ck = pred_checkpoint(r.pred) if r.source != "labels" else None
    if r.compare is not None:
        ck_b = pred_checkpoint(r.compare)
        return ab_commands(r.scene_path, r.worst_frame, r.labels, r.pred, r.compare, ck,
                           ck_b, flags)  # fmt: skip
    return open_commands(r.scene_path, r.worst_frame, r.labels, ck, tag=f"_{r.id}", flags=flags)


def run_dataset(args: argparse.Namespace) -> int:
    """The dataset review, or (``--mark``, ``--export``, ``--plot`` without folders) a
    triage action on the database alone."""
    import getpass

    from semanticflow_core.review import triage

    if args.top < 1:
        raise InputError("--top", f"must be at least 1, got {args.top}")
    for flag in ("pred", "compare", "labels"):
        if getattr(args, flag, None) is not None:
            raise InputError(f"--{flag}", "is for one scene; a dataset takes --pred-dir")
    for flag, d in (("--pred-dir", args.pred_dir), ("--compare-dir", args.compare_dir)):
        if d is not None and not d.is_dir():
            raise InputError(flag, f"{d}: no such folder")
    path = db_path(args)
    if args.mark is not None:
        track, mark = args.mark
        if mark not in triage.MARKS:
            raise InputError("--mark", f"must be one of {', '.join(triage.MARKS)}, got {mark!r}")
        if not path.is_file():
            raise InputError(path, "no triage database here (run `semanticflow review DIR`)")
        with closing(triage.connect(path)) as conn:
            m = triage.set_mark(conn, track, mark, getpass.getuser(), args.note)
        kept = f"; its note kept: {m.note!r}" if args.note is None and m.note else ""
        print(f"marked {m.id} {m.mark} (by {m.who}, {m.at_utc}) in {path}{kept}")
        return 0
    status = 0
    if args.scene:
        status, rows, scenes = _review(args, path)
    else:
        if not path.is_file():
            raise InputError(path, "no triage database here (run `semanticflow review DIR`)")
        with closing(triage.connect(path)) as conn:
            rows = triage.load_tracks(conn)
        scenes = None
    with closing(triage.connect(path)) as conn:
        marked = triage.marks(conn)
    if args.scene:
        print(format_tracks(rows, marked, args.top, args.all, scenes, path))
    if args.export:
        n = triage.export_queue(args.export, rows, marked)
        print(f"\nrelabel queue: {args.export} ({n} label bug{'s' if n != 1 else ''})")
    cells = _overview(rows)
    if args.plot:
        write_overview_png(cells, args.plot)
        print(f"overview figure: {args.plot}")
    if args.json and args.scene:
        from semanticflow_core.atomic import atomic_path

        flags = ("--drop-invalid",) if args.drop_invalid else ()
        doc = {
            "db": str(path),
            "scenes": scenes,
            "tracks": [
                {**r.to_json(), "commands": track_commands(r, flags),
                 "mark": _mark_json(marked.get(r.id))}
                for r in rows
            ],
        }  # fmt: skip
        with atomic_path(args.json) as tmp:
            tmp.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"report: {args.json}")
    return status


def _review(args, path: Path):
    from semanticflow_core.review import triage
    from semanticflow_core.review.dataset import TrackRow
    from semanticflow_core.review.report import ReviewConfig

    from .batch import report_failures, run_batch

    cfg = ReviewConfig.load(args.config) if args.config else ReviewConfig()
    found, broken = find_scenes(list(args.scene))
    jobs = [
        (s, args.pred_dir, args.compare_dir, cfg.to_dict(), args.drop_invalid, args.frames)
        for s in found
    ]
    batch = run_batch(review_one, jobs, 1, "review", "scene")
    status = report_failures(batch, len(jobs), "scenes")
    if broken:
        status = 2
    rows = [TrackRow.from_json(t) for done in batch.done for t in done["tracks"]]
    rows.sort(key=lambda r: (r.tier, -r.severity, r.scene, r.first, r.id))
    with closing(triage.connect(path)) as conn:
        triage.store_tracks(conn, rows, [Path(d["scene"]).name for d in batch.done])
    scenes = [{k: v for k, v in d.items() if k != "tracks"} for d in batch.done]
    return status, rows, scenes


def _mark_json(m) -> dict | None:
    return None if m is None else {"mark": m.mark, "note": m.note, "who": m.who, "at": m.at_utc}


def _overview(rows):
    from semanticflow_core.review.overview import overview

    return overview(rows)


def frames_text(r) -> str:
    span = f"{r.first}" if r.first == r.last else f"{r.first}–{r.last}"
    n = len(r.frames)
    return span if n == r.last - r.first + 1 else f"{span} ({n})"


def format_tracks(rows, marked, top: int, show_all: bool, scenes, db: Path) -> str:
    """The ranked tracks (unmarked, or every one with ``show_all``), the commands that
    open each shown track's worst frame, and the overview."""
    from semanticflow_core.review.overview import format_overview
    from semanticflow_core.review.triage import open_rows

    from .review_commands import cell as _cell

    n_frames = sum(s["frames"] for s in scenes)
    n_gt = sum(s["with_gt"] for s in scenes)
    shown = open_rows(rows, marked, show_all)
    hidden = sum(r.id in marked for r in rows)
    lines = [
        f"review of {len(scenes)} scenes: {n_frames} frames ({n_gt} with ground truth), "
        f"{len(rows)} tracks ({hidden} marked, {'shown' if show_all else 'hidden'}); "
        f"triage: {db}",
        "track severity = worst frame's severity × log2(1 + frames affected); tier 0 (the "
        "model moves what ψ calls static) first",
        "",
    ]
    if not shown:
        lines.append("no open tracks" if rows else "no failures found with these thresholds")
    else:
        mark_col = " mark |" if show_all else ""
        lines += [
            f"top {min(top, len(shown))} of {len(shown)} tracks",
            "",
            f"| rank | id | scene | kind | source | track | frames | points | severity |"
            f" worst | reason |{mark_col}",
            "|---:|---|---|---|---|---|---|---:|---:|---:|---|" + ("---|" if show_all else ""),
        ]
        for k, r in enumerate(shown[:top], start=1):
            m = marked.get(r.id)
            extra = f" {m.mark if m else ''} |" if show_all else ""
            lines.append(
                f"| {k} | {r.id} | {r.scene} | {r.kind.replace('_', ' ')} | {r.source} | "
                f"{_cell(r.track)} | {frames_text(r)} | {r.points} | {r.severity:.2f} | "
                f"{r.worst_frame} | {_cell(r.reason)} |{extra}"
            )
        lines += ["", "open the worst frame"]
        for r in shown[:top]:
            c = track_commands(r)
            viser = f" or `{c['viser']}`" if "viser" in c else ""
            lines.append(f"- {r.id}: `{c['rerun']}`{viser}")
        lines += [
            "",
            "mark one: semanticflow review --db "
            f"{db} --mark ID {{label-bug,model-bug,sim-bug,ok}} [--note TEXT]",
        ]
    lines += ["", "overview (tracks by kind × category × range × speed)", ""]
    lines.append(format_overview(_overview(rows)))
    return "\n".join(lines)


def overview_figure(cells, max_categories: int = 4):
    """The overview as a matplotlib figure: one heat map per category (the ones with most
    tracks; the rest pooled as "other"), kinds down, range × speed bands across, each
    cell's track count written in it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from semanticflow_core.review.overview import RANGE_BANDS, SPEED_BANDS, totals

    cats = sorted(totals(cells, "category").items(), key=lambda kv: (-kv[1], kv[0]))
    names = [c for c, _ in cats[:max_categories]]
    if len(cats) > max_categories:
        names.append("other")
    names = names or ["(no tracks)"]
    kinds = sorted({c.kind for c in cells}) or ["-"]
    cols = [(r, s) for r, _ in RANGE_BANDS for s, _ in SPEED_BANDS]
    grids = {n: np.zeros((len(kinds), len(cols)), int) for n in names}
    for c in cells:
        n = c.category if c.category in grids else "other"
        grids[n][kinds.index(c.kind), cols.index((c.range_band, c.speed_band))] += c.tracks
    vmax = max(1, max(int(g.max()) for g in grids.values()))
    fig, axes = plt.subplots(
        len(names), 1, figsize=(11, 1.2 + 0.45 * len(kinds) * len(names) + 0.9 * len(names)),
        squeeze=False,
    )  # fmt: skip
    for ax, n in zip(axes[:, 0], names, strict=True):
        g = grids[n]
        ax.imshow(g, cmap="Reds", vmin=0, vmax=vmax, aspect="auto")
        for (i, j), v in np.ndenumerate(g):
            if v:
                ax.text(j, i, str(v), ha="center", va="center",
                        color="white" if v > vmax / 2 else "black", fontsize=9)  # fmt: skip
        ax.set_yticks(range(len(kinds)), [k.replace("_", " ") for k in kinds], fontsize=9)
        ax.set_xticks(range(len(cols)), [s for _, s in cols], rotation=30, ha="right", fontsize=8)
        for k in range(1, len(RANGE_BANDS)):
            ax.axvline(k * len(SPEED_BANDS) - 0.5, color="black", lw=1)
        for k, (r, _) in enumerate(RANGE_BANDS):
            ax.text((k + 0.5) * len(SPEED_BANDS) - 0.5, -0.6, r, ha="center", va="bottom",
                    fontsize=9)  # fmt: skip
        ax.set_title(f"{n}: {int(g.sum())} tracks", fontsize=10, pad=22)
    fig.suptitle("failure tracks by kind × range × speed, per category", fontsize=11)
    fig.tight_layout()
    return fig


def write_overview_png(cells, out: Path) -> None:
    """:func:`overview_figure` as a PNG, written atomically."""
    import matplotlib.pyplot as plt

    from semanticflow_core.atomic import atomic_path

    fig = overview_figure(cells)
    try:
        with atomic_path(out) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
    finally:
        plt.close(fig)
