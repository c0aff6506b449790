"""The Review page: where the pseudo-labels (or predictions) fail most, ranked.

The scene comes from the tune app's ``--data`` folder when that app is there (else a
path typed in, or ``st.session_state['review_scene_path']``); labels default to the
scene's sidecar, else the coarse stage runs in memory; the predictions file is picked
from the ``*.pred.h5`` files beside the scene (``SCENE.pred.h5``, when there is one, by
default) or typed in. The report (cached per files,
mtimes, frames and thresholds) shows as a ranked table; the drill-down gives an entry's
reason, a top-down plot of its frame with the entry's points highlighted, the commands
that open the frame in Rerun and Viser, and a button that writes the frame's Rerun
recording (when ``semanticflow log`` exists) for download.
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import streamlit as st

from semanticflow_core.config import field_specs
from semanticflow_core.errors import InputError
from semanticflow_core.review.report import ReviewConfig, ReviewEntry, ReviewReport
from workbench import palette
from workbench.cli.review import entry_checkpoint
from workbench.cli.review_commands import (
    check_predictions_scene,
    log_args,
    open_commands,
    pred_checkpoint,
)

_MAX_BACKGROUND = 20000  # points drawn around an entry, so the browser stays quick
_NO_PRED, _OTHER_PRED = "none", "another file…"


@st.cache_data(show_spinner=False, max_entries=16)
def _report(
    scene: str, mtimes: tuple, labels: str | None, pred: str | None, frames: str, cfg: dict
) -> ReviewReport:
    # mtimes (of scene, labels, predictions) only key the cache: a rewritten file reruns.
    from semanticflow_core.coarse.labels_file import open_labels
    from semanticflow_core.data import open_scene
    from semanticflow_core.data.scene_range import parse_frames
    from semanticflow_core.review.scene import ReviewInputs, review_scene

    with open_scene(scene) as s:
        lab = open_labels(labels, s) if labels else None
        rng = parse_frames(frames or None, len(s), "frames")
        check_predictions_scene(pred, s, rng)
        return review_scene(s, ReviewConfig.from_dict(cfg), ReviewInputs(lab, pred, frames=rng))


@st.cache_data(show_spinner=False, max_entries=8)
def _points(scene: str, mtime: int, frame: int) -> np.ndarray:
    from semanticflow_core.data import open_scene

    with open_scene(scene) as s:
        return s.frame(frame).points


def log_available() -> bool:
    """Whether ``semanticflow log`` is registered in workbench/cli.py right now."""
    from workbench.cli import build_parser

    for a in build_parser()._actions:
        if isinstance(a, argparse._SubParsersAction):
            return "log" in a.choices
    return False


def _scene_choices() -> list[Path] | None:
    """The tune app's scene files (its ``--data`` folder), or None without that app."""
    try:
        from workbench.tune.compute import scene_files
        from workbench.tune.tune_page import data_dir
    except ImportError:
        return None
    try:
        return scene_files(data_dir())
    except InputError as e:
        st.warning(str(e))
        return None


def _triage_folder(scene: str | Path | None) -> Path:
    """The dataset the triage section shows: the given scene's folder, else the tune
    app's ``--data`` folder (:mod:`.review_triage`)."""
    if scene is not None:
        return Path(scene).parent
    from workbench.tune.tune_page import data_dir

    return data_dir()


def _pick_scene(scene: str | Path | None) -> Path | None:
    if scene is not None:
        return Path(scene)
    sb = st.sidebar
    choices = _scene_choices()
    if choices:
        names = [p.name for p in choices]
        tuned = st.session_state.get("tune_scene")
        idx = names.index(tuned) if tuned in names else 0
        return choices[names.index(sb.selectbox("scene", names, index=idx, key="review_scene"))]
    text = sb.text_input(
        "scene file", value=st.session_state.get("review_scene_path", ""), key="review_path"
    )
    return Path(text) if text.strip() else None


def default_pred_path(scene: Path) -> Path:
    """Where the page looks for a scene's predictions first: ``SCENE.pred.h5`` beside it
    (``semanticflow infer SCENE.h5 --checkpoint M.pt --out SCENE.pred.h5``)."""
    return scene.with_name(f"{scene.stem}.pred.h5")


def pred_choices(scene: Path) -> list[Path]:
    """The predictions files beside ``scene`` (``*.pred.h5``), its own first."""
    own = default_pred_path(scene)
    found = sorted(p for p in scene.parent.glob("*.pred.h5") if p.is_file())
    return sorted(found, key=lambda p: p != own)


