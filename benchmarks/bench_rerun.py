"""Rerun logging: its cost beside the pipeline's per frame, the recording's size per frame
(and which layers make it), and memory while logging a 150-frame scene.

    python benchmarks/bench_rerun.py [--frames 150] [--no-model]

Baseline in the same run: the pipeline (coarse stage, model, losses, metrics) that
produces each frame; logging is reported as a ratio of it. Memory is the process's
resident set after each frame: streaming means it stops growing after the first frames.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.data import open_scene
from semanticflow_core.inspect import inspect_scene, load_setup
from semanticflow_core.sim import SimConfig, simulate_scene
from workbench.rerun_log.blueprint import default_blueprint
from workbench.rerun_log.logger import FrameLogger, log_static
from workbench.rerun_log.readback import read_recording

from _common import table

os.environ.setdefault("GLOG_minloglevel", "2")
REPO = Path(__file__).resolve().parents[1]


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--no-model", action="store_true", help="data and coarse stage only")
    ap.add_argument(
        "--no-log",
        action="store_true",
        help="the pipeline alone: the memory baseline the logging run is compared with",
    )
    args = ap.parse_args()
    import rerun as rr

    work = Path(tempfile.mkdtemp(prefix="bench_rerun_"))
    scene_path = work / "scene.h5"
    t = time.perf_counter()
    simulate_scene(SimConfig(frames=args.frames, seed=4242), scene_path)
    print(f"simulated {args.frames} frames in {time.perf_counter() - t:.0f} s")
    model = None if args.no_model else load_setup(REPO / "checkpoints" / "tiny.pt")
    out = work / "scene.rrd"
    rec = rr.RecordingStream("semanticflow-bench")
    rec.save(str(out), default_blueprint=default_blueprint())
    log_static(rec, {"coarse": CoarseConfig().to_dict()})
    logger = FrameLogger(rec)
    pipe, log, rss, points = [], [], [], []
    with open_scene(scene_path) as scene:
        states = inspect_scene(scene, range(len(scene)), CoarseConfig(), model)
        t0 = time.perf_counter()
        for state in states:
            t1 = time.perf_counter()
            if not args.no_log:
                logger.log(state)
            t2 = time.perf_counter()
            pipe.append(t1 - t0)
            log.append(t2 - t1)
            points.append(state.pair.frame0.num_points)
            del state  # the logger keeps nothing of it: this is what streaming means
            rss.append(rss_mb())
            t0 = time.perf_counter()
    rec.flush()
    rec.disconnect()
    n = len(log)
    size = out.stat().st_size / 1e6
    # The first frame carries pass 1 of the coarse stage (DUFOMap over the whole scene).
    p, lg = np.array(pipe[1:]), np.array(log[1:])
    table(
        f"Per frame ({n} frames, {np.mean(points):.0f} points each, "
        f"{'no model' if args.no_model else 'tiny model'}; CPU)",
        ["", "mean ms", "median ms", "ratio to pipeline"],
        [
            ["pipeline (coarse, model, losses, metrics)", 1e3 * p.mean(), 1e3 * np.median(p), 1.0],
            ["Rerun logging (to .rrd)", 1e3 * lg.mean(), 1e3 * np.median(lg),
             float(lg.mean() / p.mean())],
            ["first frame: pipeline incl. DUFOMap pass 1", 1e3 * pipe[0], "", ""],
        ],
    )  # fmt: skip
    table(
        "Recording size",
        ["total MB", "MB per frame", "bytes per point"],
        [[size, size / n, 1e6 * size / sum(points)]],
    )
    rb = read_recording(out)
    top = sorted(rb.nbytes.items(), key=lambda kv: -kv[1])[:10]
    table(
        "Largest layers (uncompressed MB per frame)",
        ["entity", "MB per frame", "share"],
        [[k, v / 1e6 / n, f"{100 * v / sum(rb.nbytes.values()):.0f} %"] for k, v in top],
    )
    marks = sorted({min(k, n) for k in (1, 10, 25, 50, 100, n)})
    growth = (rss[-1] - rss[min(24, n - 1)]) / max(n - 1 - min(24, n - 1), 1)
    table(
        "Resident memory while logging",
        ["after frame", "RSS MB"],
        [[k, rss[k - 1]] for k in marks] + [["growth per frame after frame 25", growth]],
    )
    print(f"\nrecording: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
