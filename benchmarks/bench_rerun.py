"""Rerun logging: its cost beside the pipeline's per frame, the recording's size per frame
and per point (and which layers make it), for the default layers and for every layer
(``--layers all``, what a recording held before the default was made lean), and memory
while logging a 150-frame scene.

    python benchmarks/bench_rerun.py [--frames 150] [--no-model]

Baselines in the same run: the pipeline (coarse stage, model, losses, metrics) that
produces each frame, logging being reported as a ratio of it; and every layer, which the
default recording's size is a ratio of (both recordings are made from the same states).
Memory is the process's resident set after each frame: streaming means it stops growing
after the first frames.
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
from workbench.rerun_log.config import LogConfig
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
    outs = {"default": work / "scene.rrd", "all": work / "scene_all.rrd"}
    recs, loggers = {}, {}
    for name, out in outs.items():
        recs[name] = rr.RecordingStream("semanticflow-bench")
        recs[name].save(str(out), default_blueprint=default_blueprint())
        log_static(recs[name], {"coarse": CoarseConfig().to_dict()})
        loggers[name] = FrameLogger(recs[name], LogConfig(layers=name))
    pipe, log, log_all, rss, points = [], [], [], [], []
    with open_scene(scene_path) as scene:
        states = inspect_scene(scene, range(len(scene)), CoarseConfig(), model)
        t0 = time.perf_counter()
        for state in states:
            t1 = time.perf_counter()
            if not args.no_log:
                loggers["default"].log(state)
            t2 = time.perf_counter()
            if not args.no_log:
                loggers["all"].log(state)
            log_all.append(time.perf_counter() - t2)
            pipe.append(t1 - t0)
            log.append(t2 - t1)
            points.append(state.pair.frame0.num_points)
            del state  # the logger keeps nothing of it: this is what streaming means
            rss.append(rss_mb())
            t0 = time.perf_counter()
    for rec in recs.values():
        rec.flush()
        rec.disconnect()
    n = len(log)
    # The first frame carries pass 1 of the coarse stage (DUFOMap over the whole scene).
    p, lg, la = np.array(pipe[1:]), np.array(log[1:]), np.array(log_all[1:])
    table(
        f"Per frame ({n} frames, {np.mean(points):.0f} points each, "
        f"{'no model' if args.no_model else 'tiny model'}; CPU)",
        ["", "mean ms", "median ms", "ratio to pipeline"],
        [
            ["pipeline (coarse, model, losses, metrics)", 1e3 * p.mean(), 1e3 * np.median(p), 1.0],
            ["Rerun logging (to .rrd), default layers", 1e3 * lg.mean(), 1e3 * np.median(lg),
             float(lg.mean() / p.mean())],
            ["Rerun logging, every layer", 1e3 * la.mean(), 1e3 * np.median(la),
             float(la.mean() / p.mean())],
            ["first frame: pipeline incl. DUFOMap pass 1", 1e3 * pipe[0], "", ""],
        ],
    )  # fmt: skip
    total = sum(points)
    sizes = {k: v.stat().st_size for k, v in outs.items()}
    table(
        "Recording size (file)",
        ["layers", "total MB", "MB per frame", "bytes per point", "ratio to every layer"],
        [[k, v / 1e6, v / 1e6 / n, v / total, v / sizes["all"]] for k, v in sizes.items()],
    )
    reads = {k: read_recording(v) for k, v in outs.items()}
    nb = {k: r.nbytes for k, r in reads.items()}
    top = sorted(nb["all"], key=lambda e: -nb["all"][e])[:24]
    table(
        "Layers (uncompressed bytes per point)",
        ["entity", "default", "every layer"],
        [[e, nb["default"].get(e, 0) / total, nb["all"][e] / total] for e in top],
    )
    marks = sorted({min(k, n) for k in (1, 10, 25, 50, 100, n)})
    growth = (rss[-1] - rss[min(24, n - 1)]) / max(n - 1 - min(24, n - 1), 1)
    table(
        "Resident memory while logging",
        ["after frame", "RSS MB"],
        [[k, rss[k - 1]] for k in marks] + [["growth per frame after frame 25", growth]],
    )
    print(f"\nrecordings: {outs['default']} {outs['all']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
