"""The coarse stage's speed, per stage, against a baseline commit in the same run.

Each side labels the same scenes in a child process: the baseline from its own source
tree (``git archive BASE semanticflow_core`` into a temporary folder, first on the
child's path), the working tree as it is. The children take turns on each scene, three
times, and the fastest run of each is kept (these machines are noisy). The labels of the
two sides are compared too: a speed change must not change ψ or the clusters.

Scenes: the shared Argoverse 2 pair (99k points a sweep) and a simulated 20-frame scene
of the 32-beam sensor (seed 9001, as in bench_coarse.py).

    python benchmarks/bench_coarse_speed.py [--base e044d9b] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import warnings
from io import BytesIO
from pathlib import Path

import numpy as np

from _common import table

ROOT = Path(__file__).resolve().parents[1]
AV2 = ROOT.parent / "shared/data/av2/sensor/val/7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
STAGES = ("ground", "dufomap", "ratio", "vote", "cluster", "consensus", "icp")
# The code before the speed work of issue 13 (sklearn's DBSCAN, the original ICP).
DEFAULT_BASE = "e044d9b"


def child(scene_path: str, out: str) -> None:
    """Label one scene; write per-frame stage seconds, wall time and the labels."""
    import time

    from semanticflow_core.coarse.config import CoarseConfig
    from semanticflow_core.coarse.pipeline import label_scene
    from semanticflow_core.data import open_scene

    warnings.simplefilter("ignore")
    scene = open_scene(Path(scene_path))
    t = time.perf_counter()
    labs = list(label_scene(scene, CoarseConfig()))
    wall = time.perf_counter() - t
    seconds = [{k: lab.seconds.get(k, 0.0) for k in STAGES} for lab in labs]
    np.savez(
        out,
        psi=np.concatenate([lab.dufo for lab in labs]),
        raw=np.concatenate([lab.cluster_raw for lab in labs]),
        cluster=np.concatenate([lab.cluster for lab in labs]),
        ego=np.stack([lab.ego_motion for lab in labs[:-1]]),
        seconds=json.dumps(seconds),
        wall=wall,
        points=np.mean([scene.num_points(i) for i in range(len(scene))]),
    )


def base_tree(ref: str, into: Path) -> Path:
    blob = subprocess.run(
        ["git", "-C", str(ROOT), "archive", ref, "semanticflow_core"],
        check=True,
        capture_output=True,
    ).stdout
    with tarfile.open(fileobj=BytesIO(blob)) as tar:
        tar.extractall(into, filter="data")
    return into


def run_side(path_first: Path | None, scene: Path, out: Path) -> dict:
    first = str(path_first or ROOT)  # the baseline's tree, or the working tree
    env = dict(os.environ, GLOG_minloglevel="2")
    env["PYTHONPATH"] = os.pathsep.join([first, str(ROOT / "benchmarks")])
    code = f"import bench_coarse_speed as b; b.child({str(scene)!r}, {str(out)!r})"
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=out.parent)
    z = np.load(out)
    return {k: z[k] for k in z.files}


def per_stage(res: dict) -> dict[str, float]:
    sec = json.loads(str(res["seconds"]))
    return {k: float(np.mean([s[k] for s in sec])) for k in STAGES}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default=DEFAULT_BASE, help="the baseline commit")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    from semanticflow_core.data.av2 import convert_av2
    from semanticflow_core.sim import SimConfig, simulate_scene

    rows, agree = [], []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        base = base_tree(args.base, d / "base")
        scenes = {}
        sim = d / "sim_9001.h5"
        simulate_scene(SimConfig(frames=20, seed=9001), sim)
        scenes["sim 32-beam, 20 frames"] = sim
        if AV2.is_dir():
            scenes["AV2 real sweeps (2)"] = d / "av2.h5"
            convert_av2(AV2, scenes["AV2 real sweeps (2)"])
        else:
            print(f"(AV2 rows skipped: {AV2} not found)", file=sys.stderr)
        for name, path in scenes.items():
            best: dict[str, dict] = {}
            for k in range(args.repeat):
                for side, first in ((f"base {args.base}", base), ("new", None)):
                    res = run_side(first, path, d / f"{side.split()[0]}_{k}.npz")
                    if side not in best or res["wall"] < best[side]["wall"]:
                        best[side] = res
            ref = None
            for side, res in best.items():
                st = per_stage(res)
                total = sum(st.values())
                ref = ref or total
                rows.append(
                    [
                        name,
                        side,
                        int(res["points"]),
                        *[v * 1e3 for v in st.values()],
                        total * 1e3,
                        1 / total,
                        ref / total,
                    ]
                )
            a, b = best.values()
            rot = [
                np.degrees(np.arccos(np.clip((np.trace(x[:3, :3].T @ y[:3, :3]) - 1) / 2, -1, 1)))
                for x, y in zip(a["ego"], b["ego"], strict=True)
            ]
            agree.append(
                [
                    name,
                    bool(np.array_equal(a["psi"], b["psi"])),
                    bool(np.array_equal(a["raw"], b["raw"])),
                    bool(np.array_equal(a["cluster"], b["cluster"])),
                    float(np.max(np.linalg.norm(a["ego"][:, :3, 3] - b["ego"][:, :3, 3], axis=1)))
                    * 100,
                    float(np.max(rot)),
                ]
            )
    table(
        "Coarse stage, ms per frame by stage (best of the repeats); speed-up against the base",
        ["data", "code", "points", *STAGES, "total", "frames/s", "speed-up"],
        rows,
    )
    table(
        "Do the labels agree with the base? (ego: largest difference over the pairs)",
        ["data", "ψ equal", "raw clusters equal", "clusters equal", "ego Δt (cm)", "ego Δrot (°)"],
        agree,
    )
    print("\nAim (issue 13): ≥ 5 frames/s on the AV2 sweeps on this 2-core machine.")


if __name__ == "__main__":
    main()
