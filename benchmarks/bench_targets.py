"""The cluster loss's teacher: how far its targets are from the true flow, SeFlow's one
translation per cluster against each cluster's rigid ICP fit (``cluster_target =
"rigid"``), and what each costs per pair (built once per pair by the pair cache).

On simulated scenes of seeds never trained or tuned on (family 9100), pseudo-labelled
with the default coarse config and cropped as the ``tiny`` preset trains; EPE over the
points that move (true flow beyond the true ego flow by more than 0.05 m) and have a
target. Baseline in the same run: SeFlow's targets (and the ego flow alone).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from semanticflow_core.geometry import transform_points
from semanticflow_core.losses.rigid_targets import rigid_cluster_targets
from semanticflow_core.losses.seflow import cluster_targets
from semanticflow_core.sim import SimConfig, simulate_scene
from semanticflow_core.train.config import preset
from semanticflow_core.train.data import TrainingPairs, prepare_labels

from _common import table

os.environ.setdefault("GLOG_minloglevel", "2")
SEEDS = (9101, 9102, 9103, 9104)
FRAMES = 8


def main() -> None:
    tiny = preset("tiny")  # its crop and coarse config; both targets are built below
    cfg = dataclasses.replace(tiny, loss=dataclasses.replace(tiny.loss, cluster_target="seflow"))
    with tempfile.TemporaryDirectory() as tmp:
        scenes = []
        for seed in SEEDS:
            path = Path(tmp) / f"scene_{seed}.h5"
            simulate_scene(dataclasses.replace(SimConfig(), seed=seed, frames=FRAMES), path)
            scenes.append(path)
        labels = prepare_labels(scenes, cfg.coarse, Path(tmp) / "labels")
        ds = TrainingPairs(scenes, labels, cfg)
        err = {"ego flow only": [], "SeFlow (one translation)": [], "rigid (ICP per cluster)": []}
        secs = {"SeFlow (one translation)": 0.0, "rigid (ICP per cluster)": 0.0}
        covered = moving_total = 0
        for k in range(len(ds)):
            s = ds.compute(k)
            si, i = ds.index[k]
            pair = ds.scenes[si].pair(i)
            lab0 = ds.labels[si].frame(i, pair.frame0.num_points)
            keep = ds._keep(pair.frame0.points, lab0.ground)
            true = pair.frame0.flow[keep]
            true_ego = transform_points(pair.ego_motion, s.pc0) - s.pc0
            moving = np.linalg.norm(true - true_ego, axis=1) > 0.05
            ego = (transform_points(s.ego_motion, s.pc0) - s.pc0).astype(np.float32)
            t = torch.from_numpy
            t0 = time.perf_counter()
            seflow, has = cluster_targets(t(s.pc0), t(ego), t(s.pc1), t(s.cluster0), t(s.dyn1))
            t1 = time.perf_counter()
            rigid, _ = rigid_cluster_targets(s.pc0, ego, s.pc1, s.cluster0, s.dyn1)
            t2 = time.perf_counter()
            secs["SeFlow (one translation)"] += t1 - t0
            secs["rigid (ICP per cluster)"] += t2 - t1
            m = moving & has.numpy()
            covered += int(m.sum())
            moving_total += int(moving.sum())
            for name, f in zip(err, (ego, seflow.numpy(), rigid), strict=True):
                err[name].append(np.linalg.norm(f[m] - true[m], axis=1))
    rows = []
    base = np.concatenate(err["SeFlow (one translation)"]).mean()
    for name, e in err.items():
        e = np.concatenate(e)
        ms = f"{secs[name] / len(ds) * 1e3:.0f}" if name in secs else ""
        stats = (e.mean(), np.median(e), np.quantile(e, 0.9), e.mean() / base)
        rows.append([name, *(float(v) for v in stats), ms])
    print(
        f"{len(SEEDS)} scenes × {FRAMES - 1} pairs (seeds {SEEDS[0]}–{SEEDS[-1]}); "
        f"{covered:,} of {moving_total:,} moving points have a target"
    )
    table(
        "Cluster-loss targets against the true flow (moving points with a target)",
        ["targets", "mean EPE (m)", "median", "p90", "mean / SeFlow's", "ms per pair"],
        rows,
    )


if __name__ == "__main__":
    sys.exit(main())
