"""What tracks and walkers cost at inference: the tracker's step (model/tracks.py, target
≤ 10 % more) and ``infer --walkers`` (model/walkers.py: the frames around each pair read
and brought into it, the still clusters fitted to them) against the network's forward
pass on the same pairs, in the same run.

Baseline: ``predict_pair`` of the shipped tiny.pt on each pair of a default simulated
scene (8 frames, best of 3 per pair); then the tracker over the whole sequence (flow
tracks, and the centroid baseline), and the walkers of every pair with a fresh window
(each frame read once, as ``infer`` reads them), best of 3. The ratio is each one's time
over the forward pass's.

Usage: python benchmarks/bench_tracks.py [--checkpoint checkpoints/tiny.pt]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from semanticflow_core.data import open_scene
from semanticflow_core.model.infer import predict_pair
from semanticflow_core.model.tracks import FrameInstances, Tracker
from semanticflow_core.model.walkers import FrameWindow
from semanticflow_core.sim import SimConfig, simulate_scene
from semanticflow_core.train.checkpoint import load_model

from _common import best_of, table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=Path("checkpoints/tiny.pt"))
    args = ap.parse_args()
    model, cfg, _ = load_model(args.checkpoint)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.h5"
        simulate_scene(SimConfig(frames=8, seed=4242), path)
        with open_scene(path) as scene:
            pairs = list(scene.pairs())
            preds = [predict_pair(model, p, cfg.inference_crop_m, cfg.data.remove_ground)
                     for p in pairs]  # fmt: skip
            forward = sum(
                best_of(lambda p=p: predict_pair(model, p, cfg.inference_crop_m,
                                                 cfg.data.remove_ground), repeat=3)
                for p in pairs
            )  # fmt: skip
            frames = [FrameInstances(p.frame0.points, q.flow, q.instance, q.ego_motion, p.dt_s)
                      for p, q in zip(pairs, preds, strict=True)]  # fmt: skip

            def run(by_flow: bool) -> None:
                tr = Tracker(by_flow=by_flow)
                for fr in frames:
                    tr.step(fr)

            flow_t = best_of(lambda: run(True), repeat=3)
            centroid_t = best_of(lambda: run(False), repeat=3)
            found = [0]

            def walkers() -> None:
                win = FrameWindow(scene, cfg.inference_crop_m, cfg.data.remove_ground,
                                  cfg.coarse.cluster)  # fmt: skip
                found[0] = 0
                for i, (p, q) in enumerate(zip(pairs, preds, strict=True)):
                    w = win.walkers(i, p.frame0.points, q.flow, q.instance, q.seen, q.ego_motion)
                    found[0] += len(np.unique(w.instance[w.mask]))

            walk_t = best_of(walkers, repeat=3)
    n = len(pairs)
    points = sum(p.frame0.num_points for p in pairs) // n
    table(
        f"Tracks at inference: {n} pairs of a simulated scene, {points} points a frame",
        ["what", "ms a pair", "ratio to the forward pass"],
        [
            ["predict_pair (baseline)", 1e3 * forward / n, 1.0],
            ["tracker step, by the flow", 1e3 * flow_t / n, flow_t / forward],
            ["tracker step, centroids", 1e3 * centroid_t / n, centroid_t / forward],
            [f"walkers ({found[0]} found)", 1e3 * walk_t / n, walk_t / forward],
        ],
    )


if __name__ == "__main__":
    main()
