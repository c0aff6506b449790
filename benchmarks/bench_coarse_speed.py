"""The coarse stage's speed, per stage, against a baseline commit in the same run.

Each side labels the same scenes in a child process: the baseline from its own source
tree (``--base-tree DIR``, a checkout of the baseline, e.g. ``git worktree add --detach
/tmp/base 115b480``; or ``git archive BASE semanticflow_core`` into a temporary folder),
first on the child's path; the working tree as it is. The children take turns on each
scene, ``--repeat`` times, and the fastest run of each is kept (these machines are
noisy: the spread of the repeats is printed too). Then:

* the labels of the two sides are compared (ψ, clusters, ego motion), and the new side's
  repeats with each other (bit-identical labels from run to run);
* the quality of both sides on the simulated seeds 13000–13002 (3 × 8 frames), with and
  without poses: ψ IoU, cluster F1, ego error against the exact motion;
* ``semanticflow label DIR`` serially, with ``--jobs 2`` and with ``--ray`` (when Ray is
  installed) on the KITTI frames cut into scenes of 5, whole commands, start-up included;
* with ``--accuracy``: the ego motion of each ``EgoConfig.engine`` against the truth, per
  pair, with and without poses, on every KITTI pair and the simulated seeds.

Scenes: KITTI sequence 00 (its first ``--kitti-frames`` sweeps, 124k points), the shared
Argoverse 2 pair (99k points), each with and without poses, and a simulated 20-frame
scene of the 32-beam sensor (seed 9001).

    python benchmarks/bench_coarse_speed.py [--base 115b480 | --base-tree DIR] [--repeat 2]
        [--kitti-frames 10] [--no-jobs] [--accuracy]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
import warnings
from io import BytesIO
from pathlib import Path

import numpy as np

from _common import table

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared/data"
AV2 = SHARED / "av2/sensor/val/7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
KITTI = SHARED / "kitti/odometry/sequences/00"
STAGES = ("ground", "dufomap", "ratio", "vote", "cluster", "consensus", "icp")
# The code of issue 29's measurements (open3d's ICP, scikit-learn's DBSCAN).
DEFAULT_BASE = "115b480"
QUALITY_SEED = 13000


def child(scene_path: str, out: str, config: str = "{}") -> None:
    """Label one scene; write per-frame stage seconds, wall time and the labels."""
    from semanticflow_core.coarse.config import CoarseConfig
    from semanticflow_core.coarse.pipeline import label_scene
    from semanticflow_core.data import open_scene

    warnings.simplefilter("ignore")
    cfg = CoarseConfig.from_dict(json.loads(config)) if config != "{}" else CoarseConfig()
    scene = open_scene(Path(scene_path))
    t = time.perf_counter()
    labs = list(label_scene(scene, cfg))
    wall = time.perf_counter() - t
    seconds = [{k: lab.seconds.get(k, 0.0) for k in STAGES} for lab in labs]
    np.savez(
        out,
        counts=np.array([len(lab.dufo) for lab in labs]),
        ground=np.concatenate([lab.ground for lab in labs]),
        psi=np.concatenate([lab.dufo for lab in labs]),
        raw=np.concatenate([lab.cluster_raw for lab in labs]),
        cluster=np.concatenate([lab.cluster for lab in labs]),
        ego=np.stack([lab.ego_motion for lab in labs[:-1]]),
        source=np.array([lab.ego_source for lab in labs]),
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


def run_side(first: Path, scene: Path, out: Path, config: str = "{}") -> dict:
    env = dict(os.environ, GLOG_minloglevel="2")
    env["PYTHONPATH"] = os.pathsep.join([str(first), str(ROOT / "benchmarks")])
    code = f"import bench_coarse_speed as b; b.child({str(scene)!r}, {str(out)!r}, {config!r})"
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=out.parent)
    z = np.load(out)
    return {k: z[k] for k in z.files}


def per_stage(res: dict) -> dict[str, float]:
    sec = json.loads(str(res["seconds"]))
    return {k: float(np.mean([s[k] for s in sec])) for k in STAGES}


def _cli(*args: str) -> None:
    subprocess.run(
        [sys.executable, "-m", "workbench.cli", *args], check=True, capture_output=True, cwd=ROOT
    )


def strip_poses(src: Path, dst: Path, frames: range | None = None) -> Path:
    """A copy of the scene ``src`` (``frames`` of it) without its poses."""
    from semanticflow_core.data import SceneWriter, open_scene

    s = open_scene(src)
    with SceneWriter(dst) as w:
        for i in frames or range(len(s)):
            w.add(dataclasses.replace(s.frame(i), pose=None))
    return dst


def cut(src: Path, dst: Path, frames: range) -> Path:
    from semanticflow_core.data import SceneWriter, open_scene

    s = open_scene(src)
    with SceneWriter(dst) as w:
        for i in frames:
            w.add(s.frame(i), s.ego_motion(i) if i + 1 < len(s) else None)
    return dst


def _frame_labels(res: dict):
    """The child's arrays as FrameLabels, one per frame."""
    from semanticflow_core.coarse.pipeline import FrameLabels

    ends = np.cumsum(res["counts"])
    starts = ends - res["counts"]
    n = len(ends)
    return [
        FrameLabels(
            timestamp_ns=0,
            ground=res["ground"][a:b],
            dufo=res["psi"][a:b],
            cluster_raw=res["raw"][a:b],
            cluster=res["cluster"][a:b],
            ego_motion=res["ego"][k] if k + 1 < n else None,
            ego_source=str(res["source"][k]),
        )
        for k, (a, b) in enumerate(zip(starts, ends, strict=True))
    ]


