"""The Tune page: coarse-stage thresholds against the pseudo-labels' quality.

The sidebar holds the scene, the frame range and one widget per threshold (built from
the config's field metadata by :mod:`.controls`). Every change relabels the range (the
result is cached per scene file and mtime, range, context and config) and shows the
quality against ground truth, a top-down map of the ψ errors, a threshold sweep, and a
per-frame table. The tuned config saves to JSON for ``semanticflow label --config``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from pathlib import Path

import streamlit as st

from semanticflow_core.coarse.config import PRESETS, CoarseConfig
from semanticflow_core.errors import InputError

from . import compute, controls, figures
from .compute import METRICS, TuneResult

DATA_ENV = "SEMANTICFLOW_TUNE_DATA"
_STORE = "tune_values"  # widget values, kept while another page has the widgets unmounted


def data_dir() -> Path:
    """``--data`` after the script's ``--`` (``semanticflow tune``), else $SEMANTICFLOW_TUNE_DATA,
    else ``sample_logs``."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--data", type=Path)
    args, _ = p.parse_known_args(sys.argv[1:])
    if args.data is not None:
        return args.data
    return Path(os.environ.get(DATA_ENV, "sample_logs"))


@st.cache_data(show_spinner=False, max_entries=64)
def _evaluate(path: str, mtime_ns: int, start: int, stop: int, context: int, cfg: dict):
    # mtime_ns is part of the cache key only: a rewritten scene is relabelled.
    return compute.evaluate(path, start, stop, CoarseConfig.from_dict(cfg), context)


@st.cache_data(show_spinner=False, max_entries=32)
def _top_down(path: str, mtime_ns: int, index: int, labels_key: tuple, _labels):
    # Every point: the figure spreads its budget over the classes (figures.balanced_sample)
    return compute.top_down(path, index, _labels, max_points=sys.maxsize)


def _fmt(v, digits: int) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{v:.{digits}f}"


def _set_values(values: dict) -> None:
    for k, v in values.items():
        st.session_state[k] = v
    st.session_state[_STORE] = dict(values)


def _apply_preset(ctrls) -> None:
    _set_values(controls.values_of(PRESETS[st.session_state["tune_preset"]], ctrls))


def _load(ctrls) -> None:
    path = Path(st.session_state["tune_load_path"])
    try:
        cfg = CoarseConfig.load(path)
    except InputError as e:
        st.session_state["tune_load_msg"] = ("error", str(e))
        return
    _set_values(controls.values_of(cfg, ctrls))
    st.session_state["tune_load_msg"] = ("ok", f"loaded {path} (config {cfg.digest()})")


def _threshold_widgets(ctrls) -> dict:
    store = st.session_state.setdefault(_STORE, controls.values_of(CoarseConfig(), ctrls))
    for c in ctrls:  # fill before drawing: a widget given both a value and state warns
        if c.key not in st.session_state:
            st.session_state[c.key] = store.get(c.key, c.default)
    docs = {f.name: f.metadata.get("doc", f.name) for f in dataclasses.fields(CoarseConfig)}
    values = {}
    for section in controls.SECTIONS:
        with st.sidebar.expander(f"{section}: {docs[section]}", expanded=section == "dynamic"):
            for c in (c for c in ctrls if c.section == section):
                values[c.key] = controls.widget(st, c)
    st.session_state[_STORE] = dict(values)
    return values


def _sidebar(scenes: list[Path], ctrls):
    sb = st.sidebar
    names = [p.name for p in scenes]
    name = sb.selectbox("scene", names, key="tune_scene")
    path = scenes[names.index(name)]
    try:
        from semanticflow_core.data import open_scene

        with open_scene(path) as scene:
            n = len(scene)
    except InputError as e:
        sb.error(str(e))
        return None
    if n < 2:
        sb.error(f"{path}: the scene has one frame; scoring needs a pair")
        return None
    a, b = sb.slider(
        "frames", 0, n - 1, (0, min(3, n - 1)), key=f"tune_frames:{name}",
        help="the frames to label and score (inclusive); each is scored with its successor",
    )  # fmt: skip
    context = sb.slider(
        "context frames", 0, 5, 1, key="tune_context",
        help="frames labelled on each side of the range (DUFOMap and the consensus need "
        "neighbours); the whole scene as context equals `semanticflow label`",
    )  # fmt: skip
    c1, c2 = sb.columns([2, 1])
    c1.selectbox("preset", sorted(PRESETS), key="tune_preset")
    c2.button("apply", on_click=_apply_preset, args=(ctrls,), key="tune_apply")
    values = _threshold_widgets(ctrls)
    return path, a, b + 1, context, values