def _pick_pred(scene: Path) -> str | None:
    """The predictions file to review: one of those beside the scene, none, or a path
    typed in; ``SCENE.pred.h5`` is picked by default when it exists."""
    sb = st.sidebar
    found = pred_choices(scene)
    options = [_NO_PRED, *(p.name for p in found), _OTHER_PRED]
    own = default_pred_path(scene)
    index = 1 if found and found[0] == own else 0
    pick = sb.selectbox(
        "predictions file",
        options,
        index=index,
        key=f"review_pred_pick_{scene}",  # each scene its own default
        help=f"the *.pred.h5 files beside the scene ({own.name} is picked by itself); make "
        f"one with: semanticflow infer {scene.name} --checkpoint MODEL.pt --out {own.name}",
    )
    if pick == _NO_PRED:
        return None
    if pick == _OTHER_PRED:
        text = sb.text_input("predictions file path", "", key="review_pred")
        return text.strip() or None
    return str(found[options.index(pick) - 1])


def _no_gt_message(path: Path) -> str:
    """What to do in the app when a scene without ground truth has no predictions."""
    own = default_pred_path(path)
    return (
        f"{path.name} has no ground truth, so the review needs a model's predictions: pick "
        f"a predictions file in the sidebar ('predictions file'; {own.name} beside the scene "
        f"is picked by itself), or make one with `semanticflow infer {path} --checkpoint "
        f"MODEL.pt --out {own}`"
    )


def _thresholds() -> dict:
    """One widget per ReviewConfig threshold, from the core's one reader of its field
    declarations (:func:`~semanticflow_core.config.field_specs`)."""
    values = {}
    with st.sidebar.expander("thresholds"):
        for spec in field_specs(ReviewConfig()):
            name, key = spec.path[-1], f"review.{spec.key}"
            if spec.kind == "int":
                values[name] = st.number_input(
                    name, spec.lo, spec.hi, spec.value, spec.step, help=spec.doc, key=key
                )
            elif spec.kind == "float":
                assert spec.lo is not None and spec.hi is not None and spec.step is not None
                values[name] = st.slider(
                    name, float(spec.lo), float(spec.hi), float(spec.value), float(spec.step),
                    help=spec.doc, key=key,
                )  # fmt: skip
    return values


def _mtime(p: str | None) -> int:
    return Path(p).stat().st_mtime_ns if p and Path(p).exists() else 0


def entry_rows(entries: tuple[ReviewEntry, ...]) -> list[dict]:
    return [
        {
            "rank": r,
            "frame": e.frame,
            "kind": e.kind,
            "source": e.source,
            "id": e.object_id,
            "points": e.points,
            "severity": round(e.severity, 2),
            "reason": e.reason,
        }
        for r, e in enumerate(entries, start=1)
    ]


