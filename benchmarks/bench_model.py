"""The network: inference latency, training speed and memory, and the paper's ablation.

* Inference per pair at 30k and 90k points for ``tiny`` and ``paper`` on this machine's
  CPU (and its GPU when there is one); baseline in the same run: ``tiny`` at 30k points.
* Training steps/s and peak memory (RSS) of ``tiny``; baseline: its inference time.
* Table 3 on simulated scenes: every row trained for the same steps on the same scenes,
  scored (BS, FS, FD, 3-way EPE) on scenes from seeds never trained on, beside the
  ego-motion-only flow.

Usage: python benchmarks/bench_model.py [--steps N] [--skip-ablation]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.labels_file import default_labels_path, write_labels
from semanticflow_core.coarse.pipeline import label_scene
from semanticflow_core.data import open_scene
from semanticflow_core.eval.flow import FlowScores
from semanticflow_core.eval.scoring import ego_only, score_pair
from semanticflow_core.model import MODEL_PRESETS, ModelBatch, SemanticFlowNet
from semanticflow_core.model.infer import predict_pair
from semanticflow_core.sim import SimConfig, simulate_scene
from semanticflow_core.train.checkpoint import load_model
from semanticflow_core.train.config import PRESETS
from semanticflow_core.train.loop import train

from _common import best_of, table

os.environ.setdefault("GLOG_minloglevel", "2")
ABLATION = ("seflow", "seflow+bf", "seflow+bf+rigid", "seflow+bf+rigid+smc", "full")
TRAIN_SEEDS, TEST_SEEDS = (100,), (9101, 9102, 9103)


def latency_rows() -> list[list]:
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    rows, base = [], None
    rng = np.random.default_rng(0)
    for device in devices:
        for name in ("tiny", "paper"):
            net = SemanticFlowNet(MODEL_PRESETS[name]).to(device).eval()
            for n in (30_000, 90_000):
                pc0 = torch.from_numpy(rng.uniform(-30, 30, (n, 3)).astype(np.float32)).to(device)
                zeros = torch.zeros(n, dtype=torch.long, device=device)
                x = ModelBatch(pc0, zeros, pc0 + 0.1, zeros, torch.eye(4, device=device)[None])

                def run(net=net, x=x, device=device):
                    with torch.no_grad():
                        net(x)
                    if device == "cuda":
                        torch.cuda.synchronize()

                run()
                t = best_of(run, repeat=3)
                base = base or t
                label = torch.cuda.get_device_name() if device == "cuda" else "CPU (2 cores)"
                rows.append([label, name, n, t * 1e3, t / base])
    return rows


def prepare(d: Path, seeds, frames: int) -> list[Path]:
    paths = []
    for seed in seeds:
        p = d / f"s{seed}.h5"
        simulate_scene(SimConfig(frames=frames, seed=seed), p)
        with open_scene(p) as scene:  # labels beside the scene: every run reuses them
            write_labels(
                default_labels_path(p), scene, label_scene(scene, CoarseConfig()), CoarseConfig()
            )
        paths.append(p)
    return paths


def train_speed_rows(data: Path, d: Path) -> list[list]:
    steps = 10
    cfg = dataclasses.replace(PRESETS["tiny"], steps=steps, checkpoint_every=steps)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    train(cfg, data, d / "speed")
    per_step = (time.perf_counter() - t) / steps
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3
    model, tcfg, _ = load_model(d / "speed" / "last.pt")
    pair = open_scene(sorted(data.glob("s*.h5"))[0]).pair(0)
    infer = best_of(lambda: predict_pair(model, pair, tcfg.inference_crop_m, True), repeat=3)
    return [
        [
            "tiny",
            cfg.batch_size,
            1 / per_step,
            per_step * 1e3,
            peak,
            (peak - rss0 / 1e3),
            per_step / infer,
        ]
    ]


def ablation_rows(train_dir: Path, test: list[Path], d: Path, steps: int) -> list[list]:
    rows = []
    for name in ABLATION:
        cfg = dataclasses.replace(PRESETS[name], steps=steps, checkpoint_every=steps)
        train(cfg, train_dir, d / name)
        model, tcfg, _ = load_model(d / name / "last.pt")
        rows.append(
            [
                name,
                *_score(
                    test,
                    lambda p, m=model, c=tcfg: (
                        predict_pair(m, p, c.inference_crop_m, c.data.remove_ground).flow
                    ),
                ),
            ]
        )
    rows.append(["ego motion only", *_score(test, ego_only)])
    return rows


def _score(scenes: list[Path], fn) -> list[float]:
    pooled = FlowScores()
    for p in scenes:
        with open_scene(p) as scene:
            for pair in scene.pairs():
                pooled.add(score_pair(pair, fn(pair)))
    s = pooled.summary()
    return [s["bs"], s["fs"], s["fd"], s["three_way"]]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--skip-ablation", action="store_true")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    table(
        "Inference per pair (ms); ratio to tiny at 30k points on the CPU",
        ["device", "preset", "points", "ms", "ratio"],
        latency_rows(),
    )
    print("\nAim: tiny <= 300 ms per 30k-point pair on 2 cores.")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "train").mkdir()
        (d / "test").mkdir()
        prepare(d / "train", TRAIN_SEEDS, 20)
        table(
            "Training speed of tiny (batch of pairs per step); ratio to one inference",
            [
                "preset",
                "batch",
                "steps/s",
                "ms/step",
                "peak RSS (MB)",
                "RSS growth (MB)",
                "ratio to inference",
            ],
            train_speed_rows(d / "train", d),
        )
        if args.skip_ablation:
            return
        test = prepare(d / "test", TEST_SEEDS, 10)
        table(
            f"Table 3 ablation: {args.steps} steps each on seed {TRAIN_SEEDS}, scored on "
            f"seeds {TEST_SEEDS} (3-way EPE in m, 70 m box, ground excluded)",
            ["row", "BS", "FS", "FD", "3-way"],
            ablation_rows(d / "train", test, d, args.steps),
        )


if __name__ == "__main__":
    main()
