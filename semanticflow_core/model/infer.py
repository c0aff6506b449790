"""Inference over a scene: every point of every frame with a successor gets a flow and a
label, written in the predictions layout of DESIGN.md (``flow`` (N, 3), ``label`` (N,
int32, argmax of M)), plus ``label_score`` (N, the softmax probability of that label),
``instance`` (N, int32: the mask head's foreground grouped into instances by distance
and flow, :mod:`.instances`, which is what ``eval`` and ``bench`` score),
``instance_score`` (their confidences, for AP), ``track`` (N, int32: the instances
linked across frames by the flow, :mod:`.tracks`; 0 = none) and the ``ego_motion`` used.

Points the network does not see (ground, when the run removed it; points outside the
training crop) get the ego flow and label 0. F_ego comes from the poses; a scene without
them takes it from the coarse stage (Algorithm 2: ICP between the static backgrounds of t
and t+1, seeded by chained ICP), read from an up-to-date label sidecar or computed once
for the scene (:func:`coarse_ego_motions`), never from ICP over every point, which moving
objects pull off.

A scene read with ``drop_invalid`` still gets a row per point of its file: the dropped
points get label 0, no instance, and the ego flow of the sensor origin (their
coordinates are not numbers), and ``point_valid`` marks them (:mod:`..data.validity`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..coarse.config import CoarseConfig
from ..coarse.ground import ground_mask
from ..coarse.labels_file import default_labels_path, open_labels, up_to_date
from ..coarse.pipeline import label_scene
from ..data.frame import FramePair
from ..data.scene import Scene, SceneWriter
from ..data.validity import expand, with_validity
from ..errors import InputError
from ..geometry import ground_height, transform_points
from ..grouping import group_instances
from ..trace import Trace
from .gate import GateConfig, gate_keep, gated
from .instances import InstanceConfig, instance_scores, split_instances
from .network import ModelBatch, ModelOutput, SemanticFlowNet
from .refine import RefineConfig, refine_rigid
from .tracks import FrameInstances, Tracker, TrackingConfig
from .walkers import FrameWindow, WalkerConfig


@dataclass(frozen=True)
class Prediction:
    """A pair's prediction over all points of t: flow (N, 3), label (N,), and the network's
    output on the points it saw (``seen``), with each GRU iteration when asked for.
    ``instance`` are the instances of the mask head's foreground, grouped by distance and
    flow (:mod:`.instances`), with their confidences ``instance_score``; ``label`` is the
    paper's argmax of the masks."""

    flow: np.ndarray
    label: np.ndarray
    score: np.ndarray  # (N,) softmax probability of the predicted label (1 for unseen)
    seen: np.ndarray
    ego_motion: np.ndarray
    output: ModelOutput | None  # None for a prediction read from a file (no network output)
    instance: np.ndarray  # (N,) int32, 0 = no moving instance
    instance_score: np.ndarray  # (N,) float32
    seen1: np.ndarray | None = None  # (M,) bool, the points of t+1 the network saw
    fg_prob: np.ndarray | None = None  # (N,) L_BF's p_fg (0 for unseen points)
    cut: np.ndarray | None = None  # (N,) bool, foreground t+1 shows still (.split)
    track: np.ndarray | None = None  # (N,) int32 track ids (.tracks; 0 = none)


