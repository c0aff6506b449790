"""Labelling a dataset: eight simulated scenes labelled serially, with ``--jobs 2`` and on
a local Ray (``--ray``), each from scratch, all in one run; then the hours that Argoverse
2's train split (700 logs of about 157 sweeps) would take at each measured cost, on this
machine and per core.

The wall time is the whole command, process and Ray start-up included, as a user waits
for it. Simulated sweeps hold about 45k points, AV2's 99k; the AV2 projection scales by
the single-frame cost ratio measured in ``bench_coarse.py`` (980 against 480 ms per
frame), since the coarse stage's cost grows with the points.

Usage: python benchmarks/bench_dataset.py [--scenes 8] [--frames 6]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import table

AV2_TRAIN_FRAMES = 700 * 157
AV2_OVER_SIM = 980 / 480  # ms per frame, AV2 sweep against a simulated one (bench_coarse)


def _label(folder: Path, *flags: str) -> float:
    argv = [sys.executable, "-m", "workbench.cli", "label", str(folder), *flags]
    t = time.perf_counter()
    res = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if res.returncode != 0:
        raise SystemExit(f"bench_dataset: label {' '.join(flags)} failed:\n{res.stderr[-2000:]}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", type=int, default=8)
    ap.add_argument("--frames", type=int, default=6)
    args = ap.parse_args()
    try:
        import ray  # noqa: F401

        modes = [("serial", ()), ("--jobs 2", ("--jobs", "2")), ("--ray (local)", ("--ray",))]
    except ImportError:
        modes = [("serial", ()), ("--jobs 2", ("--jobs", "2"))]
        print("ray is not installed: the --ray row is left out")

    cores = os.cpu_count() or 1
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "src"
        subprocess.run(
            [sys.executable, "-m", "workbench.cli", "simulate", str(src),
             "--scenes", str(args.scenes), "--frames", str(args.frames), "--seed", "14000"],
            check=True, capture_output=True,
        )  # fmt: skip
        frames = args.scenes * args.frames
        base = None
        for name, flags in modes:
            d = Path(tmp) / name.split()[0].strip("-")
            d.mkdir()
            for p in sorted(src.glob("scene_*.h5")):
                os.link(p, d / p.name)  # the same scenes, their sidecars apart
            wall = _label(d, *flags)
            base = base or wall
            per_frame = wall / frames
            hours = AV2_TRAIN_FRAMES * per_frame * AV2_OVER_SIM / 3600
            rows.append([name, wall, frames / wall, base / wall, hours, hours * cores])
    table(
        f"label, {args.scenes} simulated scenes × {args.frames} frames, {cores} cores",
        ["mode", "wall s", "frames/s", "speed-up vs serial", "AV2 train h here",
         "AV2 train core-h"],
        rows,
    )  # fmt: skip


if __name__ == "__main__":
    main()
