"""How the network's instances are decoded: moving-object PQ and F1 of the default
decoding (:class:`~semanticflow_core.model.instances.InstanceConfig`, foreground
p_fg > 0.5) against other foreground thresholds and grouping parameters, with the coarse
pseudo-labels' clusters on the same pairs, and where the errors are (missed objects,
split or merged ones, false segments on static points).

The network runs once per pair; every decoding groups the same outputs. Run it on
validation scenes only (model selection): the test seeds report, they never choose.

    python benchmarks/bench_instances.py CKPT VAL_DIR [VAL_DIR ...] [--pairs 3] [--coarse]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import numpy as np
import torch

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.pipeline import label_scene
from semanticflow_core.data.scene import Scene
from semanticflow_core.eval.evaluate import SegScores
from semanticflow_core.eval.flow import REGION_PRESETS, eval_mask
from semanticflow_core.eval.objects import dynamic_objects
from semanticflow_core.model.infer import predict_pair
from semanticflow_core.model.instances import InstanceConfig, instance_scores, instances_of
from semanticflow_core.train.checkpoint import load_model

from _common import table

os.environ.setdefault("GLOG_minloglevel", "2")


@dataclasses.dataclass(frozen=True)
class Decoding:
    fg_threshold: float
    cfg: InstanceConfig

    @property
    def name(self) -> str:
        c = self.cfg
        return (
            f"p_fg>{self.fg_threshold:g} link {c.link_m:g} m, dv {c.max_speed_diff_mps:g} m/s, "
            f"min {c.min_points}, cell {c.cell_m:g}"
            + (
                f", link {c.link_per_m:g}·r in [{c.link_min_m:g}, {c.link_m:g}]"
                if c.link_per_m
                else ""
            )
        )


def decodings() -> list[Decoding]:
    """The default, then each parameter moved alone."""
    base = InstanceConfig()
    out = [Decoding(0.5, base)]
    for t in (0.3, 0.4, 0.6, 0.7):
        out.append(Decoding(t, base))
    for link in (1.0, 1.5, 3.0):
        out.append(Decoding(0.5, dataclasses.replace(base, link_m=link)))
    for dv in (1.5, 2.0, 5.0):
        out.append(Decoding(0.5, dataclasses.replace(base, max_speed_diff_mps=dv)))
    for mp in (20, 100, 200):
        out.append(Decoding(0.5, dataclasses.replace(base, min_points=mp)))
    for cell in (0.3, 1.0):
        out.append(Decoding(0.5, dataclasses.replace(base, cell_m=cell)))
    # The link growing with range (at most link_m = 2 m): short near, where neighbours
    # that move alike merge, and long far, where the rings part.
    for per_m, lo in ((0.05, 1.0), (0.1, 1.0), (0.15, 1.0), (0.1, 1.5), (0.2, 1.0)):
        cfg = dataclasses.replace(base, link_per_m=per_m, link_min_m=lo)
        out.append(Decoding(0.5, cfg))
    return out


KINDS = ("objects", "missed", "split", "merged", "low_iou", "segments", "static")


def errors(pred: np.ndarray, gt: np.ndarray, min_gt: int = 50) -> dict[str, int]:
    """Counts per kind: an object is *missed* (no segment covers a tenth of it), *split*
    (its best segment has IoU < 0.5 and another segment also covers a tenth of it) or
    *merged* (its best segment covers another object too); a segment is *static* when
    most of its points are on no moving object."""
    out = dict.fromkeys(KINDS, 0)
    gts = [g for g in np.unique(gt[gt > 0]) if (gt == g).sum() >= min_gt]
    for g in gts:
        on = gt == g
        out["objects"] += 1
        ids, counts = np.unique(pred[on], return_counts=True)
        tenth = 0.1 * on.sum()
        covering = [(i, c) for i, c in zip(ids, counts, strict=True) if i > 0 and c >= tenth]
        if not covering:
            out["missed"] += 1
            continue
        best = max(covering, key=lambda ic: ic[1])[0]
        seg = pred == best
        iou = (seg & on).sum() / (seg | on).sum()
        if iou >= 0.5:
            continue
        if len(covering) > 1:
            out["split"] += 1
        elif (gt[seg] > 0).sum() and len(set(np.unique(gt[seg])) - {0, g}):
            out["merged"] += 1
        else:
            out["low_iou"] += 1
    for s in np.unique(pred[pred > 0]):
        seg = pred == s
        out["segments"] += 1
        if (gt[seg] > 0).mean() < 0.5:
            out["static"] += 1
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", type=Path)
    ap.add_argument("data", type=Path, nargs="+", help="folders of validation scenes")
    ap.add_argument("--pairs", type=int, default=3, help="first pairs of each scene")
    ap.add_argument("--coarse", action="store_true", help="also score the pseudo-labels")
    args = ap.parse_args()
    torch.set_num_threads(max(1, os.cpu_count() or 1))
    model, cfg, _ = load_model(args.checkpoint)
    region = REGION_PRESETS["opensceneflow"]
    decs = decodings()
    scores = {d: SegScores() for d in decs}
    errs = {d: dict() for d in decs}
    coarse_scores, coarse_errs = SegScores(), {}
    secs = {"network": 0.0, "decode": 0.0}
    n_pairs = 0
    scenes = sorted(p for d in args.data for p in d.glob("scene_*.h5"))
    for path in scenes:
        with Scene(path) as scene:
            clusters = list(label_scene(scene, CoarseConfig())) if args.coarse else None
            for i, pair in enumerate(scene.pairs()):
                if i >= args.pairs:
                    break
                f0 = pair.frame0
                mask = eval_mask(f0.points, f0.ground_mask, f0.valid_flow_mask(), region)
                objects = dynamic_objects(pair)[mask]
                t = time.perf_counter()
                p = predict_pair(model, pair, cfg.inference_crop_m, cfg.data.remove_ground)
                secs["network"] += time.perf_counter() - t
                fg = np.zeros(f0.num_points, np.float32)
                fg[p.seen] = 1.0 - torch.sigmoid(p.output.logits[:, 0]).numpy()
                n_pairs += 1
                for d in decs:
                    t = time.perf_counter()
                    inst = instances_of(f0.points, p.flow, fg > d.fg_threshold, pair.dt_s, d.cfg)
                    secs["decode"] += time.perf_counter() - t
                    scores[d].add(inst[mask], objects, instance_scores(inst, fg)[mask])
                    for k, v in errors(inst[mask], objects).items():
                        errs[d][k] = errs[d].get(k, 0) + v
                if clusters is not None:
                    lab = clusters[i].cluster[mask]
                    coarse_scores.add(lab, objects)
                    for k, v in errors(lab, objects).items():
                        coarse_errs[k] = coarse_errs.get(k, 0) + v
    base = scores[decs[0]].summary()
    rows = []
    for d in decs:
        s = scores[d].summary()
        rows.append([d.name, s["pq"], s["f1"], s["pq"] / base["pq"], *(errs[d][k] for k in KINDS)])
    if args.coarse:
        s = coarse_scores.summary()
        rows.append(["coarse pseudo-labels", s["pq"], s["f1"], s["pq"] / base["pq"],
                     *(coarse_errs[k] for k in KINDS)])  # fmt: skip
    table(
        f"Instance decodings of {args.checkpoint.name} on {n_pairs} pairs of {len(scenes)} "
        f"scenes (baseline: the first row, the default)",
        ["decoding", "PQ", "F1", "PQ / default", *KINDS],
        rows,
    )
    print(
        f"\nnetwork {1e3 * secs['network'] / n_pairs:.0f} ms a pair; decoding "
        f"{1e3 * secs['decode'] / (n_pairs * len(decs)):.1f} ms a pair"
    )


if __name__ == "__main__":
    main()
