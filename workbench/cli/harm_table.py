"""The harm report of ``semanticflow eval`` (scores without flow labels) as markdown tables,
and the label sidecar whose coarse ψ it uses (:mod:`semanticflow_core.eval.harm`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import plural

#: Instances listed under the pooled summary, at most.
TOP_INSTANCES = 10


def _f(v, d: int = 4) -> str:
    return "n/a" if v is None or (isinstance(v, float) and np.isnan(v)) else f"{v:.{d}f}"


def resolve_sidecar(scene_path: Path, given: Path | None, scene) -> tuple[object | None, str]:
    """(the label sidecar to read ψ from or None, a line saying which and why).

    ``given`` (``--labels``) must be a label file of this scene; without it the default
    ``SCENE.labels.h5`` beside the scene is used when it exists and was made from this
    scene (its recorded fingerprint), as ``label``, ``review`` and ``infer`` find it."""
    from semanticflow_core.coarse.labels_file import (
        default_labels_path,
        open_labels,
    )
    from semanticflow_core.data.scene import made_from

    if given is not None:
        return open_labels(given, scene), f"coarse ψ: {given}"
    path = default_labels_path(scene_path)
    hint = f"`semanticflow label {scene_path}` writes {path.name}, or give --labels"
    if not path.is_file():
        return None, f"coarse ψ: no label sidecar ({hint}); the ψ-based figures are not computed"
    labels = open_labels(path, scene)
    if not made_from(labels.attrs, scene):
        return None, f"coarse ψ: {path} is of another scene or version ({hint}); not used"
    return labels, f"coarse ψ: {path}"


def sidecar_frames(labels):
    """``frame(i, n)``: ``labels.frame(i, n)``, each frame read once although the harm
    asks for frame i as t and the motion score for it as t and then as t+1 (the last
    three frames are kept)."""
    cache: dict[int, object] = {}

    def frame(i: int, n: int):
        if i not in cache:
            if len(cache) >= 3:
                cache.pop(min(cache))
            cache[i] = labels.frame(i, n)
        return cache[i]

    return frame


def harm_inputs(labels, frame=None):
    """The :data:`~semanticflow_core.eval.evaluate.HarmInputs` of ``labels`` (or of none):
    ψ from the sidecar, and a ground mask for frames the scene gives none (the sidecar's,
    else the coarse stage's ground segmentation with its default config). ``frame``
    (:func:`sidecar_frames`) reads the sidecar; default ``labels.frame``."""
    from semanticflow_core.coarse.config import GroundConfig
    from semanticflow_core.coarse.ground import ground_mask

    read = frame or (labels.frame if labels is not None else None)

    def inputs(i: int, pair):
        f0 = pair.frame0
        psi = ground = None
        if labels is not None:
            lab = read(i, f0.num_points)
            psi, ground = lab.dufo, lab.ground
        if f0.ground_mask is None and (ground is None or not ground.any()):
            ground = ground_mask(f0, GroundConfig())
        return psi, ground

    return inputs


def motion_inputs(labels, frame=None):
    """The :data:`~semanticflow_core.eval.evaluate.MotionInputs` of ``labels`` (or of
    none): the clusters of t, ψ of t+1 and a ground mask of t+1 (the sidecar's, else the
    coarse stage's ground segmentation with its default config). ``frame`` as for
    :func:`harm_inputs`."""
    from semanticflow_core.coarse.config import GroundConfig
    from semanticflow_core.coarse.ground import ground_mask

    read = frame or (labels.frame if labels is not None else None)

    def inputs(i: int, pair):
        f1 = pair.frame1
        cluster = psi1 = ground1 = None
        if labels is not None:
            cluster = read(i, pair.frame0.num_points).cluster
            lab1 = read(i + 1, f1.num_points)
            psi1, ground1 = lab1.dufo, lab1.ground
        if f1.ground_mask is None and (ground1 is None or not ground1.any()):
            ground1 = ground_mask(f1, GroundConfig())
        return cluster, psi1, ground1

    return inputs


def format_motion(motion: dict, cfg, note: str, per_pair: bool, top: int = TOP_INSTANCES) -> str:
    """The motion section of ``eval`` (:mod:`semanticflow_core.eval.motion`): per pair
    (``per_pair``) and pooled, the share of the dynamic objects' points the prediction
    leaves more than the threshold short of each object's rigid fit to t+1, and the
    ``top`` worst objects."""
    pooled = motion["pooled"]
    thr = cfg.short_threshold_m
    lines = [
        f"motion ({plural(pooled['pairs'], 'pair')}; it needs no flow labels): each object "
        "the coarse stage "
        "or the model calls dynamic, registered rigidly onto t+1 (ICP from several starts); "
        f"short: its points the predicted flow leaves more than {thr:g} m from that fit; "
        "unverified: points of objects with no fit",
        note,
        "",
        "| pair | objects | points | short | share short | unverified points |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    rows = [*(motion["pairs"] if per_pair else []), {"pair": "all", **pooled}]
    lines += [
        f"| {r['pair']} | {r['objects']} | {r['points']} | {r['short']} | "
        f"{_f(r['share_short'], 3)} | {r['unverified_points']} |"
        for r in rows
    ]
    worst = pooled["worst"][:top]
    if not worst:
        return "\n".join(lines)
    lines += [
        "",
        f"the {len(worst)} worst objects (most points left short)",
        "",
        "| pair | source | id | points | fitness | fitted motion (m) | predicted (m) | "
        "mean gap (m) | short | x, y (m) |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [
        f"| {o['pair']} | {o['source']} | {o['object_id']} | {o['points']} | "
        f"{_f(o['fitness'], 2)} | {_f(o['fitted_motion_m'], 2)} | "
        f"{_f(o['predicted_motion_m'], 2)} | {_f(o['gap_m'], 2)} | {o['short']} | "
        f"{o['x_m']:.1f}, {o['y_m']:.1f} |"
        for o in worst
    ]
    return "\n".join(lines)


def _deviation_row(name, h: dict, thresholds) -> str:
    cells = [
        str(name),
        str(h["points"]),
        _f(h["median_m"]),
        _f(h["high_m"]),
        *(_f(h["above"][f"{t:g}"]["share"]) for t in thresholds),
        "n/a" if h["static"] is None else str(h["static"]["points"]),
        "n/a" if h["static"] is None else _f(h["static"]["share"]),
        "n/a" if h["instances"] is None else str(len(h["instances"])),
    ]
    return "| " + " | ".join(cells) + " |"


def _header(cfg) -> list[str]:
    thr = cfg.deviation_thresholds_m
    cols = ["pair", "points", "median (m)", f"p{cfg.high_percentile:g} (m)"]
    cols += [f"d > {t:g} m" for t in thr]
    cols += ["static by ψ", f"static d > {cfg.harm_threshold_m:g} m", "instances on static"]
    return ["| " + " | ".join(cols) + " |", "|" + "|".join(["---:"] * len(cols)) + "|"]


def format_harm(harm: dict, cfg, note: str, per_pair: bool) -> str:
    """The harm section: per pair (``per_pair``) and pooled ``‖F − F_ego‖`` figures, the
    pooled harm on static points by range and height band, and the instances on static
    points; ``note`` says where ψ came from."""
    pooled, thr = harm["pooled"], cfg.deviation_thresholds_m
    box = 2 * cfg.region.half_extent_m
    lines = [
        f"harm ({plural(pooled['pairs'], 'pair')}; it needs no flow labels): d = ‖F − F_ego‖ "
        "over the "
        f"non-ground points in the {box:g} m box, F_ego from the poses (d > x: share of "
        "the points; static: the points ψ calls static, and the share of them with d > "
        f"{cfg.harm_threshold_m:g} m)",
        note,
        "",
        *_header(cfg),
    ]
    if per_pair:
        lines += [_deviation_row(p["pair"], p, thr) for p in harm["pairs"]]
    lines.append(_deviation_row("all", pooled, thr))
    if pooled["static"] is None:
        return "\n".join(lines)
    lines += [
        "",
        f"static points (not in ψ) with d > {cfg.harm_threshold_m:g} m, pooled "
        f"over {pooled['psi_pairs']} pairs",
        "",
        "| band | static points | harmed | share |",
        "|---|---:|---:|---:|",
    ]
    s = pooled["static"]
    lines.append(f"| all | {s['points']} | {s['harmed']} | {_f(s['share'])} |")
    for kind in ("range", "height"):
        for b in pooled[f"{kind}_bands"]:
            lines.append(
                f"| {kind} {b['band']} | {b['points']} | {b['harmed']} | {_f(b['share'])} |"
            )
    inst = pooled["instances"]
    if inst is None:
        return "\n".join(lines)
    lines += [
        "",
        f"predicted moving instances mostly (> {cfg.instance_static_share:g}) on points ψ "
        f"calls static: {len(inst)}"
        + (f", the {TOP_INSTANCES} largest" if len(inst) > TOP_INSTANCES else ""),
    ]
    if inst:
        lines += [
            "",
            "| pair | instance | points | static share | mean d (m) |",
            "|---:|---:|---:|---:|---:|",
        ]
        lines += [
            f"| {r['pair']} | {r['instance']} | {r['points']} | {_f(r['static_share'], 3)} | "
            f"{_f(r['mean_deviation_m'])} |"
            for r in inst[:TOP_INSTANCES]
        ]
    return "\n".join(lines)