def _save(cfg: CoarseConfig | None, error: str | None, scene: Path) -> None:
    sb = st.sidebar
    sb.divider()
    target = sb.text_input("save to", "coarse_tuned.json", key="tune_save_path")
    if sb.button("save config", key="tune_save"):
        path = Path(target)
        if cfg is None:
            sb.error(f"not saved: {error}")
        elif path.suffix != ".json":
            sb.error(f"not saved: {path}: give a .json file name")
        else:
            try:
                cfg.save(path)
            except OSError as e:
                sb.error(f"not saved: {path}: {e.strerror or e}")
            else:
                sb.success(
                    f"saved {path} (config {cfg.digest()}); "
                    f"label with `semanticflow label {scene} --config {path}`"
                )
    sb.text_input("load from", "coarse_tuned.json", key="tune_load_path")
    sb.button("load config", on_click=_load, args=(controls.controls(),), key="tune_load")
    msg = st.session_state.pop("tune_load_msg", None)
    if msg:
        (sb.error if msg[0] == "error" else sb.success)(msg[1])


def _metrics(res: TuneResult) -> None:
    ss = st.session_state
    last = ss.get("tune_last")  # (key, summary) of the result shown before
    if last is not None and last[0] != res.key:
        ss["tune_prev"] = last
    ss["tune_last"] = (res.key, res.summary)
    prev = ss.get("tune_prev")
    ss["tune_summary"] = res.summary  # exact values, for tests and debugging
    if res.summary is None:
        st.warning(
            "No pair of this range has ground truth (flow and the true ego motion): the "
            "quality needs ground truth, so only the label statistics are shown."
        )
        return
    # Deltas only against the same scene, range and context: the thresholds changed.
    base = prev[1] if prev is not None and prev[0][:4] == res.key[:4] else None
    cols = st.columns(4)
    for j, (m, (label, digits, lower)) in enumerate(METRICS.items()):
        v = res.summary[m]
        delta = None
        if base and not any(_nan(x) for x in (v, base.get(m))):
            delta = f"{v - base[m]:+.{digits}f}"
        cols[j % 4].metric(
            label,
            _fmt(v, digits),
            delta,
            delta_color="inverse" if lower else "normal",
            help="change since the previous thresholds" if delta else None,
        )


