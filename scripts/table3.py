"""The paper's Table 3 on this CPU: the five loss rows, each trained with three seeds.

Each row is its own preset (``train --preset seflow`` ...: the ``tiny`` network, crop,
optimiser and schedule with that row's loss weights and SeFlow's cluster targets, as in
the paper), one training seed each, trained ``--steps`` steps on the same pseudo-labelled
scenes with no validation, so the last checkpoint of every run is the one scored (nothing
is chosen). Runs resume where they stopped; ``--jobs 2`` trains two at a time with one
thread each (1.6 s a step each on two cores, against about 1 s for one run on both).

Then ``semanticflow bench --ablation`` scores every last checkpoint on the test scenes
and prints Table 3 as mean ± std over the seeds of each row (``make table3``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from semanticflow_core.losses.config import PRESETS as LOSS_PRESETS
from semanticflow_core.train.config import PRESETS

ROWS = tuple(LOSS_PRESETS)
BIN = Path(sys.executable).parent


def row_config(row: str, seed: int, steps: int) -> dict:
    """The row's preset (the tiny network, crop, optimiser and schedule with that row's
    losses), one seed, no validation."""
    cfg = dataclasses.replace(
        PRESETS[row], seed=seed, steps=steps, checkpoint_every=max(1, steps // 4)
    )
    return cfg.to_dict()


def train_cmd(data: list[Path], run: Path) -> list[str]:
    cmd = [str(BIN / "semanticflow"), "train", "--data", *map(str, data)]
    cmd += ["--config", str(run / "config.json"), "--out", str(run)]
    return cmd + (["--resume"] if (run / "last.pt").is_file() else [])


def last_checkpoint(run: Path, steps: int) -> Path | None:
    """The run's checkpoint of its final step, or None while it is unfinished."""
    ckpt = run / f"ckpt_{steps:06d}.pt"
    return ckpt if ckpt.is_file() else None


def share_pair_cache(run: Path, runs: list[Path], steps: int) -> None:
    """Link the pair caches of the row's finished runs into ``run``: they are keyed by
    the data and loss config (not the seed), so the run finds them full and skips the
    caching."""
    row = run.name.rsplit("_s", 1)[0]
    for other in runs:
        if other == run or other.name.rsplit("_s", 1)[0] != row:
            continue
        if last_checkpoint(other, steps) is None:
            continue
        for cache in other.glob("pairs-*"):
            link = run / cache.name
            if not link.exists():
                link.symlink_to(cache.resolve(), target_is_directory=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, nargs="+", required=True, help="training scenes")
    p.add_argument("--test", type=Path, nargs="+", required=True, help="test scene folders")
    p.add_argument("--out", type=Path, required=True, help="folder of the 15 runs")
    p.add_argument("--steps", type=int, default=400, help="steps per run")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--max-pairs", type=int, default=3, help="test pairs per scene")
    args = p.parse_args(argv)

    runs = []
    # Seed-major, so that a row's second seed starts after its first has built the pair
    # cache it can share.
    for seed in range(args.seeds):
        for row in ROWS:
            run = args.out / f"{row}_s{seed}"
            run.mkdir(parents=True, exist_ok=True)
            cfg = row_config(row, seed, args.steps)
            path = run / "config.json"
            if path.is_file() and json.loads(path.read_text()) != cfg:
                sys.exit(f"error: {path}: another config is already there; use another --out")
            path.write_text(json.dumps(cfg, indent=2, sort_keys=True) + "\n")
            runs.append(run)

    # One thread per run when they share the cores; the runs' own results do not depend
    # on the thread count beyond float summation order.
    env = {**os.environ, "OMP_NUM_THREADS": str(max(1, 2 // args.jobs))}
    todo = [r for r in runs if last_checkpoint(r, args.steps) is None]
    active: list[tuple[Path, subprocess.Popen, float]] = []
    while todo or active:
        while todo and len(active) < args.jobs:
            run = todo.pop(0)
            share_pair_cache(run, runs, args.steps)
            with open(run / "train.log", "a") as log:  # the child keeps its own handle
                proc = subprocess.Popen(train_cmd(args.data, run), stdout=log, stderr=log, env=env)
            active.append((run, proc, time.time()))
        time.sleep(5)
        for item in list(active):
            run, proc, t0 = item
            if proc.poll() is None:
                continue
            active.remove(item)
            if proc.returncode != 0:
                sys.exit(f"error: {run}: train exited {proc.returncode}; see {run}/train.log")
            print(f"{run.name}: {args.steps} steps in {time.time() - t0:.0f} s", flush=True)

    ckpts = [str(last_checkpoint(r, args.steps)) for r in runs]
    for test in args.test:
        print(f"\n== {test} ==", flush=True)
        cmd = [str(BIN / "semanticflow"), "bench", "--data", str(test), "--methods", "ego"]
        cmd += ["--max-pairs", str(args.max_pairs), "--ablation", *ckpts]
        cmd += ["--json", str(args.out / f"table3_{test.name}.json")]
        subprocess.run(cmd, check=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
