"""Real data, do no harm: a checkpoint on the Argoverse 2 pair and the KITTI sweeps of
``../shared/data`` (never trained or tuned on).

AV2 (flow labels): the paper's Tables 1 and 2 on the pair — ego motion only, ICP-Flow-style,
the network raw and rigidly refined; its instances and mask argmax, coarse
labels and DBSCAN for segmentation — and the targets BS ≤ 0.02 and FD ≤ ½ of ego-only's
FD. KITTI (poses, no labels): per pair, the
median over the non-ground points the network sees of |F − F_ego| with F_ego from KITTI's
poses, against ICP-Flow-style in the same run; target median ≤ 0.03 m. A few moving
objects cannot move a median, so it measures the flow added to static background.

Usage: python benchmarks/bench_real.py [--checkpoint checkpoints/tiny.pt]
"""

from __future__ import annotations

import argparse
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", type=Path, default=Path("checkpoints/tiny.pt"))
    args = ap.parse_args()
    if not AV2.is_dir() or not KITTI.is_dir():
        raise SystemExit(f"bench_real: the shared data is absent ({SHARED})")

    from semanticflow_core.baselines.icp_flow import icp_flow
    from semanticflow_core.bench.run import run_bench
    from semanticflow_core.coarse.config import GroundConfig
    from semanticflow_core.coarse.ground import ground_mask
    from semanticflow_core.data import open_scene
    from semanticflow_core.data.av2 import convert_av2
    from semanticflow_core.data.kitti import convert_kitti
    from semanticflow_core.model.infer import predict_pair, refined_flow
    from semanticflow_core.model.refine import RefineConfig
    from semanticflow_core.train.checkpoint import load_model

    warnings.simplefilter("ignore")
    model, cfg, state = load_model(args.checkpoint)
    name = f"{args.checkpoint.name} ({cfg.preset}, {state['step']} steps)"
    with tempfile.TemporaryDirectory() as tmp:
        av2, kitti = Path(tmp) / "av2.h5", Path(tmp) / "kitti.h5"
        convert_av2(AV2, av2)
        convert_kitti(KITTI, kitti)

        methods = [
            "ego",
            "icpflow",
            "semanticflow",
            "semanticflow_rigid",
            "semanticflow_argmax",
            "coarse",
            "dbscan",
        ]
        rows = {r.name: r.row() for r in run_bench([av2], methods, model, cfg)}
        flow = [m for m in methods if "three_way" in rows[m]]
        table(
            f"AV2 pair, Table 1: scene flow of {name} (EPE in m)",
            ["method", "BS", "FS", "FD", "3-way", "dynamic IoU", "FD / ego FD"],
            [
                [
                    m,
                    *(rows[m][k] for k in ("bs", "fs", "fd", "three_way", "dynamic_iou")),
                    rows[m]["fd"] / rows["ego"]["fd"],
                ]
                for m in flow
            ],
        )
        seg = [m for m in methods if "pq" in rows[m]]
        table(
            "AV2 pair, Table 2: moving-object segmentation (IoU ≥ 0.5)",
            ["method", "PQ", "F1", "precision", "recall"],
            [[m, *(rows[m][k] for k in ("pq", "f1", "precision", "recall"))] for m in seg],
        )
        sf = rows["semanticflow"]
        print(
            f"\nAV2 targets: BS {sf['bs']:.4f} (≤ 0.02: {'met' if sf['bs'] <= 0.02 else 'MISSED'}),"
            f" FD {sf['fd']:.4f} against ½ ego {rows['ego']['fd'] / 2:.4f}"
            f" ({'met' if sf['fd'] <= rows['ego']['fd'] / 2 else 'MISSED'})"
        )

        out, medians = [], {"semanticflow": [], "semanticflow_rigid": [], "icpflow": []}
        with open_scene(kitti) as scene:
            for i, pair in enumerate(scene.pairs()):
                p = predict_pair(model, pair, cfg.data.range_m, cfg.data.remove_ground)
                f0 = pair.frame0
                ego = pair.ego_flow()
                g0 = ground_mask(f0, GroundConfig())
                g1 = ground_mask(pair.frame1, GroundConfig())
                sel = p.seen & ~g0
                flows = {
                    "semanticflow": p.flow,
                    "semanticflow_rigid": refined_flow(pair, p, RefineConfig()),
                    "icpflow": icp_flow(f0.points, pair.frame1.points, pair.ego_motion, g0, g1),
                }
                row = [i, int(sel.sum())]
                for k, fl in flows.items():
                    d = np.linalg.norm(fl[sel] - ego[sel], axis=1)
                    medians[k].append(float(np.median(d)))
                    row += [float(np.median(d)), float(np.percentile(d, 90))]
                out.append(row)
        table(
            f"KITTI 00 sweeps 0-5: |F − F_ego(poses)| on non-ground points (m), {name}",
            [
                "pair",
                "points",
                "SF median",
                "SF p90",
                "SF+rigid median",
                "SF+rigid p90",
                "ICP-Flow median",
                "ICP-Flow p90",
            ],
            out,
        )
        worst = max(medians["semanticflow"])
        print(
            f"\nKITTI target: worst pair median {worst:.4f} m "
            f"(≤ 0.03: {'met' if worst <= 0.03 else 'MISSED'}); "
            f"ICP-Flow-style worst median {max(medians['icpflow']):.4f} m"
        )


if __name__ == "__main__":
    main()