def predict_pair(
    model: SemanticFlowNet,
    pair: FramePair,
    crop_m: float,
    remove_ground: bool,
    ground_cfg=None,
    device: str = "cpu",
    keep_iterations: bool = False,
    ego_motion: np.ndarray | None = None,
    trace: Trace | None = None,
) -> Prediction:
    """Run the network on one pair (see the module docstring for unseen points).

    With ``trace``, records under ``model/gru`` the full-resolution flow and label after
    each GRU iteration (``flow_<k>``, ``label_<k>``, k = 1..K) and under ``model/output``
    the final flow, label and score, keyed by frame t's timestamp.
    """
    from ..coarse.config import GroundConfig

    keep_iterations = keep_iterations or trace is not None

    gcfg = ground_cfg or GroundConfig()
    f0, f1 = pair.frame0, pair.frame1
    em = ego_motion if ego_motion is not None else pair.ego_motion
    if em is None:
        raise InputError(
            f"frame {f0.timestamp_ns}",
            "the pair has no ego motion (no poses); pass the coarse stage's (infer_scene does)",
        )
    em = np.array(em, np.float64)  # a writable copy: torch warns on read-only arrays
    keep0 = np.ones(f0.num_points, bool)
    keep1 = np.ones(f1.num_points, bool)
    g1 = ground_mask(f1, gcfg)
    if remove_ground:
        keep0 &= ~ground_mask(f0, gcfg)
        keep1 &= ~g1
    if crop_m > 0:
        keep0 &= (np.abs(f0.points[:, :2]) < crop_m).all(axis=1)
        keep1 &= (np.abs(f1.points[:, :2]) < crop_m).all(axis=1)
    t = lambda a: torch.as_tensor(a, dtype=torch.float32, device=device)  # noqa: E731
    mb = ModelBatch(
        t(f0.points[keep0]),
        torch.zeros(int(keep0.sum()), dtype=torch.long, device=device),
        t(f1.points[keep1]),
        torch.zeros(int(keep1.sum()), dtype=torch.long, device=device),
        t(em[None]),
        t([ground_height(f1.points, g1)]),
    )
    with torch.no_grad():
        out = model(mb, keep_iterations=keep_iterations)
    ego_flow = (transform_points(em, f0.points) - f0.points).astype(np.float32)
    flow = ego_flow.astype(np.float64)
    label = np.zeros(f0.num_points, np.int32)
    score = np.ones(f0.num_points, np.float32)
    prob, arg = torch.softmax(out.logits, dim=1).max(dim=1)
    flow[keep0] = out.flow.cpu().numpy()
    label[keep0] = arg.cpu().numpy().astype(np.int32)
    score[keep0] = prob.cpu().numpy()
    flow = flow.astype(np.float32)  # as written: instances are those of the stored flow
    fg_prob = np.zeros(f0.num_points, np.float32)  # unseen points are background
    fg_prob[keep0] = 1.0 - torch.sigmoid(out.logits[:, 0]).cpu().numpy()  # L_BF's p_fg
    instance, cut = split_instances(
        f0.points, flow, fg_prob > 0.5, pair.dt_s, next_frame=(ego_flow, f1.points[keep1])
    )
    instance_score = instance_scores(instance, fg_prob)
    if trace is not None:
        ts = f0.timestamp_ns
        for k, (fk, mk) in enumerate(out.iterations, start=1):
            flow_k, label_k = flow.copy(), label.copy()
            flow_k[keep0] = fk.cpu().numpy()
            label_k[keep0] = mk.argmax(dim=1).cpu().numpy()
            trace.put("model/gru", f"flow_{k}", flow_k.astype(np.float32), ts)
            trace.put("model/gru", f"label_{k}", label_k, ts)
        outputs = {"flow": flow, "label": label, "score": score, "seen": keep0}
        for key, value in {**outputs, "instance": instance}.items():
            trace.put("model/output", key, value, ts)
    return Prediction(
        flow, label, score, keep0, em, out, instance, instance_score, keep1, fg_prob, cut
    )


def refined_flow(pair: FramePair, p: Prediction, cfg: RefineConfig) -> np.ndarray:
    """``p``'s flow with its moving instances fitted rigidly to frame t+1, and so each
    piece of the foreground the instance cut took off (``p.cut``, :mod:`.split`): t+1
    shows it standing still, which its fit finds, or the cut was wrong, and its fit
    finds the motion."""
    pc0 = pair.frame0.points
    ego = transform_points(p.ego_motion, pc0) - pc0
    label = p.instance
    if p.cut is not None and p.cut.any():
        ids = InstanceConfig()  # the pieces are grouped as predict_pair's instances are
        pieces = group_instances(pc0, p.flow, p.cut, ids.link_m, ids.max_speed_diff_mps *
                                 pair.dt_s, ids.min_points, ids.cell_m)  # fmt: skip
        label = np.where(pieces > 0, pieces + int(label.max()), label)
    return refine_rigid(pc0, pair.frame1.points, p.flow, label, ego, p.seen1, cfg).flow


def gated_flow(pair: FramePair, p: Prediction, cfg: GateConfig, flow=None) -> np.ndarray:
    """``flow`` (default ``p.flow``) with the ego flow wherever the gate drops ΔF."""
    pc0 = pair.frame0.points
    ego = transform_points(p.ego_motion, pc0) - pc0
    flow = p.flow if flow is None else flow
    pc1 = pair.frame1.points if p.seen1 is None else pair.frame1.points[p.seen1]
    fg = p.fg_prob if p.fg_prob is not None else np.zeros(len(pc0), np.float32)  # read files
    keep = gate_keep(fg, p.instance, cfg, (pc0, flow, ego, pc1))
    if cfg.mode == "verified" and p.cut is not None:
        keep &= ~p.cut  # t+1 shows these standing still beside a mover (.split)
    return gated(flow, ego, keep)