def quality(truth_paths: list[Path], results: list[dict]) -> dict[str, float]:
    """Pooled quality of one side's labels of the simulated scenes."""
    from semanticflow_core.coarse.report import QualityReport
    from semanticflow_core.data import open_scene

    rep = QualityReport()
    for path, res in zip(truth_paths, results, strict=True):
        scene = open_scene(path)
        for pair, lab in zip(scene.pairs(), _frame_labels(res), strict=False):
            rep.add(pair, lab, 50)
    return rep.summary()


def _rot_deg(x: np.ndarray, y: np.ndarray) -> float:
    c = (np.trace(x[:3, :3].T @ y[:3, :3]) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def _label_cmd(folder: Path, *flags: str) -> float:
    argv = [sys.executable, "-m", "workbench.cli", "label", str(folder), *flags]
    t = time.perf_counter()
    res = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    if res.returncode != 0:
        raise SystemExit(f"label {' '.join(flags)} failed:\n{res.stderr[-2000:]}")
    return wall


def _so3(T: np.ndarray) -> np.ndarray:
    """``T`` with its rotation projected onto SO(3). KITTI's poses are orthonormal to 1e-6
    only (det 0.9999987), and the angle of R_est R_gtᵀ amplifies that through the arccos:
    a motion scored against itself comes out 0.09° off."""
    u, _, vt = np.linalg.svd(T[:3, :3])
    out = T.copy()
    out[:3, :3] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return out


def accuracy(scenes: dict[str, tuple[Path, Path]], engines: list[str]) -> None:
    """Per pair ego error of each engine against the truth, with and without poses (both
    rotations projected onto SO(3) first, see :func:`_so3`)."""
    from semanticflow_core.coarse.config import CoarseConfig, EgoConfig
    from semanticflow_core.coarse.pipeline import label_scene
    from semanticflow_core.data import open_scene
    from semanticflow_core.eval.ego import ego_motion_error

    warnings.simplefilter("ignore")
    rows = []
    for engine in engines:
        cfg = CoarseConfig(ego=EgoConfig(engine=engine))
        for name, (with_poses, without) in scenes.items():
            truth = open_scene(with_poses)
            motions = [truth.pair(i).ego_motion for i in range(truth.num_pairs)]
            for mode, path in (("poses", with_poses), ("no poses", without)):
                t = time.perf_counter()
                labs = list(label_scene(open_scene(path), cfg))
                wall = (time.perf_counter() - t) / len(labs)
                pairs = zip(labs, motions, strict=False)  # the last frame has no motion
                err = np.array(
                    [ego_motion_error(_so3(lab.ego_motion), _so3(m)) for lab, m in pairs]
                )
                rows.append(
                    [engine, name, mode, len(err), err[:, 0].mean() * 100, err[:, 0].max() * 100,
                     err[:, 1].mean(), err[:, 1].max(), wall * 1e3]
                )  # fmt: skip
    table(
        "Ego motion per engine against the truth, every pair (whole pipeline)",
        ["engine", "data", "mode", "pairs", "t mean cm", "t max cm", "rot mean °", "rot max °",
         "ms/frame"],
        rows,
    )  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default=DEFAULT_BASE, help="the baseline commit (git archive)")
    ap.add_argument("--base-tree", type=Path, help="a checkout of the baseline instead")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--kitti-frames", type=int, default=10)
    ap.add_argument("--no-jobs", action="store_true", help="leave out the label CLI rows")
    ap.add_argument("--accuracy", action="store_true", help="the engines' ego accuracy too")
    ap.add_argument("--accuracy-only", action="store_true", help="only the engines' accuracy")
    ap.add_argument("--new-config", default="{}", help="JSON CoarseConfig of the new side")
    args = ap.parse_args()
    from semanticflow_core.data.av2 import convert_av2
    from semanticflow_core.sim import SimConfig, simulate_scene

    if args.accuracy_only:
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            full = d / "kitti_full.h5"
            _cli("convert", "kitti", str(KITTI), str(full))
            acc = {"KITTI 00, 30 sweeps": (full, strip_poses(full, d / "kitti_full_np.h5"))}
            qdir = d / "quality"
            _cli("simulate", str(qdir), "--scenes", "3", "--frames", "8", "--seed", "13000")
            for k, p in enumerate(sorted(qdir.glob("scene_*.h5"))):
                acc[f"sim seed {QUALITY_SEED + k}"] = (p, strip_poses(p, d / f"q_np_{k}.h5"))
            accuracy(acc, ["own", "small_gicp"])
        return
    base_name = args.base_tree.name if args.base_tree else args.base
    rows, agree, spread = [], [], []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        base = args.base_tree or base_tree(args.base, d / "base")
        scenes: dict[str, Path] = {}
        if KITTI.is_dir():
            full = d / "kitti_full.h5"
            _cli("convert", "kitti", str(KITTI), str(full))
            n = args.kitti_frames
            scenes[f"KITTI 00, {n} sweeps"] = cut(full, d / "kitti.h5", range(n))
            scenes["same, no poses"] = strip_poses(full, d / "kitti_np.h5", range(n))
        if AV2.is_dir():
            av2 = d / "av2.h5"
            convert_av2(AV2, av2)
            scenes["AV2, 2 sweeps"] = av2
            scenes["same, no poses "] = strip_poses(av2, d / "av2_np.h5")
        sim = d / "sim_9001.h5"
        simulate_scene(SimConfig(frames=20, seed=9001), sim)
        scenes["sim 32-beam, 20 frames"] = sim
        qdir = d / "quality"
        _cli("simulate", str(qdir), "--scenes", "3", "--frames", "8", "--seed", str(QUALITY_SEED))
        qpaths = sorted(qdir.glob("scene_*.h5"))
        qnp = [strip_poses(p, d / f"q_np_{k}.h5") for k, p in enumerate(qpaths)]
        sides = ((f"base {base_name}", base, "{}"), ("new", ROOT, args.new_config))
        for name, path in scenes.items():
            best: dict[str, dict] = {}
            walls: dict[str, list[float]] = {}
            runs: list[dict] = []
            for k in range(args.repeat):
                for side, first, config in sides:
                    res = run_side(first, path, d / f"{side.split()[0]}_{k}.npz", config)
                    walls.setdefault(side, []).append(float(res["wall"]))
                    if side == "new":
                        runs.append(res)
                    if side not in best or res["wall"] < best[side]["wall"]:
                        best[side] = res
            ref = None
            for side, res in best.items():
                st = per_stage(res)
                total = sum(st.values())
                ref = ref or total
                rows.append(
                    [name, side, int(res["points"]), *[v * 1e3 for v in st.values()],
                     total * 1e3, 1 / total, ref / total]
                )  # fmt: skip
                w = walls[side]
                spread.append([name, side, *[f"{x:.2f}" for x in w], max(w) / min(w)])
            a, b = best.values()
            keys = ("psi", "cluster", "ego")
            same = all(np.array_equal(runs[0][k], r[k]) for r in runs[1:] for k in keys)
            inter = (a["psi"].astype(bool) & b["psi"].astype(bool)).sum()
            union = (a["psi"].astype(bool) | b["psi"].astype(bool)).sum()
            agree.append(
                [
                    name,
                    inter / max(union, 1),
                    bool(np.array_equal(a["cluster"], b["cluster"])),
                    float(np.max(np.linalg.norm(a["ego"][:, :3, 3] - b["ego"][:, :3, 3], axis=1)))
                    * 100,
                    max(
                        _rot_deg(_so3(x), _so3(y)) for x, y in zip(a["ego"], b["ego"], strict=True)
                    ),
                    same,
                ]
            )
        qrows = []
        for mode, paths in (("poses", qpaths), ("no poses", qnp)):
            for side, first, config in sides:
                res = [
                    run_side(first, p, d / f"q_{side.split()[0]}_{k}.npz", config)
                    for k, p in enumerate(paths)
                ]
                s = quality(qpaths, res)
                qrows.append(
                    [mode, side, s["psi_iou"], s["psi_precision"], s["psi_recall"],
                     s["cluster_f1"], s["cluster_pq"], s["ego_trans_err_max_m"] * 100,
                     s["ego_rot_err_max_deg"],
                     sum(float(r["wall"]) for r in res) / sum(len(r["counts"]) for r in res)
                     * 1e3]
                )  # fmt: skip
        if not args.no_jobs and KITTI.is_dir():
            rows += label_rows(full, d, args.kitti_frames)
        if args.accuracy:
            acc = {}
            if KITTI.is_dir():
                acc["KITTI 00, 30 sweeps"] = (full, strip_poses(full, d / "kitti_full_np.h5"))
            for k, p in enumerate(qpaths):
                acc[f"sim seed {QUALITY_SEED + k}"] = (p, qnp[k])
            accuracy(acc, ["own", "small_gicp"])
    dash = ["–"] * len(STAGES)
    rows = [r if len(r) == 3 + len(STAGES) + 3 else r[:3] + dash + r[3:] for r in rows]
    table(
        "Coarse stage, ms per sweep by stage (best of the repeats); speed-up against the base",
        ["data", "code", "points", *STAGES, "total", "sweeps/s", "speed-up"],
        rows,
    )
    table(
        "Wall time of each repeat (s), and the slowest over the fastest: the machine's noise",
        ["data", "code", *[f"run {k + 1}" for k in range(args.repeat)], "max/min"],
        spread,
    )
    table(
        "Do the labels agree with the base? (ego: largest difference over the pairs)",
        ["data", "ψ IoU new/base", "clusters equal", "ego Δt (cm)", "ego Δrot (°)",
         "new: repeats bit-identical"],
        agree,
    )  # fmt: skip
    table(
        f"Quality on the simulated seeds {QUALITY_SEED}–{QUALITY_SEED + 2} (3 × 8 frames), "
        "pooled; ego: worst pair",
        ["mode", "code", "ψ IoU", "ψ precision", "ψ recall", "cluster F1", "PQ",
         "ego t max (cm)", "ego rot max (°)", "ms/frame"],
        qrows,
    )  # fmt: skip
    print("\nAim (issue 29): ≥ 5 sweeps/s on KITTI and AV2 with poses, ≥ 3 without.")


