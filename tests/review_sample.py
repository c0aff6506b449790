"""The first 4 frames of sample_logs/scene_000.h5 as a scene file, with its real coarse
labels beside it (default sidecar path), built once per test session for the review tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.labels_file import default_labels_path, write_labels
from semanticflow_core.coarse.pipeline import label_scene
from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.data.scene_range import SceneRange

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_logs" / "scene_000.h5"
FRAMES = 4


def sample4(tmp_path_factory) -> tuple[Path, Path]:
    """``(scene, labels)``: written on first use, then reused by every module that asks."""
    d = tmp_path_factory.getbasetemp() / "review_sample4"
    scene_path, labels_path = d / "scene4.h5", default_labels_path(d / "scene4.h5")
    if labels_path.is_file():
        return scene_path, labels_path
    d.mkdir(exist_ok=True)
    with open_scene(SAMPLE) as src:
        with SceneWriter(scene_path) as w:
            for i in range(FRAMES):
                w.add(src.frame(i), ego_motion=src.ego_motion(i))
        view = SceneRange(src, 0, FRAMES)
        labels = list(label_scene(view, CoarseConfig()))
    with open_scene(scene_path) as scene:
        write_labels(labels_path, scene, labels, CoarseConfig())
    assert all(np.asarray(lab.dufo).any() for lab in labels)
    return scene_path, labels_path
