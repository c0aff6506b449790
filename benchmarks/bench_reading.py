"""Scene reading: pairs/s through the Dataset over a 150-frame scene, the peak memory of
reading one pair (which should be near one pair's size, not the scene's), and the cost of
the label sidecar's content fingerprint and of the up-to-date check that skips it while
the scene file's size and modification time are unchanged (target: ≤ 1 % of reading).

Baseline in the same run: plain h5py reading the same datasets of the same two groups,
with no validation and no typed containers. The ratio is our reader's overhead. The
fingerprint (a hash of every frame's arrays) is compared with reading every frame, which
`label` does anyway, and with the old metadata-only fingerprint (timestamps and counts).
"""

from __future__ import annotations

import tempfile
import time
import tracemalloc
from pathlib import Path

import h5py
import numpy as np
import torch

from semanticflow_core.data import open_scene
from semanticflow_core.data.dataset import PairDataset, PairDatasetConfig, collate_pairs
from semanticflow_core.sim import SimConfig, simulate_scene

from _common import best_of, table

FRAMES = 150


def raw_pair(path: Path, k0: str, k1: str) -> list[np.ndarray]:
    with h5py.File(path, "r") as f:
        return [f[k][name][()] for k in (k0, k1) for name in f[k]]


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "long.h5"
        t = time.perf_counter()
        simulate_scene(SimConfig(frames=FRAMES, seed=1), path)
        print(
            f"simulated a {FRAMES}-frame scene in {time.perf_counter() - t:.1f} s "
            f"({path.stat().st_size / 1e6:.0f} MB on disk)"
        )

        ds = PairDataset(path)
        n = len(ds)
        t_ds = best_of(lambda: [ds[i] for i in range(n)], repeat=2)
        crop = PairDataset(path, PairDatasetConfig(range_m=50.0, remove_ground=True))
        t_crop = best_of(lambda: [crop[i] for i in range(n)], repeat=2)
        loader = torch.utils.data.DataLoader(
            ds, batch_size=4, num_workers=2, collate_fn=collate_pairs
        )
        t_loader = best_of(lambda: list(loader), repeat=1)
        with h5py.File(path, "r") as f:
            keys = sorted(f.keys(), key=int)
        t_raw = best_of(lambda: [raw_pair(path, keys[i], keys[i + 1]) for i in range(n)], repeat=2)
        table(
            f"Reading {n} pairs",
            ["reader", "pairs/s", "ratio to raw h5py time"],
            [
                ["raw h5py (baseline)", n / t_raw, 1.0],
                ["PairDataset", n / t_ds, t_ds / t_raw],
                ["PairDataset, 50 m crop + no ground", n / t_crop, t_crop / t_raw],
                ["DataLoader, 2 workers", n / t_loader, t_loader / t_raw],
            ],
        )

        fingerprint_table(path)

        s = open_scene(path)
        mid = s.num_pairs // 2
        tracemalloc.start()
        tracemalloc.reset_peak()
        with open_scene(path) as scene:
            pair = scene.pair(mid)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        pair_bytes = sum(
            a.nbytes
            for f in (pair.frame0, pair.frame1)
            for a in vars(f).values()
            if isinstance(a, np.ndarray)
        )
        scene_bytes = (
            sum(s.num_points(i) for i in range(len(s)))
            * pair_bytes
            / (pair.frame0.num_points + pair.frame1.num_points)
        )
        table(
            "Peak memory of opening the scene and reading one pair (tracemalloc)",
            ["what", "MB", "ratio to one pair"],
            [
                ["one pair's arrays", pair_bytes / 1e6, 1.0],
                ["peak while reading it", peak / 1e6, peak / pair_bytes],
                ["the whole scene's arrays", scene_bytes / 1e6, scene_bytes / pair_bytes],
            ],
        )


def fingerprint_table(path: Path) -> None:
    import hashlib

    from semanticflow_core.coarse.labels_file import scene_fingerprint

    def read_all() -> None:
        with open_scene(path) as scene:
            for i in range(len(scene)):
                scene.frame(i)

    def metadata() -> str:  # the fingerprint before content hashes
        with open_scene(path) as scene:
            h = hashlib.sha256()
            for i, ts in enumerate(scene.timestamps):
                h.update(f"{ts}:{scene.file_points(i)};".encode())
            return h.hexdigest()[:16]

    def content() -> str:
        with open_scene(path) as scene:
            return scene_fingerprint(scene)

    def both() -> None:  # what a labelling pass pays: the read, then the kept hashes
        with open_scene(path) as scene:
            for i in range(len(scene)):
                scene.frame(i)
            scene_fingerprint(scene)

    import os

    from semanticflow_core.data.scene import made_from, scene_marks

    old = os.stat(path).st_mtime_ns - 3600 * 10**9  # an hour old: past the racy window
    os.utime(path, ns=(old, old))
    with open_scene(path) as scene:
        marks = scene_marks(scene)

    def fast_check() -> None:  # an up-to-date check of an unchanged scene file
        with open_scene(path) as scene:
            assert made_from(marks, scene) is True

    t_read, t_meta = best_of(read_all, repeat=2), best_of(metadata, repeat=3)
    t_content, t_both = best_of(content, repeat=2), best_of(both, repeat=2)
    t_fast = best_of(fast_check, repeat=5)
    table(
        f"The label sidecar's scene fingerprint ({FRAMES} frames)",
        ["what", "s", "ratio to reading every frame"],
        [
            ["read every frame (baseline)", t_read, 1.0],
            ["metadata fingerprint (before)", t_meta, t_meta / t_read],
            ["content fingerprint, cold (an up-to-date check)", t_content, t_content / t_read],
            ["read every frame, then fingerprint (a labelling pass)", t_both, t_both / t_read],
            ["up-to-date check, file unchanged (size, mtime)", t_fast, t_fast / t_read],
        ],
    )


if __name__ == "__main__":
    main()