def topdown_figure(points: np.ndarray, e: ReviewEntry, half_m: float = 20.0):
    """Bird's-eye plot of the frame around the entry: its points blue, the wrong ones red."""
    try:
        import plotly.graph_objects as go
    except ImportError:
        raise ImportError("plotly is not installed: pip install -e '.[viewers]'") from None
    cx, cy = e.centroid[0], e.centroid[1]
    near = np.flatnonzero(
        (np.abs(points[:, 0] - cx) < half_m) & (np.abs(points[:, 1] - cy) < half_m)
    )
    near = near[:: max(1, len(near) // _MAX_BACKGROUND)]
    rgb = lambda c: f"rgb({c[0]},{c[1]},{c[2]})"  # noqa: E731
    fig = go.Figure()
    layers = [
        ("frame", near, palette.BACKGROUND, 2),
        ("entry", e.indices, palette.FRAME0, 4),
        ("affected", e.affected, palette.DYNAMIC, 4),
    ]
    for name, idx, colour, size in layers:
        p = points[idx]
        fig.add_trace(
            go.Scattergl(
                x=p[:, 0],
                y=p[:, 1],
                mode="markers",
                name=f"{name} ({len(idx)})",
                marker=dict(size=size, color=rgb(colour)),
            )
        )
    fig.add_trace(
        go.Scatter(
            x=[cx],
            y=[cy],
            mode="markers",
            name="centroid",
            marker=dict(symbol="x", size=12, color="black"),
        )
    )
    fig.update_layout(
        height=560,
        margin=dict(l=10, r=10, t=30, b=10),
        title=f"frame {e.frame}, top down",
        xaxis=dict(range=[cx - half_m, cx + half_m], title="x (m)"),
        yaxis=dict(range=[cy - half_m, cy + half_m], title="y (m)", scaleanchor="x"),
    )
    return fig


def _recording(
    scene: Path, e: ReviewEntry, labels: str | None, cmds: dict, checkpoint: str | None
) -> None:
    if not log_available():
        st.info("`semanticflow log` is not in this install yet; run the command above later")
        return
    key = f"review_rrd_{scene}_{e.frame}_{labels}_{checkpoint}"
    if st.button("write the Rerun recording of this frame", key="review_write_rrd"):
        out = Path(tempfile.mkdtemp(prefix="review_")) / f"review_frame_{e.frame}.rrd"
        args = log_args(scene, e.frame, labels, checkpoint)
        cmd = [sys.executable, "-m", "workbench.cli", *args, "--save", str(out)]
        with st.spinner(f"running {cmds['rerun']}"):
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
        if res.returncode != 0 or not out.is_file():
            tail = (res.stderr.strip().splitlines() or ["no output"])[-1]
            st.error(f"semanticflow log failed: {tail}")
            return
        st.session_state[key] = (out.name, out.read_bytes())
    if key in st.session_state:
        name, data = st.session_state[key]
        st.download_button(f"download {name}", data, file_name=name, key="review_download")


def _drill_down(rep: ReviewReport, scene: Path, labels: str | None) -> None:
    shown = rep.entries[:200]
    labels_of = [
        f"#{r} frame {e.frame} {e.kind} ({e.source}) id {e.object_id}"
        for r, e in enumerate(shown, start=1)
    ]
    pick = st.selectbox(
        "entry", range(len(shown)), format_func=labels_of.__getitem__, key="review_entry"
    )
    e = shown[pick]
    st.markdown(
        f"**{e.kind.replace('_', ' ')}** ({e.source}), severity {e.severity:.2f} "
        f"(badness {e.badness:.2f} × log2(1 + {e.points}))"
    )
    st.write(e.reason)
    checkpoint = entry_checkpoint(e, pred_checkpoint(rep.pred))
    cmds = open_commands(scene, e.frame, labels, checkpoint)
    st.code(f"{cmds['rerun']}\n{cmds['viser']}", language="bash")
    c1, c2 = st.columns([3, 1])
    with c1:
        pts = _points(str(scene), _mtime(str(scene)), e.frame)
        st.plotly_chart(topdown_figure(pts, e), width="stretch")
    with c2:
        st.json({k: v for k, v in e.to_json()["details"].items()})
        _recording(scene, e, labels, cmds, checkpoint)


def render(scene: str | Path | None = None) -> None:
    st.title("Review the label failures")
    if st.sidebar.radio("review", ("one scene", "dataset triage"), key="review_mode") != (
        "one scene"
    ):
        from workbench.tune.review_triage import render_triage

        render_triage(_triage_folder(scene))
        return
    path = _pick_scene(scene)
    if path is None:
        st.info("pick a scene file to review")
        return
    if not path.is_file():
        st.error(f"{path}: no such file")
        return
    from semanticflow_core.coarse.labels_file import default_labels_path

    sidecar = default_labels_path(path)
    sb = st.sidebar
    labels = sb.text_input(
        "labels file",
        str(sidecar) if sidecar.exists() else "",
        key="review_labels",
        help="empty: the coarse stage runs in memory",
    )
    pred = _pick_pred(path)
    frames = sb.text_input("frames (A:B, empty = all)", "", key="review_frames")
    values = _thresholds()
    try:
        cfg = dataclasses.replace(ReviewConfig(), **values)
    except InputError as e:
        st.error(f"These thresholds make no sense: {e}")
        return
    labels_path = labels.strip() or None
    mtimes = (_mtime(str(path)), _mtime(labels_path), _mtime(pred))
    try:
        with st.spinner(
            f"reviewing {path.name}" + ("" if labels_path else " (labelling in memory)")
        ):
            rep = _report(str(path), mtimes, labels_path, pred, frames.strip(), cfg.to_dict())
    except InputError as e:
        from semanticflow_core.review.scene import NEEDS_GT_OR_PRED

        st.error(_no_gt_message(path) if e.problem == NEEDS_GT_OR_PRED else str(e))
        return
    with_gt = sum(f.ground_truth for f in rep.frames)
    st.caption(
        f"`{path.name}`: {len(rep.frames)} frames ({with_gt} with ground truth), "
        f"{len(rep.entries)} entries; labels: {rep.labels}; predictions: "
        f"{rep.pred or 'none'}. Severity = badness × log2(1 + affected points)."
    )
    if not rep.entries:
        st.success("no failures found with these thresholds")
    else:
        st.dataframe(entry_rows(rep.entries), hide_index=True, key="review_table")
        _drill_down(rep, path, labels_path)
    st.subheader("frames")
    st.dataframe(
        [
            {
                "frame": f.frame,
                "score": round(f.score, 2),
                "entries": f.entries,
                "by kind": ", ".join(f"{k} {n}" for k, n in sorted(f.counts.items())),
                "ground truth": f.ground_truth,
            }
            for f in rep.frames
        ],
        hide_index=True,
        key="review_frames_table",
    )