def has_ego_motion(scene: Scene) -> bool:
    """Every pair has an ego motion from poses or a stored ``ego_motion``."""
    poses = all(scene.has_key(i, "pose") for i in range(len(scene)))
    return poses or all(scene.has_key(i, "ego_motion") for i in range(scene.num_pairs))


def coarse_ego_motions(
    scene: Scene, cfg: CoarseConfig, progress: Callable[[int, int], None] | None = None
) -> list[np.ndarray | None]:
    """The coarse stage's F_ego of every pair: from the scene's label sidecar when it is
    up to date with ``cfg``, else from running the coarse stage over the scene."""
    sidecar = default_labels_path(scene.path)
    if up_to_date(sidecar, scene, cfg):
        labels = open_labels(sidecar, scene)
        return [labels.frame(i).ego_motion for i in range(scene.num_pairs)]
    return [lab.ego_motion for lab in label_scene(scene, cfg, progress=progress)][:-1]


def infer_scene(
    model: SemanticFlowNet,
    scene: Scene,
    out: Path,
    crop_m: float,
    remove_ground: bool,
    attrs: dict,
    device: str = "cpu",
    progress: Callable[[int, int], None] | None = None,
    coarse: CoarseConfig | None = None,
    refine: RefineConfig | None = None,
    gate: GateConfig | None = None,
    tracking: TrackingConfig | None = None,
    walkers: WalkerConfig | None = None,
) -> int:
    """Predict every pair of ``scene`` into ``out`` (atomically); returns frames written.
    Without poses, F_ego is the coarse stage's (``coarse``: the run's CoarseConfig).
    ``refine`` replaces each moving instance's flow by its rigid fit (:mod:`.refine`);
    ``gate`` then gives the ego flow to the points the network does not call moving
    (:mod:`.gate`). ``walkers`` then adds the slow movers the model left still, measured
    over the frames around each pair (:mod:`.walkers`). Each point also gets a ``track``
    id, its instance linked across the frames by the written flow (:mod:`.tracks`), and
    the file the tracks' summaries (attribute ``tracks``, JSON: frames, point counts, mean
    speed)."""
    coarse = coarse or CoarseConfig()
    egos = None if has_ego_motion(scene) else coarse_ego_motions(scene, coarse)
    tracker = Tracker(tracking or TrackingConfig())
    window = None
    if walkers is not None:
        window = FrameWindow(scene, crop_m, remove_ground, coarse.cluster, walkers, egos)
    with SceneWriter(out, attrs=attrs) as w:
        for i, pair in enumerate(scene.pairs()):
            em = None if egos is None else egos[i]
            p = predict_pair(model, pair, crop_m, remove_ground, device=device, ego_motion=em)
            flow = p.flow if refine is None else refined_flow(pair, p, refine)
            if gate is not None and gate.mode != "off":
                flow = gated_flow(pair, p, gate, flow)
            f0 = pair.frame0
            instance, instance_score = p.instance, p.instance_score
            if window is not None:
                found = window.walkers(i, f0.points, flow, instance, p.seen, p.ego_motion)
                flow, instance = found.flow, found.instance
                if found.mask.any() and p.fg_prob is not None:  # a walker's confidence: its p_fg
                    instance_score = instance_scores(instance, p.fg_prob)
            track = tracker.step(FrameInstances(f0.points, flow, instance, p.ego_motion,
                                                pair.dt_s))  # fmt: skip
            valid = scene.point_valid(i)
            origin_flow = p.ego_motion[:3, 3].astype(np.float32)  # transform(T, 0) - 0
            data = {
                "flow": expand(flow, valid, origin_flow),
                "label": expand(p.label, valid, 0),
                "label_score": expand(p.score, valid, 1.0),  # as unseen points
                "instance": expand(instance, valid, 0),
                "instance_score": expand(instance_score, valid, 0.0),
                "track": expand(track, valid, 0),
            }
            w.add_group(
                pair.frame0.timestamp_ns,
                with_validity({**data, "ego_motion": p.ego_motion}, valid),
            )
            if progress:
                progress(i + 1, scene.num_pairs)
        w.set_attr("tracks", json.dumps([t.to_json() for t in tracker.summary()]))
        w.set_attr("tracking", json.dumps(tracker.cfg.to_dict()))
        return w.count
