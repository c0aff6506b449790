"""Training speed: seconds per step of ``tiny`` today against the code at a baseline
commit (default 115b480, before the pair cache and the paper's losses), same data, same
machine, same run; today's code also as the faster networks of ``--variants`` (model
settings that change the network, off in the presets: their accuracy is measured in
docs/experiments/2026-12-21-train-speed-cpu.md).

Both versions train the ``tiny`` preset (2 pairs a step, every loss term) in their own
process on the same simulated scenes, whose pseudo-labels are computed once beforehand
and read by both. The baseline's tree is checked out with ``git worktree`` into a temporary
folder. Reported per version: the median and mean seconds of the measured steps (the
first ``--warmup`` steps are dropped), their ratio to the baseline, and for today's code
the one-off time to build the pair cache (:mod:`semanticflow_core.train.pair_cache`).

Usage: python benchmarks/bench_train.py [--steps 30] [--warmup 5] [--rounds 3]
       [--baseline 115b480] [--threads N] [--variants pool_first,k2_pool_first]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import table

REPO = Path(__file__).resolve().parents[1]

# Runs in a child process with PYTHONPATH set to the version under test.
CHILD = r"""
import dataclasses, json, sys, time, warnings
from pathlib import Path
warnings.simplefilter("ignore")
from semanticflow_core.train.config import PRESETS
from semanticflow_core.train.loop import train
data, out, steps = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
cfg = dataclasses.replace(PRESETS["tiny"], steps=steps, checkpoint_every=10**6)
cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, **json.loads(sys.argv[4])))
t0 = time.perf_counter()
marks = {}
def progress(step, total, logs):
    marks.setdefault("first", time.perf_counter())
train(cfg, data, out, progress=progress)
lines = [json.loads(ln) for ln in (out / "metrics.jsonl").read_text().splitlines()]
print(json.dumps({"seconds": [ln["seconds"] for ln in lines],
                  "setup": marks["first"] - t0 - lines[0]["seconds"]}))
"""


# Model settings of the variants (ModelConfig fields that change the network).
VARIANTS = {
    "pool_first": {"correlation_pool_first": True},
    "k2": {"iterations": 2},
    "k2_pool_first": {"iterations": 2, "correlation_pool_first": True},
}


def run_version(src: Path, data: Path, steps: int, model: dict, threads: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix="bench_train_run_"))
    env = {**os.environ, "PYTHONPATH": str(src), "GLOG_minloglevel": "2"}
    if threads:
        env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    try:
        res = subprocess.run(
            [
                sys.executable,
                "-c",
                CHILD,
                str(data),
                str(out / "run"),
                str(steps),
                json.dumps(model),
            ],
            env=env,
            cwd=out,  # not the repo: `python -c` puts the cwd first on sys.path
            capture_output=True,
            text=True,
            errors="replace",
            check=True,
        )
    except subprocess.CalledProcessError as e:
        sys.exit(f"bench_train: the run of {src} failed:\n{e.stderr[-2000:]}")
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--baseline", default="115b480")
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--rounds", type=int, default=3, help="alternations of the versions")
    ap.add_argument(
        "--threads", type=int, default=0, help="torch threads in each run (0: torch's default)"
    )
    ap.add_argument(
        "--variants",
        default="k2_pool_first",
        help=f"comma-separated faster networks of today's code to time too ({', '.join(VARIANTS)}; "
        "empty: none)",
    )
    args = ap.parse_args()

    from semanticflow_core.coarse.config import CoarseConfig
    from semanticflow_core.coarse.labels_file import default_labels_path, write_labels
    from semanticflow_core.coarse.pipeline import label_scene
    from semanticflow_core.data import open_scene
    from semanticflow_core.sim import SimConfig, simulate_scenes

    work = Path(tempfile.mkdtemp(prefix="bench_train_"))
    base_src = work / "baseline"
    try:
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "add", "--detach", str(base_src), args.baseline],
            check=True,
            capture_output=True,
        )
        data = work / "data"
        simulate_scenes(SimConfig(frames=8, seed=4242), data, args.scenes)
        t = time.perf_counter()
        for path in sorted(data.glob("scene_*.h5")):
            with open_scene(path) as scene:  # sidecars both versions read as up to date
                cfg = CoarseConfig()
                write_labels(default_labels_path(path), scene, label_scene(scene, cfg), cfg)
        print(f"pseudo-labels for {args.scenes} scenes: {time.perf_counter() - t:.1f} s")

        # Alternate the versions over rounds: this machine's speed drifts by tens of
        # percent over minutes, and interleaving spreads the drift over both.
        versions = [(f"baseline {args.baseline}", base_src, {}), ("today", REPO, {})]
        for v in filter(None, args.variants.split(",")):
            versions.append((f"today, {v} ({_settings(VARIANTS[v])})", REPO, VARIANTS[v]))
        secs = {name: [] for name, _, _ in versions}
        setup = {name: [] for name, _, _ in versions}
        for _ in range(args.rounds):
            for name, src, model in versions:
                r = run_version(src, data, args.steps, model, args.threads)
                secs[name] += r["seconds"][args.warmup :]
                setup[name].append(r["setup"])
        rows, base = [], None
        for name, _, _ in versions:
            med = statistics.median(secs[name])
            base = base or med
            rows.append(
                [
                    name,
                    med,
                    statistics.mean(secs[name]),
                    f"{med / base:.3f}",
                    f"{_spread(secs[name]):.2f}",
                    f"{statistics.median(setup[name]):.1f}",
                ]
            )
        pairs = args.scenes * 7
        table(
            f"Training `tiny`, 2 pairs a step, {args.rounds} rounds of {args.steps} steps "
            f"({args.warmup} dropped each), {pairs} pairs of {args.scenes} simulated scenes, "
            f"{args.threads or torch_threads()} threads",
            [
                "code",
                "s/step (median)",
                "s/step (mean)",
                "ratio",
                "IQR / median",
                "setup before step 1 (s)",
            ],
            rows,
        )
        print(
            "\nsetup: opening the data and, for today's code, building the pair cache "
            "(once per run folder; a resumed run reuses it)."
        )
    finally:
        subprocess.run(
            ["git", "-C", str(REPO), "worktree", "remove", "--force", str(base_src)],
            capture_output=True,
        )
        shutil.rmtree(work, ignore_errors=True)


def _settings(model: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in model.items())


def _spread(xs: list[float]) -> float:
    """Interquartile range over the median: the step-to-step noise of a version."""
    q = statistics.quantiles(xs, n=4)
    return (q[2] - q[0]) / statistics.median(xs)


def torch_threads() -> int:
    import torch

    return torch.get_num_threads()


if __name__ == "__main__":
    main()
