"""Quality of the coarse pseudo-labels against a scene's ground truth.

Per pair with ground truth:

* **ψ**: IoU, precision and recall of ``dufo`` against the ground-truth dynamic mask
  (‖flow − ego flow‖ ≥ 0.5 m/s, valid non-ground points).
* **clusters**: against the *dynamic objects* of the ground truth (instances at least
  half of whose valid points are dynamic; non-ground points only): precision, recall
  and F1 at IoU ≥ 0.5 and PQ, pooled over the scene; and the Rand index over the points
  that are in a cluster or in a dynamic object (averaged over frames). Objects under
  ``min_gt_points`` points are ignored.
* **ego motion**: translation (m) and rotation (°) error of the estimate against the
  poses' ego motion.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..data.frame import FramePair
from ..data.scene import Scene
from ..eval.ego import ego_motion_error
from ..eval.objects import dynamic_objects
from ..eval.segmentation import (
    EMPTY,
    BinaryCounts,
    InstanceMatch,
    binary_counts,
    match_instances,
    rand_index,
)
from .labels_file import LabelsFile
from .pipeline import FrameLabels


@dataclass
class QualityReport:
    frames: int = 0
    psi: BinaryCounts = field(default_factory=BinaryCounts)
    clusters: InstanceMatch = EMPTY
    clusters_raw: InstanceMatch = EMPTY
    rand_index: list[float] = field(default_factory=list)
    trans_err_m: list[float] = field(default_factory=list)
    rot_err_deg: list[float] = field(default_factory=list)
    ego_sources: dict[str, int] = field(default_factory=dict)

    def add(self, pair: FramePair, lab: FrameLabels, min_gt_points: int) -> None:
        f = pair.frame0
        ground = lab.ground.astype(bool)
        valid = f.valid_flow_mask() & ~ground
        gt_dyn = pair.dynamic_mask() & valid
        self.psi = self.psi + binary_counts(lab.dufo.astype(bool)[valid], gt_dyn[valid])
        objects = dynamic_objects(pair)
        ng = ~ground
        self.clusters = self.clusters + match_instances(
            lab.cluster[ng], objects[ng], min_gt_points=min_gt_points
        )
        self.clusters_raw = self.clusters_raw + match_instances(
            lab.cluster_raw[ng], objects[ng], min_gt_points=min_gt_points
        )
        union = ng & ((lab.cluster > 0) | (objects > 0))
        if union.sum() >= 2:
            self.rand_index.append(rand_index(lab.cluster[union], objects[union]))
        if lab.ego_motion is not None and pair.ego_motion is not None:
            t, r = ego_motion_error(lab.ego_motion, pair.ego_motion)
            self.trans_err_m.append(t)
            self.rot_err_deg.append(r)
        self.ego_sources[lab.ego_source] = self.ego_sources.get(lab.ego_source, 0) + 1
        self.frames += 1

    def summary(self) -> dict[str, float]:
        mean = lambda v: float(np.mean(v)) if v else float("nan")  # noqa: E731
        return {
            "frames": self.frames,
            "psi_iou": self.psi.iou,
            "psi_precision": self.psi.precision,
            "psi_recall": self.psi.recall,
            "cluster_precision": self.clusters.precision,
            "cluster_recall": self.clusters.recall,
            "cluster_f1": self.clusters.f1,
            "cluster_pq": self.clusters.pq,
            "cluster_f1_before_consensus": self.clusters_raw.f1,
            "rand_index": mean(self.rand_index),
            "ego_trans_err_m": mean(self.trans_err_m),
            "ego_trans_err_max_m": max(self.trans_err_m, default=float("nan")),
            "ego_rot_err_deg": mean(self.rot_err_deg),
            "ego_rot_err_max_deg": max(self.rot_err_deg, default=float("nan")),
        }

    def to_json(self) -> dict:
        out: dict[str, object] = {
            k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in self.summary().items()
        }
        out["psi_counts"] = asdict(self.psi)
        out["ego_sources"] = self.ego_sources
        return out


def quality_report(
    scene: Scene, labels: LabelsFile, min_gt_points: int = 50
) -> QualityReport | None:
    """Score the labels of every pair that has ground truth; None when none has."""
    rep = QualityReport()
    for i, pair in enumerate(scene.pairs() if scene.num_pairs else ()):
        f = pair.frame0
        if f.flow is None or pair.ego_motion is None:
            continue
        rep.add(pair, labels.frame(i, expected_points=f.num_points), min_gt_points)
    return rep if rep.frames else None