def _nan(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def _error_map(res: TuneResult, mtime: int) -> None:
    frames = list(range(res.start, res.stop))
    c1, c2 = st.columns(2)
    i = frames[0]
    if len(frames) > 1:
        i = c1.select_slider("frame", frames, key="tune_view_frame")
    extent = c2.slider("view half-width (m)", 10, 150, 50, 10, key="tune_extent")
    view = _top_down(res.scene, mtime, i, res.key, res.labels[i])
    scored = compute.TN in view.names  # confusion classes, not the ψ-only ones
    what = "ψ against the ground truth" if scored else "ψ (no ground truth for this frame)"
    st.markdown(f"**frame {i}**: {what} (x forward, y left, metres)")
    fig = figures.topdown_figure(view, float(extent))
    st.plotly_chart(fig, key="tune_topdown")
    drawn = sum(len(t.x) for t in fig.data)
    st.caption(
        f"{drawn:,} of {view.total:,} points drawn, a share of every class (a small class "
        "whole). Ground and points without valid flow are not scored."
    )


def _sweep(res: TuneResult, ctrls, cfg: CoarseConfig, mtime: int) -> None:
    numeric = [c for c in ctrls if c.numeric]
    keys = [c.key for c in numeric]
    c1, c2 = st.columns([3, 2])
    qp = st.query_params
    first = qp.get("sweep") if qp.get("sweep") in keys else "dynamic.ratio_tau"
    qn = qp.get("n", "5")
    n0 = min(max(int(qn), 2), 9) if qn.isdigit() else 5
    key = c1.selectbox("threshold", keys, index=keys.index(first), key="sw_key")
    n = c2.slider("values", 2, 9, n0, key="sw_n")
    metrics = st.multiselect(
        "metrics", list(METRICS), ["psi_iou", "cluster_f1", "cluster_pq"], key="sw_metrics",
        format_func=lambda m: METRICS[m][0],
    )  # fmt: skip
    ctrl = numeric[keys.index(key)]
    values = controls.sweep_values(ctrl, n)
    st.caption(
        f"{len(values)} values of `{key}` over its bounds [{ctrl.lo}, {ctrl.hi}]: "
        + ", ".join(map(str, values))
        + f"; each relabels {res.stop - res.start} frames (cached)."
    )
    ss = st.session_state
    # ?sweep=section.name&n=N in the URL runs a sweep on load (shareable views, docs).
    asked = st.query_params.get("sweep") in keys and "tune_sweep" not in ss
    if st.button("run sweep", key="sw_run") or asked:
        ss["tune_sweep"] = {"key": key, "values": values, "cfg": cfg.to_dict(),
                            "range": (res.scene, res.start, res.stop, res.context)}  # fmt: skip
    req = ss.get("tune_sweep")
    if req is None:
        return
    if req["range"] != (res.scene, res.start, res.stop, res.context):
        st.info("the last sweep was of another scene or range; run it again")
        return
    base = CoarseConfig.from_dict(req["cfg"])
    section, name = req["key"].split(".")
    points: list[tuple[object, dict | None, str | None]] = []  # (value, summary, error)
    bar = st.progress(0.0, text=f"sweeping {req['key']}")
    for j, v in enumerate(req["values"]):
        try:
            vcfg = compute.with_value(base, section, name, v)
        except InputError as e:
            points.append((v, None, str(e)))
            continue
        r = _evaluate(res.scene, mtime, res.start, res.stop, res.context, vcfg.to_dict())
        points.append((v, r.summary, None))
        bar.progress((j + 1) / len(req["values"]), text=f"{req['key']} = {v}")
    bar.empty()
    ss["tune_sweep_points"] = points
    if req["cfg"] != cfg.to_dict():
        st.caption("swept around the thresholds at the time of the run; run again for these")
    current = getattr(getattr(base, section), name)
    st.plotly_chart(figures.sweep_figure(req["key"], points, metrics, current), key="sw_plot")
    for v, _, err in points:
        if err:
            st.warning(f"{req['key']} = {v}: {err}")


def _frames_table(res: TuneResult) -> None:
    rows = []
    for r in res.rows:
        q = r.quality or {}
        rows.append({
            "frame": r.frame, "points": r.points, "ground %": 100 * r.ground_share,
            "ψ dynamic %": 100 * r.dynamic_share, "clusters (raw)": r.clusters_raw,
            "clusters": r.clusters, "ego source": r.ego_source, "ICP fitness": r.icp_fitness,
            "ψ IoU": q.get("psi_iou"), "cluster F1": q.get("cluster_f1"),
            "ego err (m)": q.get("ego_trans_err_m"),
        })  # fmt: skip
    st.dataframe(rows, hide_index=True)


def render() -> None:
    st.title("Tune the coarse stage")
    ctrls = controls.controls()
    broken = compute.unreadable_files(data_dir())
    for line in broken:  # the folder's other scenes are still listed
        st.sidebar.error(line)
    try:
        scenes = compute.scene_files(data_dir())
    except InputError as e:
        if not broken:  # else that is the reason, already shown
            st.error(str(e))
        return
    picked = _sidebar(scenes, ctrls)
    if picked is None:
        return
    path, start, stop, context, values = picked
    cfg, error = None, None
    try:
        cfg = controls.config_from_values(values, ctrls, CoarseConfig())
    except InputError as e:
        error = str(e)
    _save(cfg, error, path)
    if cfg is None:
        st.error(f"These thresholds make no sense: {error}")
        return
    st.session_state["tune_cfg"] = cfg.to_dict()
    mtime = path.stat().st_mtime_ns
    try:
        with st.spinner(f"labelling frames {start}..{stop - 1} of {path.name}"):
            res = _evaluate(str(path), mtime, start, stop, context, cfg.to_dict())
    except InputError as e:
        st.error(str(e))
        return
    st.caption(
        f"`{path.name}` frames {start}..{stop - 1} (+{context} context), "
        f"{res.scored} pair(s) scored, config `{cfg.digest()}`, labelled in {res.seconds:.1f} s"
    )
    _metrics(res)
    for line in res.warnings:  # the labels look broken: say so before the figures
        st.warning(f"Label warning: {line}")
    for note in res.notes:
        st.info(note)
    left, right = st.columns([11, 10], gap="medium")
    with left:
        st.subheader("ψ errors, top down")
        _error_map(res, mtime)
    with right:
        st.subheader("threshold sweep")
        if res.summary is None:
            st.info("a sweep scores quality, which needs ground truth")
        else:
            _sweep(res, ctrls, cfg, mtime)
    with st.expander("frames: label statistics and per-pair quality", expanded=True):
        _frames_table(res)
    with st.expander("config (what `save config` writes)"):
        st.code(json.dumps(cfg.to_dict(), indent=2, sort_keys=True), language="json")
