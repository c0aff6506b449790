"""Ground without a scene mask: the grid fallback against Patchwork++ (issue 13, item 3).

Measured against the simulator's ground truth on seeds 9001–9004 (never used to choose
anything) with each of the three simulated sensors (the default 32-beam, the AV2-like
stacked pair and the KITTI-like HDL-64E), and against the map ground of the shared AV2
sweeps. Patchwork++ runs with its default parameters; the sensor's height and frame come
from each frame's sensor pose. The baseline is the grid, in the same run.

    python benchmarks/bench_ground.py
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import time
from pathlib import Path

from semanticflow_core.coarse.config import GroundConfig
from semanticflow_core.coarse.ground import ground_mask
from semanticflow_core.data import open_scene
from semanticflow_core.data.av2 import convert_av2
from semanticflow_core.sim import SimConfig, simulate_scene
from semanticflow_core.sim.variety import SENSORS

from _common import table

ROOT = Path(__file__).resolve().parents[1]
AV2 = ROOT.parent / "shared/data/av2/sensor/val/7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
SEEDS = (9001, 9002, 9003, 9004)
FRAMES = 4
METHODS = ("grid", "patchwork")


def score(frames: list, method: str) -> dict[str, float]:
    tp = fp = fn = 0
    spent = 0.0
    for f in frames:
        truth = f.ground_mask.astype(bool)
        bare = dataclasses.replace(f, ground_mask=None)  # as a scene without a mask
        t = time.perf_counter()
        g = ground_mask(bare, GroundConfig(method=method))
        spent += time.perf_counter() - t
        tp += int((g & truth).sum())
        fp += int((g & ~truth).sum())
        fn += int((~g & truth).sum())
    return {
        "iou": tp / (tp + fp + fn),
        "precision": tp / (tp + fp),
        "recall": tp / (tp + fn),
        "ms": spent / len(frames) * 1e3,
    }


def main() -> None:
    sets: dict[str, list] = {}
    with tempfile.TemporaryDirectory() as d:
        for name in ("vlp32", "av2", "kitti"):
            frames = []
            for seed in SEEDS:
                path = Path(d) / f"{name}_{seed}.h5"
                cfg = SimConfig(frames=FRAMES, seed=seed, lidar=SENSORS[name])
                simulate_scene(cfg, path)
                scene = open_scene(path)
                frames += [scene.frame(i) for i in range(len(scene))]
            sets[f"sim {name}, {len(SEEDS)} × {FRAMES} frames"] = frames
        if AV2.is_dir():
            path = Path(d) / "av2.h5"
            convert_av2(AV2, path)
            scene = open_scene(path)
            sets["AV2 real sweeps (2), map ground"] = [scene.frame(i) for i in range(len(scene))]
        else:
            print(f"(AV2 rows skipped: {AV2} not found)", file=sys.stderr)
        rows = []
        for name, frames in sets.items():
            base = None
            for method in METHODS:
                s = score(frames, method)
                base = base or s["ms"]
                rows.append(
                    [name, method, s["iou"], s["precision"], s["recall"], s["ms"], s["ms"] / base]
                )
    table(
        "Ground without a scene mask: grid fallback vs Patchwork++ (pooled over the frames)",
        ["data", "method", "IoU", "precision", "recall", "ms/frame", "time ratio to grid"],
        rows,
    )


if __name__ == "__main__":
    main()
