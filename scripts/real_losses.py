"""What real sweeps teach: each loss term of two checkpoints on the frames of a real scene
(poses, no flow labels), split by where the harm is.

For every pair of the scene, the training losses against its pseudo-labels (the scene's
label sidecar) are computed for each checkpoint, as the Rerun ``world/ego/loss/<term>``
heatmaps show them (``semanticflow log --layers losses``). Per term, the table gives the
scalar and the mean per-point value on the points ψ calls static that the checkpoint
moves by more than 0.1 m beyond F_ego (the harm) and on the other seen points.

Usage: python scripts/real_losses.py SCENE.h5 A.pt B.pt [--frames A:B]
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", type=Path)
    ap.add_argument("checkpoints", type=Path, nargs="+")
    ap.add_argument("--frames", help="A:B (default: all)")
    args = ap.parse_args()
    from semanticflow_core.coarse.config import CoarseConfig
    from semanticflow_core.coarse.labels_file import default_labels_path, open_labels
    from semanticflow_core.data import open_scene
    from semanticflow_core.data.scene_range import parse_frames
    from semanticflow_core.inspect.scene import inspect_scene, load_setup

    warnings.simplefilter("ignore")
    rows: dict[str, dict[str, list]] = {}
    with open_scene(args.scene) as scene:
        labels = open_labels(default_labels_path(args.scene), scene)
        frames = parse_frames(args.frames, len(scene))
        for ck in args.checkpoints:
            setup = load_setup(ck)
            acc: dict[str, list] = {}
            for st in inspect_scene(scene, frames, CoarseConfig(), setup, labels):
                static = st.labels.dufo == 0
                harm = static & (st.residual > 0.1) & st.prediction.seen
                rest = st.prediction.seen & ~harm
                acc.setdefault("harm points", []).append(int(harm.sum()))
                for name, v in st.losses.items():
                    pp = v.per_point
                    h = np.nanmean(pp[harm]) if np.isfinite(pp[harm]).any() else np.nan
                    r = np.nanmean(pp[rest]) if np.isfinite(pp[rest]).any() else np.nan
                    acc.setdefault(name, []).append((v.value, h, r))
            rows[ck.name] = acc
    names = [k for k in next(iter(rows.values())) if k != "harm points"]
    print(f"\n{args.scene.name}, pairs {frames.start}..{frames.stop - 2}: mean over pairs")
    print("| term | " + " | ".join(f"{c}: value | on harm | elsewhere" for c in rows) + " |")
    print("|---|" + "---:|---:|---:|" * len(rows))
    for n in names:
        cells = []
        for acc in rows.values():
            a = np.array(acc[n], dtype=np.float64)
            cells += [f"{np.nanmean(a[:, k]):.4f}" for k in range(3)]
        print(f"| {n} | " + " | ".join(cells) + " |")
    print(
        "| points ψ-static moved > 0.1 m | "
        + " | ".join(f"{sum(acc['harm points'])} | | " for acc in rows.values())
        + "|"
    )


if __name__ == "__main__":
    main()