def label_rows(full: Path, d: Path, frames: int) -> list[list]:
    """``semanticflow label DIR`` on the KITTI frames cut into scenes of 5: serially, with
    ``--jobs 2``, with ``--ray``; whole commands (new code only: the base has no such CLI)."""
    try:
        import ray  # noqa: F401

        modes = [("serial", ()), ("--jobs 2", ("--jobs", "2")), ("--ray (local)", ("--ray",))]
    except ImportError:
        modes = [("serial", ()), ("--jobs 2", ("--jobs", "2"))]
        print("ray is not installed: the --ray row is left out", file=sys.stderr)
    n = max(frames // 5, 1) * 5
    src = d / "set"
    src.mkdir()
    for k in range(0, n, 5):
        cut(full, src / f"kitti_{k:03d}.h5", range(k, k + 5))
    rows, ref = [], None
    for name, flags in modes:
        folder = d / f"set_{name.split()[0].strip('-')}"
        folder.mkdir()
        for p in sorted(src.glob("*.h5")):
            os.link(p, folder / p.name)
        wall = _label_cmd(folder, *flags) / n
        ref = ref or wall
        rows.append([f"`label` {n // 5} KITTI scenes × 5", f"new, {name}", 124000,
                     wall * 1e3, 1 / wall, ref / wall])  # fmt: skip
    return rows


if __name__ == "__main__":
    main()
