"""Real data, do no harm, and move what moves: a checkpoint on KITTI sweeps (poses, no
flow labels) and the Argoverse 2 pair (flow labels) of ``../shared/data``. The shipped
tiny.pt trained on KITTI frames 0–19; frames 20–29 are held out, and the AV2 pair is the
validation pair for moving objects, never trained on.

KITTI: the harm scores of :mod:`semanticflow_core.eval.harm` per pair and pooled, for the
network raw, gated (``infer --gate foreground`` and ``verified``), rigidly refined
(``infer --refine rigid``), with the walkers measured over the frames around each pair
(``infer --walkers``) and ICP-Flow-style, against F_ego from KITTI's poses, with
the coarse ψ of the whole converted sequence (default CoarseConfig; ψ needs the frames
around a pair, so every frame is labelled whatever ``--frames`` says). Target: on the
held-out frames 20–29 (pairs 20..28), the share of the non-ground points outside ψ with
‖F − F_ego‖ > 0.1 m is ≤ 1 %.

AV2: BS, FS and FD of ego motion only, ICP-Flow-style and the network (raw, and behind
the two do-no-harm gates of ``model/gate.py``, foreground and verified); then BS and FD
with the whole pair shifted vertically by −2, −1, +1 and +2 m (both frames' points, the
poses, the sensor pose and the stored ego motion move with it; the scene's ground mask
and flow labels stay). Targets: the network's BS ≤ 0.01 at every shift, and its FD ≤
ICP-Flow-style's FD in the same run (at every shift).

Motion (both): the ground-truth-free motion score of :mod:`semanticflow_core.eval.motion`,
the share of the points of the objects the coarse stage or the model calls dynamic that
the flow leaves more than 0.2 m short of each object's rigid fit to t+1, per method, with
the worst objects. On AV2 it stands beside the FD it stands in for.

Usage: python benchmarks/bench_real.py [--checkpoint checkpoints/tiny.pt] [--frames 20:29]
    [--kitti SEQ_DIR] [--av2 LOG_DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from _common import table

os.environ.setdefault("GLOG_minloglevel", "2")
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
AV2 = SHARED / "av2" / "sensor" / "val" / "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
KITTI = SHARED / "kitti" / "odometry" / "sequences" / "00"
#: The KITTI pairs held out from every tuning: frames 20–29.
HELD_OUT = range(20, 29)
KITTI_TARGET = 0.01  # share of static-by-ψ points with d > 0.1 m
AV2_BS_TARGET = 0.01
SHIFTS_M = (-2.0, -1.0, 1.0, 2.0)
METHODS = {
    "semanticflow": "SF raw",
    "semanticflow_gated": "SF gated",
    "semanticflow_verified": "SF verified",
    "semanticflow_rigid": "SF + rigid",
    "semanticflow_walkers": "SF + walkers",
    "icpflow": "ICP-Flow",
}


def _pct(x: float) -> str:
    return "n/a" if x != x else f"{100 * x:.2f} %"


def _harm_row(name, h) -> list:
    inst = "n/a" if h.instances is None else len(h.instances)
    shares = [h.share_above(t) for t in h.thresholds_m]
    return [name, h.points, h.median_m, h.high_m, *shares, h.static.points, h.static_share, inst]


def kitti(seq: Path, frames: str | None, model, cfg, name: str) -> None:
    from semanticflow_core.baselines.icp_flow import icp_flow
    from semanticflow_core.coarse.config import CoarseConfig
    from semanticflow_core.coarse.pipeline import label_scene
    from semanticflow_core.data import open_scene
    from semanticflow_core.data.kitti import convert_kitti
    from semanticflow_core.data.scene_range import parse_frames
    from semanticflow_core.eval.harm import HarmConfig, pair_harm, pool_harm
    from semanticflow_core.eval.motion import MotionConfig, pair_motion, pool_motion
    from semanticflow_core.model.gate import GateConfig
    from semanticflow_core.model.infer import gated_flow, predict_pair, refined_flow
    from semanticflow_core.model.refine import RefineConfig
    from semanticflow_core.model.walkers import FrameWindow

    hcfg = HarmConfig()
    gate = GateConfig(mode="foreground")
    verified = GateConfig(mode="verified")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "kitti.h5"
        convert_kitti(seq, path)
        with open_scene(path) as scene:
            pairs = parse_frames(frames, scene.num_pairs, "--frames")
            labels = list(label_scene(scene, CoarseConfig()))
            window = FrameWindow(scene, cfg.inference_crop_m, cfg.data.remove_ground,
                                 cfg.coarse.cluster)  # fmt: skip
            per: dict[str, list] = {m: [] for m in METHODS}
            mot: dict[str, list] = {m: [] for m in METHODS}
            for i in pairs:
                pair = scene.pair(i)
                f0, f1 = pair.frame0, pair.frame1
                g0, g1 = labels[i].ground, labels[i + 1].ground
                psi = labels[i].dufo
                p = predict_pair(model, pair, cfg.inference_crop_m, cfg.data.remove_ground)
                walk = window.walkers(i, f0.points, p.flow, p.instance, p.seen, p.ego_motion)
                flows = {
                    "semanticflow": (p.flow, p.instance),
                    "semanticflow_gated": (gated_flow(pair, p, gate), p.instance),
                    "semanticflow_verified": (gated_flow(pair, p, verified), p.instance),
                    "semanticflow_rigid": (refined_flow(pair, p, RefineConfig()), p.instance),
                    "semanticflow_walkers": (walk.flow, walk.instance),
                    "icpflow": (icp_flow(f0.points, f1.points, pair.ego_motion, g0, g1), None),
                }
                ego = pair.ego_flow()
                lab0, lab1 = labels[i], labels[i + 1]
                for m, (flow, inst) in flows.items():
                    per[m].append(pair_harm(f0.points, flow, ego, g0, psi, inst, hcfg))
                    mot[m].append(pair_motion(f0.points, f1.points, flow, ego, g0, g1,
                                              lab0.cluster, lab1.dufo, inst))  # fmt: skip
    t = hcfg.harm_threshold_m
    header = ["pair", "points", "median d (m)", f"p{hcfg.high_percentile:g} d (m)"]
    header += [f"d > {x:g} m" for x in hcfg.deviation_thresholds_m]
    header += ["static by ψ", f"static d > {t:g} m", "instances on static"]
    pooled = {m: pool_harm(per[m], hcfg, list(pairs)) for m in METHODS}
    for m, label in METHODS.items():
        rows = [_harm_row(i, h) for i, h in zip(pairs, per[m], strict=True)]
        rows.append(_harm_row("pooled", pooled[m]))
        table(
            f"KITTI {seq.name}, pairs {pairs.start}..{pairs.stop - 1}: {label}, "
            f"d = ‖F − F_ego(poses)‖ over non-ground points in the 70 m box, {name}",
            header,
            rows,
        )
    any_h = pooled["semanticflow"]
    band_rows = []
    for kind in ("range", "height"):
        for k, b in enumerate(getattr(any_h, f"{kind}_bands")):
            row = [f"{kind} {b.label}", b.points]
            row += [getattr(pooled[m], f"{kind}_bands")[k].share for m in METHODS]
            band_rows.append(row)
    table(
        f"KITTI {seq.name}, pooled: share of the points ψ calls static with d > {t:g} m, by band",
        ["band", "static points", *METHODS.values()],
        [["all", any_h.static.points, *(pooled[m].static_share for m in METHODS)], *band_rows],
    )
    inst = [
        (m, x) for m in ("semanticflow", "semanticflow_rigid") for x in pooled[m].instances[:10]
    ]
    if inst:
        table(
            f"KITTI, pooled: predicted moving instances mostly on points ψ calls static, the 10 "
            f"largest of {len(pooled['semanticflow'].instances)} (the same instances refined)",
            ["method", "pair", "instance", "points", "static share", "mean d (m)"],
            [
                [METHODS[m], x.pair, x.instance_id, x.points, x.static_share, x.mean_deviation_m]
                for m, x in inst
            ],
        )
    else:
        print("\nKITTI: no predicted moving instance lies mostly on points ψ calls static")
    held = [k for k, i in enumerate(pairs) if i in HELD_OUT]
    motion_table(f"KITTI {seq.name}, pairs {pairs.start}..{pairs.stop - 1}", mot, list(pairs),
                 held, pool_motion, MotionConfig())  # fmt: skip
    if not held:
        print("\nKITTI target: not scored (--frames selects none of the pairs 20..28)")
        return
    share = {m: pool_harm([per[m][k] for k in held], hcfg).static_share for m in METHODS}
    sf = share["semanticflow"]
    print(
        f"\nKITTI target: frames 20–29 ({len(held)} of their 9 pairs), share of non-ground "
        f"points outside ψ with d > {t:g} m: SF raw {_pct(sf)} "
        f"(≤ {_pct(KITTI_TARGET)}: {'met' if sf <= KITTI_TARGET else 'MISSED'}); "
        f"SF gated {_pct(share['semanticflow_gated'])}, "
        f"SF verified {_pct(share['semanticflow_verified'])}, "
        f"SF + rigid {_pct(share['semanticflow_rigid'])}, "
        f"SF + walkers {_pct(share['semanticflow_walkers'])}, ICP-Flow {_pct(share['icpflow'])}"
    )


def motion_table(what: str, mot: dict, pair_ids: list, held: list, pool, mcfg) -> None:
    """The motion score per method, pooled (and on the held-out pairs ``held``, indices
    into ``pair_ids``), and the worst objects of the raw network."""
    pooled = {m: pool(mot[m], mcfg, pair_ids) for m in mot}
    rows = []
    for m, p in pooled.items():
        h = pool([mot[m][k] for k in held], mcfg) if held else None
        rows.append([METHODS.get(m, m), len(p.objects), p.points, p.share_short,
                     p.unverified, "n/a" if h is None else h.share_short])  # fmt: skip
    table(
        f"{what}: motion without flow labels, share of the dynamic objects' points left "
        f"> {mcfg.short_threshold_m:g} m short of their rigid fit to t+1",
        ["method", "objects", "fitted points", "share short", "unverified points",
         "held-out share short"],
        rows,
    )  # fmt: skip
    worst = pooled["semanticflow"].worst(8)
    if worst:
        table(
            f"{what}: the raw network's worst objects",
            ["pair", "source", "id", "points", "fit (m)", "predicted (m)", "gap (m)", "short",
             "x, y (m)"],
            [[o.pair, o.source, o.object_id, o.points, o.fitted_motion_m,
              o.predicted_motion_m, o.gap_m, o.short, f"{o.x_m:.1f}, {o.y_m:.1f}"]
             for o in worst],
        )  # fmt: skip


def shifted_scene(src: Path, out: Path, dz: float) -> Path:
    """A copy of scene ``src`` with the ego origin moved by ``-dz``: every point up by
    ``dz``; poses, sensor pose and stored ego motion changed to match, so the world and the
    flow labels stay where they were. The ground mask is the stored one."""
    from semanticflow_core.data import SceneWriter, open_scene
    from semanticflow_core.geometry import inv_se3

    S = np.eye(4)
    S[2, 3] = dz  # ego' <- ego
    with open_scene(src) as scene, SceneWriter(out, attrs=scene.attrs) as w:
        for i in range(len(scene)):
            f = scene.frame(i)
            em = scene.ego_motion(i)
            w.add(
                dataclasses.replace(
                    f,
                    points=f.points + np.array([0, 0, dz], np.float32),
                    pose=None if f.pose is None else f.pose @ inv_se3(S),
                    sensor_pose=S if f.sensor_pose is None else S @ f.sensor_pose,
                ),
                ego_motion=None if em is None else S @ em @ inv_se3(S),
            )
    return out


def av2(log: Path, model, cfg, name: str) -> None:
    from semanticflow_core.bench.run import run_bench
    from semanticflow_core.data.av2 import convert_av2

    methods = ["ego", "icpflow", "semanticflow", "semanticflow_rigid", "semanticflow_gated",
               "semanticflow_verified"]  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "av2.h5"
        convert_av2(log, base)
        runs = {0.0: {r.name: r.row() for r in run_bench([base], methods, model, cfg)}}
        av2_motion(base, model, cfg)
        for dz in SHIFTS_M:
            scene = shifted_scene(base, Path(tmp) / f"av2_{dz:+g}.h5", dz)
            runs[dz] = {r.name: r.row() for r in run_bench([scene], methods, model, cfg)}
    rows = runs[0.0]
    table(
        f"AV2 pair: scene flow of {name} (EPE in m, 70 m box, ground excluded)",
        ["method", "BS", "FS", "FD", "3-way", "dynamic IoU"],
        [
            [m, *(rows[m][k] for k in ("bs", "fs", "fd", "three_way", "dynamic_iou"))]
            for m in methods
        ],
    )
    shift_cols = [("semanticflow", "bs"), ("semanticflow", "fd"), ("semanticflow_rigid", "fd")]
    shift_cols += [("semanticflow_gated", "bs"), ("semanticflow_gated", "fd")]
    shift_cols += [("semanticflow_verified", "bs"), ("semanticflow_verified", "fd")]
    shift_cols += [("icpflow", "bs"), ("icpflow", "fd"), ("ego", "fd")]
    table(
        "AV2 pair shifted vertically (m): BS and FD (EPE in m)",
        [
            "shift",
            *(
                "SF BS",
                "SF FD",
                "SF + rigid FD",
                "gated BS",
                "gated FD",
                "verified BS",
                "verified FD",
            ),
            *("ICP-Flow BS", "ICP-Flow FD", "ego FD"),
        ],
        [[f"{dz:+g}", *(r[m][k] for m, k in shift_cols)] for dz, r in sorted(runs.items())],
    )
    worst_bs = max(r["semanticflow"]["bs"] for r in runs.values())
    fd_ok = all(r["semanticflow"]["fd"] <= r["icpflow"]["fd"] for r in runs.values())
    worst_gap = max(r["semanticflow"]["fd"] - r["icpflow"]["fd"] for r in runs.values())
    r_gap = max(r["semanticflow_rigid"]["fd"] - r["icpflow"]["fd"] for r in runs.values())
    print(
        f"\nAV2, SF + rigid: worst FD − ICP-Flow FD {r_gap:+.4f} (target ≤ 0: "
        f"{'met' if r_gap <= 0 else 'MISSED'}); raw FD {rows['semanticflow']['fd']:.4f} "
        f"(target ≤ 0.15: {'met' if rows['semanticflow']['fd'] <= 0.15 else 'MISSED'})"
    )
    for m in ("semanticflow_gated", "semanticflow_verified"):
        g_bs = max(r[m]["bs"] for r in runs.values())
        g_gap = max(r[m]["fd"] - r["icpflow"]["fd"] for r in runs.values())
        print(f"\nAV2, {m}: worst BS {g_bs:.4f}, worst FD − ICP-Flow FD {g_gap:+.4f}")
    print(
        f"\nAV2 targets: SF BS ≤ {AV2_BS_TARGET} at every shift: worst {worst_bs:.4f} "
        f"({'met' if worst_bs <= AV2_BS_TARGET else 'MISSED'}); SF FD ≤ ICP-Flow FD at every "
        f"shift: worst SF − ICP-Flow {worst_gap:+.4f} ({'met' if fd_ok else 'MISSED'})"
    )


def av2_motion(path: Path, model, cfg) -> None:
    """The motion score on the AV2 pair beside its FD (the pair's own flow labels), per
    method: does the score without labels rank the flows as FD does?"""
    from semanticflow_core.baselines.icp_flow import icp_flow
    from semanticflow_core.coarse.config import CoarseConfig
    from semanticflow_core.coarse.pipeline import label_scene
    from semanticflow_core.data import open_scene
    from semanticflow_core.eval.flow import eval_mask
    from semanticflow_core.eval.motion import MotionConfig, pair_motion, pool_motion
    from semanticflow_core.model.infer import predict_pair, refined_flow
    from semanticflow_core.model.refine import RefineConfig

    with open_scene(path) as scene:
        labels = list(label_scene(scene, CoarseConfig()))
        pair = scene.pair(0)
        f0, f1 = pair.frame0, pair.frame1
        g0, g1 = f0.ground_mask, f1.ground_mask
        p = predict_pair(model, pair, cfg.inference_crop_m, cfg.data.remove_ground)
        ego = pair.ego_flow()
        flows = {
            "semanticflow": (p.flow, p.instance),
            "semanticflow_rigid": (refined_flow(pair, p, RefineConfig()), p.instance),
            "icpflow": (icp_flow(f0.points, f1.points, pair.ego_motion, g0, g1), None),
            "ego": (ego, None),
            "flow labels": (f0.flow, None),
        }
        dyn = pair.dynamic_mask() & eval_mask(f0.points, g0, f0.valid_flow_mask())
        mot, fd = {}, {}
        for m, (flow, inst) in flows.items():
            mot[m] = [pair_motion(f0.points, f1.points, flow, ego, g0, g1, labels[0].cluster,
                                  labels[1].dufo, inst)]  # fmt: skip
            fd[m] = float(np.linalg.norm(flow[dyn] - f0.flow[dyn], axis=1).mean())
    pooled = {m: pool_motion(v, MotionConfig()) for m, v in mot.items()}
    table(
        "AV2 pair: the motion score without flow labels beside FD with them",
        ["method", "objects", "fitted points", "share short", "unverified points", "FD"],
        [[METHODS.get(m, m), len(p.objects), p.points, p.share_short, p.unverified, fd[m]]
         for m, p in pooled.items()],
    )  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=Path("checkpoints/tiny.pt"))
    ap.add_argument("--kitti", type=Path, default=KITTI, help="a KITTI odometry sequence")
    ap.add_argument("--av2", type=Path, default=AV2, help="an AV2 sensor log")
    ap.add_argument("--frames", help="A:B, the KITTI pairs to score (default: all)")
    args = ap.parse_args()
    for what, path in (("--kitti", args.kitti), ("--av2", args.av2)):
        if not path.is_dir():
            raise SystemExit(f"bench_real: {what} {path}: no such folder (the shared data?)")

    from semanticflow_core.errors import InputError
    from semanticflow_core.train.checkpoint import load_model

    warnings.simplefilter("ignore")
    try:
        model, cfg, state = load_model(args.checkpoint)
        name = f"{args.checkpoint.name} ({cfg.preset}, {state['step']} steps)"
        kitti(args.kitti, args.frames, model, cfg, name)
        av2(args.av2, model, cfg, name)
    except InputError as e:
        raise SystemExit(f"bench_real: {e}") from None


if __name__ == "__main__":
    main()
