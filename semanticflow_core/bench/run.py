"""Every method on the same frames: the paper's Table 1 (flow) and Table 2 (segmentation),
with the run time per frame beside the accuracy.

Flow methods: ``ego`` (ego motion only), ``nsfp``, ``icpflow``, ``semanticflow`` (needs a
checkpoint), ``semanticflow_rigid`` (its flow refined per instance, ``infer --refine
rigid``), ``semanticflow_gated`` (its residual kept on its foreground only, ``infer
--gate foreground``), ``semanticflow_verified`` (``infer --gate verified``) and
``semanticflow_walkers`` (the walkers the network left still, measured over the scene's
frames, ``infer --walkers``; also an instance method).
Segmentation methods: ``coarse`` (the pseudo-labels' clusters), ``dbscan``,
``ward``, ``semanticflow`` (the mask head's foreground grouped by distance and flow,
:mod:`..model.instances`) and ``semanticflow_argmax`` (the paper's l̂ = argmax m). Flow
is scored by the 3-way EPE and dynamic IoU, segmentation against the moving objects,
both over the evaluation region (:mod:`.evaluate`). Methods without confidences give
every segment score 1 for AP. The coarse stage's time is its whole scene's labelling time
per frame (it needs the sequence for DUFOMap).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..baselines.icp_flow import icp_flow
from ..baselines.nsfp import NSFPConfig, nsfp_flow
from ..baselines.segmentation import dbscan_instances, ward_instances
from ..coarse.config import CoarseConfig
from ..coarse.pipeline import label_scene
from ..data.frame import FramePair
from ..data.scene import Scene
from ..errors import InputError
from ..eval.evaluate import SegScores
from ..eval.flow import REGION_PRESETS, BucketTable, FlowScores, bucket_table, eval_mask
from ..eval.objects import dynamic_objects
from ..eval.scoring import score_pair
from ..eval.segmentation import BinaryCounts, binary_counts
from ..eval.tracking import tracking_scores
from ..model.tracks import FrameInstances, Tracker
from .methods import FLOW_METHODS, SEG_METHODS

MODEL_METHODS = (
    "semanticflow",
    "semanticflow_rigid",
    "semanticflow_gated",
    "semanticflow_verified",
    "semanticflow_walkers",
    "semanticflow_argmax",
)


@dataclass
class MethodScores:
    name: str
    flow: FlowScores | None = None
    dynamic: BinaryCounts | None = None
    seg: SegScores | None = None
    seconds: list[float] = field(default_factory=list)
    buckets: BucketTable | None = None  # the AV2 2024 bucketed EPE's sums, flow methods
    # instance methods: (ground-truth moving ids, track ids) per scored pair, tracked by
    # the flow (methods with a flow) and by centroids (the baseline, every method)
    tracks: dict[str, tuple[list, list]] = field(default_factory=dict)
    trackers: dict[str, Tracker] = field(default_factory=dict)
    scenes_tracked: int = 0  # scenes begun, which keeps each scene's track ids apart

    def track(self, pair: FramePair, flow, instance: np.ndarray, mask, objects) -> None:
        """Link this pair's instances to the scene's previous ones (module docstring)."""
        f0 = pair.frame0
        assert pair.ego_motion is not None
        fr = FrameInstances(f0.points, pair.ego_flow() if flow is None else flow, instance,
                            pair.ego_motion, pair.dt_s)  # fmt: skip
        # ids are a scene's own: offset by the scene so two scenes' tracks never pool
        offset = self.scenes_tracked << 24
        for how in ("flow", "centroid") if flow is not None else ("centroid",):
            if how not in self.trackers:
                self.trackers[how] = Tracker(by_flow=how == "flow")
            gt, pred = self.tracks.setdefault(how, ([], []))
            ids = self.trackers[how].step(fr)[mask].astype(np.int64)
            gt.append(np.where(objects > 0, objects.astype(np.int64) + offset, 0))
            pred.append(np.where(ids > 0, ids + offset, 0))

    def row(self) -> dict:
        out: dict = {
            "method": self.name,
            "ms_per_frame": 1e3 * float(np.mean(self.seconds)) if self.seconds else float("nan"),
        }
        if self.flow is not None and self.dynamic is not None:  # a flow method
            s = self.flow.summary()
            out.update(
                {k: s[k] for k in ("bs", "fs", "fd", "three_way")}, dynamic_iou=self.dynamic.iou
            )
            if self.buckets is not None:  # class -> normalised dynamic EPE (1 = no motion)
                out["bucketed"] = {c: d for c, (_, d) in self.buckets.scores().items()}
        if self.seg is not None:
            out.update(self.seg.summary())
        for how, (gt, pred) in self.tracks.items():
            t = tracking_scores(gt, pred)
            out[f"s_assoc_{how}"], out[f"idsw_100_{how}"] = t.s_assoc, t.switches_per_100
        return out


def run_bench(
    scenes: list[Path],
    methods: list[str],
    model=None,
    train_cfg=None,
    max_pairs: int | None = None,
    nsfp: NSFPConfig | None = None,
    progress: Callable[[str], None] | None = None,
    device: str = "cpu",
) -> list[MethodScores]:
    unknown = sorted(set(methods) - set(FLOW_METHODS) - set(SEG_METHODS))
    if unknown:
        raise InputError("--methods", f"unknown: {', '.join(unknown)}")
    if set(MODEL_METHODS) & set(methods) and model is None:
        raise InputError("--methods", "semanticflow needs --checkpoint")
    region = REGION_PRESETS["opensceneflow"]
    nsfp = nsfp or NSFPConfig()
    results: dict[str, MethodScores] = {}
    for m in methods:
        results[m] = MethodScores(m)
        if m in FLOW_METHODS:
            results[m].flow, results[m].dynamic = FlowScores(), BinaryCounts()
        if m in SEG_METHODS:
            results[m].seg = SegScores()
    scored = 0
    for path in scenes:
        for r in results.values():  # tracks do not run from one scene into the next
            r.trackers = {}
            r.scenes_tracked += 1
        with Scene(path) as scene:
            window = None
            if "semanticflow_walkers" in methods:
                from ..model.walkers import FrameWindow

                tc = train_cfg
                window = FrameWindow(scene, tc.inference_crop_m, tc.data.remove_ground,
                                     tc.coarse.cluster)  # fmt: skip
            coarse = None
            if "coarse" in methods:
                t = time.perf_counter()
                coarse = list(label_scene(scene, CoarseConfig()))
                per = (time.perf_counter() - t) / len(scene)
            for i, pair in enumerate(scene.pairs()):
                if max_pairs is not None and i >= max_pairs:
                    break
                f0 = pair.frame0
                if f0.flow is None or pair.ego_motion is None:
                    continue
                scored += 1
                mask = eval_mask(f0.points, f0.ground_mask, f0.valid_flow_mask(), region)
                objects = dynamic_objects(pair)[mask]
                grounds = (_ground(f0), _ground(pair.frame1))
                for m in methods:
                    if progress:
                        progress(f"{path.name} pair {i}: {m}")
                    r = results[m]
                    t = time.perf_counter()
                    flow, labels, score = _run(
                        m,
                        pair,
                        grounds,
                        model,
                        train_cfg,
                        nsfp,
                        coarse[i] if coarse else None,
                        device,
                        (window, i),
                    )
                    r.seconds.append(per if m == "coarse" else time.perf_counter() - t)
                    if flow is not None and r.flow is not None and r.dynamic is not None:
                        r.flow.add(score_pair(pair, flow, region))
                        thr = region.dynamic_speed_mps * pair.dt_s
                        ego = pair.ego_flow()
                        cat = f0.category
                        if cat is None:
                            cat = np.zeros(f0.num_points, np.uint8)
                        table = bucket_table(flow, f0.flow, ego, cat, mask, pair.dt_s)
                        r.buckets = table if r.buckets is None else r.buckets + table
                        r.dynamic = r.dynamic + binary_counts(
                            (np.linalg.norm(flow - ego, axis=1) >= thr)[mask],
                            (np.linalg.norm(f0.flow - ego, axis=1) >= thr)[mask],
                        )
                    if labels is not None and r.seg is not None:
                        r.seg.add(labels[mask], objects, None if score is None else score[mask])
                        if m != "semanticflow_argmax":  # slots are no instances over time
                            r.track(pair, flow, labels, mask, objects)
    if not scored:
        raise InputError(
            scenes[0] if len(scenes) == 1 else f"{len(scenes)} scenes",
            "no pair has flow labels and an ego motion, which bench scores against; "
            "`semanticflow eval PRED.h5 --gt SCENE.h5` scores harm and motion without them",
        )
    return [results[m] for m in methods]


def _ground(frame) -> np.ndarray:
    """The frame's ground mask, or no ground when the scene has none."""
    return frame.ground_mask if frame.ground_mask is not None else np.zeros(frame.num_points, bool)


