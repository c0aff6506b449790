"""Evaluation cost and the NSFP-vs-SemanticFlow headline.

* All segmentation metrics on one 90k-point frame (aim: ≤ 1 s); baseline in the same run:
  ``np.unique`` of the labels, the least any metric must do.
* NSFP's time per pair beside SemanticFlow ``tiny`` inference (the shipped checkpoint) on
  the same sample-log pairs: the ratio is the headline. Accuracy of both on those pairs.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from semanticflow_core.baselines.nsfp import nsfp_flow
from semanticflow_core.data import open_scene
from semanticflow_core.eval.flow import FlowScores
from semanticflow_core.eval.scoring import score_pair
from semanticflow_core.eval.segmentation import (
    average_precision,
    match_instances,
    mean_iou,
    rand_index,
)
from semanticflow_core.model.infer import predict_pair
from semanticflow_core.train.checkpoint import load_model

from _common import best_of, table

ROOT = Path(__file__).resolve().parents[1]


def seg_rows() -> list[list]:
    rng = np.random.default_rng(0)
    n = 90_000
    gt = np.where(rng.random(n) < 0.3, rng.integers(1, 60, n), 0)
    pred = np.where(rng.random(n) < 0.9, gt, rng.integers(0, 80, n))
    scores = {int(i): float(rng.random()) for i in np.unique(pred[pred > 0])}
    base = best_of(lambda: (np.unique(pred), np.unique(gt)), repeat=5)
    rows = []
    total = 0.0
    for name, fn in (
        ("P / R / F1 / PQ (matching)", lambda: match_instances(pred, gt)),
        ("Rand index", lambda: rand_index(pred, gt)),
        ("mIoU (Hungarian)", lambda: mean_iou(pred, gt)),
        ("AP (101-point)", lambda: average_precision([(pred, scores, gt)])),
    ):
        t = best_of(fn, repeat=3)
        total += t
        rows.append([name, t * 1e3, t / base])
    rows.append(["all segmentation metrics", total * 1e3, total / base])
    rows.insert(0, ["np.unique of both labelings (baseline)", base * 1e3, 1.0])
    return rows


def nsfp_rows(pairs: int = 3) -> list[list]:
    model, cfg, _ = load_model(ROOT / "checkpoints" / "tiny.pt")
    scene = open_scene(ROOT / "sample_logs" / "scene_000.h5")
    times = {"SemanticFlow tiny": [], "NSFP": []}
    scores = {k: FlowScores() for k in times}
    for i, pair in enumerate(scene.pairs()):
        if i >= pairs:
            break
        t = time.perf_counter()
        flow = predict_pair(model, pair, cfg.inference_crop_m, cfg.data.remove_ground).flow
        times["SemanticFlow tiny"].append(time.perf_counter() - t)
        scores["SemanticFlow tiny"].add(score_pair(pair, flow))
        f0, f1 = pair.frame0, pair.frame1
        t = time.perf_counter()
        flow = pair.ego_flow()
        flow[~f0.ground_mask] = nsfp_flow(
            f0.points[~f0.ground_mask], f1.points[~f1.ground_mask], pair.ego_motion
        )
        times["NSFP"].append(time.perf_counter() - t)
        scores["NSFP"].add(score_pair(pair, flow))
    base = np.mean(times["SemanticFlow tiny"])
    rows = []
    for k, v in times.items():
        s = scores[k].summary()
        rows.append([k, np.mean(v), np.mean(v) / base, s["bs"], s["fs"], s["fd"], s["three_way"]])
    return rows


def main() -> None:
    warnings.simplefilter("ignore")
    table(
        "Segmentation metrics on one 90k-point frame (ms); ratio to np.unique",
        ["metric", "ms", "ratio"],
        seg_rows(),
    )
    print("\nAim: all segmentation metrics on a 90k-point frame in <= 1 s.")
    table(
        "NSFP vs SemanticFlow tiny on sample_logs/scene_000 pairs (2-core CPU)",
        ["method", "s per pair", "ratio to SemanticFlow", "BS", "FS", "FD", "3-way"],
        nsfp_rows(),
    )


if __name__ == "__main__":
    main()
