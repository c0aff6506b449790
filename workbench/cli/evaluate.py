"""Scoring: ``eval PRED.h5 --gt SCENE.h5`` (flow and segmentation metrics), ``export av2``
(a benchmark submission) and ``bench`` (every method on the same frames)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from semanticflow_core.atomic import atomic_path
from semanticflow_core.errors import InputError

from .common import add_drop_invalid, find_scenes


def register(sub) -> None:
    from semanticflow_core.bench.methods import FLOW_METHODS, SEG_METHODS
    from semanticflow_core.eval.flow import REGION_PRESETS

    p = sub.add_parser("eval", help="score predictions against a scene's ground truth")
    p.add_argument("pred", type=Path, help="predictions file (semanticflow infer)")
    p.add_argument(
        "--gt",
        type=Path,
        required=True,
        help="the scene file: with flow ground truth, the metrics; with poses and no flow "
        "labels, the harm report (deviation from the poses' ego flow)",
    )
    p.add_argument(
        "--labels",
        type=Path,
        help="label sidecar whose coarse ψ the harm scores use (default: SCENE.labels.h5 "
        "beside the scene, when it exists)",
    )
    p.add_argument(
        "--region",
        choices=sorted(REGION_PRESETS),
        default="opensceneflow",
        help="evaluation box: opensceneflow (70 m) or paper (100 m)",
    )
    p.add_argument(
        "--min-gt-points",
        type=int,
        default=50,
        help="ignore ground-truth objects with fewer points (default %(default)s)",
    )
    p.add_argument("--json", type=Path, help="also write the metrics as JSON here")
    add_drop_invalid(p)
    p.set_defaults(func=run, outputs=("json",))

    e = sub.add_parser("export", help="write predictions in a benchmark's submission layout")
    esub = e.add_subparsers(dest="format", required=True, metavar="FORMAT")
    av2 = esub.add_parser("av2", help="Argoverse 2 scene-flow submission (zip of feather)")
    av2.add_argument("pred", type=Path, help="predictions file (semanticflow infer)")
    av2.add_argument("--scene", type=Path, required=True, help="the scene predicted")
    av2.add_argument("--out", type=Path, required=True, help="submission archive (.zip)")
    av2.add_argument("--masks", type=Path, help="AV2's official mask archive (.zip)")
    av2.add_argument("--log-id", help="the AV2 log id (default: from the scene file)")
    av2.set_defaults(func=export_av2, outputs=("out",))

    b = sub.add_parser("bench", help="every method on the same frames: Tables 1 and 2")
    b.add_argument("--data", type=Path, required=True, help="a scene file or a folder")
    b.add_argument(
        "--methods",
        default="ego,icpflow,coarse,dbscan",
        help=f"comma list of {', '.join(dict.fromkeys(FLOW_METHODS + SEG_METHODS))}",
    )
    b.add_argument("--checkpoint", type=Path, help="the model for 'semanticflow'")
    b.add_argument(
        "--extra",
        nargs="+",
        default=[],
        metavar="NAME=CKPT",
        help="more checkpoints as rows of Tables 1 and 2 under NAME, e.g. "
        "SemanticFlow_sup=runs/sup/best.pt (raw flow and its instances)",
    )
    b.add_argument("--max-pairs", type=int, help="at most this many pairs per scene")
    b.add_argument(
        "--ablation",
        type=Path,
        nargs="+",
        metavar="CKPT",
        help="checkpoints of the Table 3 rows: adds Table 3, one row per preset, the mean "
        "± std over the checkpoints of that preset (e.g. three training seeds)",
    )
    b.add_argument("--json", type=Path, help="also write the tables as JSON here")
    b.set_defaults(func=bench, outputs=("json",))


def _f(v, d=4) -> str:
    return "n/a" if v is None else f"{v:.{d}f}"


def format_summary(s: dict) -> str:
    fl, sg = s["flow"], s["seg"]
    lines = [
        f"scene flow ({s['frames']} pairs)",
        "",
        "| BS | FS | FD | 3-way | dynamic IoU | strict acc | relaxed acc | outliers |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
        f"| {_f(fl['bs'])} | {_f(fl['fs'])} | {_f(fl['fd'])} | {_f(fl['three_way'])} | "
        f"{_f(fl['dynamic_iou'], 3)} | {_f(fl.get('strict'), 3)} | "
        f"{_f(fl.get('relaxed'), 3)} | {_f(fl.get('outliers'), 3)} |",
        "",
        "bucketed normalised EPE (AV2 2024)",
        "",
        "| class | static EPE | dynamic |",
        "|---|---:|---:|",
    ]
    lines += [
        f"| {k} | {_f(v['static'])} | {_f(v['dynamic'])} |" for k, v in fl["bucketed"].items()
    ]
    lines += [
        "",
        "instance segmentation (moving objects, IoU ≥ 0.5)",
        "",
        "| AP | PQ | F1 | precision | recall | mIoU | RI |",
        "|---:|---:|---:|---:|---:|---:|---:|",
        " | ".join(
            [
                "",
                *(_f(sg[k], 3) for k in ("ap", "pq", "f1", "precision", "recall", "miou", "ri")),
                "",
            ]
        ).strip(),
    ]
    tr = s.get("tracking")
    if tr:
        lines += [
            "",
            "tracks of moving objects over the sequence (LSTQ's terms; docs/eval.md)",
            "",
            "| S_assoc | S_cls | LSTQ | id switches | per 100 object-frames | objects | tracks |",
            "|---:|---:|---:|---:|---:|---:|---:|",
            f"| {_f(tr['s_assoc'], 3)} | {_f(tr['s_cls'], 3)} | {_f(tr['lstq'], 3)} | "
            f"{tr['id_switches']} | {_f(tr['id_switches_per_100'], 2)} | {tr['objects']} | "
            f"{tr['tracks']} |",
        ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from semanticflow_core.data import open_scene
    from semanticflow_core.eval.evaluate import evaluate
    from semanticflow_core.eval.flow import REGION_PRESETS
    from semanticflow_core.eval.harm import HarmConfig
    from semanticflow_core.eval.motion import MotionConfig

    if args.min_gt_points < 0:
        raise InputError("--min-gt-points", f"must be 0 or more, got {args.min_gt_points}")
    from .harm_table import (
        format_harm,
        format_motion,
        harm_inputs,
        motion_inputs,
        resolve_sidecar,
        sidecar_frames,
    )
    from .review_commands import check_predictions_scene

    region = REGION_PRESETS[args.region]
    harm, motion = HarmConfig(region=region), MotionConfig(region=region)
    with open_scene(args.gt, args.drop_invalid) as scene:
        check_predictions_scene(args.pred, scene, range(len(scene)))  # names both scenes
        labels, note = resolve_sidecar(args.gt, args.labels, scene)
        frame = None if labels is None else sidecar_frames(labels)
        rep = evaluate(
            args.pred, scene, region, args.min_gt_points, harm, harm_inputs(labels, frame),
            motion, motion_inputs(labels, frame),
        )  # fmt: skip
    summary = rep.summary()
    if summary["frames"]:
        print(format_summary(summary))
    if "harm" in summary:
        if summary["frames"]:
            print()
        print(format_harm(summary["harm"], harm, note, per_pair=not summary["frames"]))
    if "motion" in summary:
        print()
        print(format_motion(summary["motion"], motion, note.replace("ψ", "clusters and ψ"),
                            per_pair=not summary["frames"]))  # fmt: skip
    if args.json:
        with atomic_path(args.json) as tmp:
            tmp.write_text(
                json.dumps(
                    {
                        "pred": str(args.pred),
                        "gt": str(args.gt),
                        "region": args.region,
                        "psi": note,
                        **summary,
                    },
                    indent=2,
                )
                + "\n"
            )
        print(f"\nmetrics: {args.json}")
    return 0


def export_av2(args: argparse.Namespace) -> int:
    from semanticflow_core.data import open_scene
    from semanticflow_core.eval.av2_export import export_av2 as run_export

    with open_scene(args.scene) as scene:
        n = run_export(args.pred, scene, args.out, args.log_id, args.masks)
    print(
        f"wrote {args.out} ({n} sweeps)"
        + (
            ""
            if args.masks
            else "; without --masks the points are AV2's approximate "
            "mask (50 m box, no ground), not the official one"
        )
    )
    return 0


def bench(args: argparse.Namespace) -> int:
    from semanticflow_core.bench.run import run_bench
    from semanticflow_core.train.checkpoint import load_model

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    extra = []
    for item in args.extra:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise InputError("--extra", f"expected NAME=CHECKPOINT, got {item!r}")
        extra.append((name, load_model(Path(path))))
    model = cfg = None
    if args.checkpoint:
        model, cfg, _ = load_model(args.checkpoint)
    scenes, broken = find_scenes([args.data])  # a broken member: its line, then exit 2
    rows = [r.row() for r in run_bench(scenes, methods, model, cfg, args.max_pairs)]
    for name, (m, c, _) in extra:
        (scores,) = run_bench(scenes, ["semanticflow"], m, c, args.max_pairs)
        rows.append({**scores.row(), "method": name})
    flow = [r for r in rows if "three_way" in r]
    seg = [r for r in rows if "pq" in r]
    if flow:
        print("Table 1: scene flow (3-way EPE in m, 70 m box, ground excluded)\n")
        print("| method | BS | FS | FD | 3-way | dynamic IoU | ms/frame |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        for r in flow:
            print(
                f"| {r['method']} | {_f(r['bs'])} | {_f(r['fs'])} | {_f(r['fd'])} | "
                f"{_f(r['three_way'])} | {_f(r['dynamic_iou'], 3)} | {r['ms_per_frame']:.0f} |"
            )
    bucketed = [r for r in flow if "bucketed" in r]
    if bucketed:
        classes = list(bucketed[0]["bucketed"])
        print("\nTable 1b: bucketed normalised dynamic EPE (AV2 2024) per class: the EPE of "
              "moving points over their speed, averaged over speed buckets; 1 = no motion "
              "predicted, n/a = no moving point of the class\n")  # fmt: skip
        print("| method | " + " | ".join(classes) + " |")
        print("|---|" + "---:|" * len(classes))
        for r in bucketed:
            cells = " | ".join(_f(_finite(r["bucketed"][c]), 3) for c in classes)
            print(f"| {r['method']} | {cells} |")
    if seg:
        print(
            "\nTable 2: instance segmentation of moving objects (IoU ≥ 0.5), and their "
            "tracks over each scene: LSTQ's S_assoc and id switches per 100 object-frames, "
            "linked by the flow and, the baseline, by centroids carried by the ego motion\n"
        )
        print(
            "| method | AP | PQ | F1 | precision | recall | mIoU | RI | S_assoc flow | "
            "IDsw/100 flow | S_assoc centroid | IDsw/100 centroid | ms/frame |"
        )
        print("|---|" + "---:|" * 12)
        for r in seg:
            cells = " | ".join(
                _f(r[k], 3) for k in ("ap", "pq", "f1", "precision", "recall", "miou", "ri")
            )
            tracks = " | ".join(
                _f(_finite(r.get(f"{k}_{how}")), 3 if k == "s_assoc" else 2)
                for how in ("flow", "centroid")
                for k in ("s_assoc", "idsw_100")
            )
            print(f"| {r['method']} | {cells} | {tracks} | {r['ms_per_frame']:.0f} |")
    ablation = []
    for ckpt in args.ablation or []:
        model, cfg, state = load_model(ckpt)
        (scores,) = run_bench(scenes, ["semanticflow"], model, cfg, args.max_pairs)
        ablation.append({**scores.row(), "method": cfg.preset, "step": state["step"]})
    if ablation:
        print("\nTable 3: loss ablation (3-way EPE in m; segmentation at IoU ≥ 0.5)\n")
        print("| row | runs | steps | BS | FS | FD | 3-way | dynamic IoU | PQ | F1 |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for preset, group in _by_preset(ablation).items():
            cells = " | ".join(
                _mean_std(group, k, 3 if k in ("dynamic_iou", "pq", "f1") else 4)
                for k in ("bs", "fs", "fd", "three_way", "dynamic_iou", "pq", "f1")
            )
            steps = ",".join(sorted({str(r["step"]) for r in group}))
            print(f"| {preset} | {len(group)} | {steps} | {cells} |")
    if args.json:
        with atomic_path(args.json) as tmp:
            tmp.write_text(
                json.dumps(
                    {"methods": methods, "rows": rows, "ablation": ablation},
                    indent=2,
                    default=float,
                )
                + "\n"
            )
        print(f"\ntables: {args.json}")
    return 2 if broken else 0


def _finite(v):
    import math

    return None if v is None or (isinstance(v, float) and math.isnan(v)) else v


def _by_preset(rows: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in rows:
        out.setdefault(r["method"], []).append(r)
    return out


def _mean_std(rows: list[dict], key: str, digits: int) -> str:
    """``mean ± std`` over runs (sample std); the value alone for one run."""
    import numpy as np

    v = np.array([r[key] for r in rows], float)
    if len(v) == 1:
        return _f(v[0], digits)
    return f"{_f(v.mean(), digits)} ± {_f(v.std(ddof=1), digits)}"