def _run(
    m: str, pair: FramePair, grounds, model, train_cfg, nsfp, coarse, device="cpu", at=(None, 0)
):
    """(flow or None, labels or None, label scores or None) of method ``m`` on ``pair``;
    ``at``: the scene's :class:`FrameWindow` and the pair's index (walkers)."""
    f0, f1 = pair.frame0, pair.frame1
    ground0, ground1 = grounds
    if m == "ego":
        return pair.ego_flow(), None, None
    if m == "nsfp":
        ng0 = ~ground0
        flow = pair.ego_flow()
        assert pair.ego_motion is not None  # bench scores pairs with an ego motion only
        flow[ng0] = nsfp_flow(f0.points[ng0], f1.points[~ground1], pair.ego_motion, nsfp)
        return flow, None, None
    if m == "icpflow":
        assert pair.ego_motion is not None
        return icp_flow(f0.points, f1.points, pair.ego_motion, ground0, ground1), None, None
    if m == "coarse":
        return None, coarse.cluster, None
    if m == "dbscan":
        return None, dbscan_instances(f0.points, ground0), None
    if m == "ward":
        return None, ward_instances(f0.points, ground0), None
    from ..model.gate import GateConfig
    from ..model.infer import gated_flow, predict_pair, refined_flow
    from ..model.refine import RefineConfig

    ego = pair.ego_motion if pair.ego_motion is not None or coarse is None else coarse.ego_motion
    p = predict_pair(
        model,
        pair,
        train_cfg.inference_crop_m,
        train_cfg.data.remove_ground,
        ego_motion=ego,
        device=device,
    )
    if m == "semanticflow_rigid":
        return refined_flow(pair, p, RefineConfig()), None, None
    if m in ("semanticflow_gated", "semanticflow_verified"):
        mode = "foreground" if m == "semanticflow_gated" else "verified"
        return gated_flow(pair, p, GateConfig(mode=mode)), None, None
    if m == "semanticflow_argmax":
        return None, p.label, p.score
    if m == "semanticflow_walkers":
        from ..model.instances import instance_scores

        window, i = at
        found = window.walkers(i, f0.points, p.flow, p.instance, p.seen, p.ego_motion)
        fg = p.fg_prob if p.fg_prob is not None else np.zeros(f0.num_points, np.float32)
        return found.flow, found.instance, instance_scores(found.instance, fg)
    return p.flow, p.instance, p.instance_score
