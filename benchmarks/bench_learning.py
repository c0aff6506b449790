"""Can the network learn? ``tiny_sup`` (or any preset) trained on many short simulated
scenes, scored on scenes of held-out seeds, beside the ego-motion-only flow in the same run.

Seed ranges (fixed, documented in docs/model.md): training scenes come from seed 11000
(``--train-scenes`` scenes of ``--frames`` frames), test scenes from seed 13000; each
scene's own seed is drawn from its family's seed, so the two never share a scene. Data
and the run live under ``--work`` (default ``runs/learning``); simulation and training
resume, so an interrupted benchmark picks up where it stopped.

Usage: python benchmarks/bench_learning.py [--preset tiny_sup] [--steps 1200]
       [--train-scenes 48] [--frames 8] [--work runs/learning] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
import warnings
from pathlib import Path

import numpy as np

from _common import table

os.environ.setdefault("GLOG_minloglevel", "2")
TRAIN_SEED, TEST_SEED = 11000, 13000


def _override(cfg, items: list[str]):
    """``key=value`` (JSON values; dotted keys reach nested configs) applied to ``cfg``."""
    for item in items:
        key, value = item.split("=", 1)
        *path, last = key.split(".")
        subs = [cfg]
        for p in path:
            subs.append(getattr(subs[-1], p))
        new = dataclasses.replace(subs[-1], **{last: json.loads(value)})
        for parent, p in zip(reversed(subs[:-1]), reversed(path), strict=True):
            new = dataclasses.replace(parent, **{p: new})
        cfg = new
    return cfg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="tiny_sup")
    ap.add_argument("--steps", type=int, default=1200)
    ap.add_argument("--train-scenes", type=int, default=48)
    ap.add_argument("--test-scenes", type=int, default=3)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--work", type=Path, default=Path("runs/learning"))
    ap.add_argument("--name", default=None, help="run folder name (default: the preset)")
    ap.add_argument("--set", nargs="*", default=[], help="config overrides, KEY=JSON")
    args = ap.parse_args()

    from semanticflow_core.data import open_scene, scene_files
    from semanticflow_core.eval.scoring import ego_only, score_scene
    from semanticflow_core.model.infer import predict_pair
    from semanticflow_core.sim import SimConfig, simulate_scenes
    from semanticflow_core.train.checkpoint import load_model
    from semanticflow_core.train.config import PRESETS
    from semanticflow_core.train.loop import train

    warnings.simplefilter("ignore")
    train_dir = args.work / f"train_{TRAIN_SEED}_{args.train_scenes}x{args.frames}"
    test_dir = args.work / f"test_{TEST_SEED}_{args.test_scenes}x{args.frames}"
    t = time.perf_counter()
    simulate_scenes(SimConfig(frames=args.frames, seed=TRAIN_SEED), train_dir, args.train_scenes)
    simulate_scenes(SimConfig(frames=args.frames, seed=TEST_SEED), test_dir, args.test_scenes)
    print(f"data ready in {time.perf_counter() - t:.0f} s: {train_dir}, {test_dir}")

    cfg = _override(dataclasses.replace(PRESETS[args.preset], steps=args.steps), args.set)
    run = args.work / (args.name or args.preset)
    t = time.perf_counter()

    def progress(step, total, logs):
        if step % 100 == 0 or step == total:
            terms = " ".join(f"{k}={v:.4f}" for k, v in logs.items() if k not in ("step",))
            print(f"step {step}/{total} {terms}", flush=True)

    if not (run / "last.pt").exists() or _step(run) < args.steps:
        train(cfg, train_dir, run, resume=(run / "last.pt").exists(), progress=progress)
    print(f"trained in {time.perf_counter() - t:.0f} s")

    model, tcfg, state = load_model(run / "last.pt")

    def net(pair):
        return predict_pair(model, pair, tcfg.inference_crop_m, tcfg.data.remove_ground).flow

    rows = []
    methods = ((f"{args.preset} ({state['step']} steps)", net), ("ego motion only", ego_only))
    for name, fn in methods:
        per = [score_scene(open_scene(p), fn).summary() for p in scene_files(test_dir)]
        mean = {k: float(np.nanmean([s[k] for s in per])) for k in ("bs", "fs", "fd", "three_way")}
        rows.append([name, mean["bs"], mean["fs"], mean["fd"], mean["three_way"]])
    table(
        f"{run.name}: trained on {args.train_scenes} scenes x {args.frames} frames "
        f"(seed {TRAIN_SEED}), scored on {args.test_scenes} held-out scenes (seed {TEST_SEED}); "
        "EPE (m), mean over scenes",
        ["flow", "BS", "FS", "FD", "3-way"],
        rows,
    )


def _step(run: Path) -> int:
    from semanticflow_core.train.checkpoint import load_checkpoint

    return load_checkpoint(run / "last.pt")["step"]


if __name__ == "__main__":
    main()
