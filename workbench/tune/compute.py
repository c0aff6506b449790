"""What the tuning app computes, as pure functions (no Streamlit here).

:func:`evaluate` runs the coarse stage over a frame range (plus context frames, see
:func:`semanticflow_core.coarse.window.label_frames`) and scores it with
:class:`~semanticflow_core.coarse.report.QualityReport`, exactly as ``semanticflow label
--report`` scores a sidecar. The page wraps these in ``st.cache_data``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.pipeline import FrameLabels
from semanticflow_core.coarse.report import QualityReport
from semanticflow_core.coarse.sanity import frame_sanity, scene_warnings
from semanticflow_core.coarse.window import label_frames
from semanticflow_core.data import open_scene
from semanticflow_core.data import scene_files as core_scene_files
from semanticflow_core.data.frame import FramePair
from semanticflow_core.errors import InputError
from semanticflow_core.inspect import frame_state
from semanticflow_core.inspect.state import CONFUSION_NAMES, TN, UNSCORED

#: Quality metrics the page shows, in order: summary key -> (label, digits, lower is better).
METRICS: dict[str, tuple[str, int, bool]] = {
    "psi_iou": ("ψ IoU", 3, False),
    "psi_precision": ("ψ precision", 3, False),
    "psi_recall": ("ψ recall", 3, False),
    "cluster_f1": ("cluster F1", 3, False),
    "cluster_pq": ("cluster PQ", 3, False),
    "rand_index": ("Rand index", 4, False),
    "ego_trans_err_m": ("ego translation err (m)", 4, True),
    "ego_rot_err_deg": ("ego rotation err (°)", 4, True),
}

#: Minimum points of a ground-truth object to be scored (as ``semanticflow label --report``).
MIN_GT_POINTS = 50


def scene_files(data_dir: str | Path) -> list[Path]:
    """The scene files of ``data_dir``, sorted: its ``*.h5`` without the label sidecars,
    predictions and unreadable files (``semanticflow tune`` names those as it starts)."""
    d = Path(data_dir)
    if not d.exists():
        raise InputError(d, "no such folder")
    if not d.is_dir():
        raise InputError(d, "not a folder (give the folder holding the scene files)")
    return core_scene_files(d, skip_broken=True)


def unreadable_files(data_dir: str | Path) -> list[str]:
    """One error line per ``*.h5`` of ``data_dir`` that cannot be read (none for a missing
    folder: :func:`scene_files` says that)."""
    from semanticflow_core.data.scene import discover

    d = Path(data_dir)
    return [str(e) for e in discover([d]).broken] if d.is_dir() else []


@dataclass(frozen=True)
class FrameRow:
    """Label statistics of one frame, and its own pair's quality when it has ground truth."""

    frame: int
    points: int
    ground_share: float
    dynamic_share: float  # of the non-ground points
    clusters_raw: int
    clusters: int
    ego_source: str
    icp_fitness: float
    quality: dict[str, float] | None  # QualityReport of this pair alone; None unscored


@dataclass(frozen=True)
class TuneResult:
    """The coarse labels of frames ``start .. stop-1`` and their quality.

    ``summary`` is :meth:`QualityReport.summary` over the pairs with ground truth (flow
    and ground-truth ego motion), None when there is none; ``notes`` say what could not
    be scored and why.
    """

    scene: str
    start: int
    stop: int
    context: int
    config: dict  # CoarseConfig.to_dict() of the labels
    summary: dict[str, float] | None
    rows: tuple[FrameRow, ...]
    labels: dict[int, FrameLabels]
    notes: tuple[str, ...]
    seconds: float
    warnings: tuple[str, ...] = ()  # the labels' sanity warnings over these frames

    @property
    def key(self) -> tuple:
        """Identifies the inputs (scene, range, context, config) of this result."""
        cfg = json.dumps(self.config, sort_keys=True)
        return (self.scene, self.start, self.stop, self.context, cfg)

    @property
    def scored(self) -> int:
        return int(self.summary["frames"]) if self.summary else 0


def has_ground_truth(pair: FramePair) -> bool:
    """Whether QualityReport can score this pair (it needs flow and the true ego motion)."""
    return pair.frame0.flow is not None and pair.ego_motion is not None


def evaluate(
    scene_path: str | Path,
    start: int,
    stop: int,
    cfg: CoarseConfig,
    context: int = 1,
    min_gt_points: int = MIN_GT_POINTS,
) -> TuneResult:
    """Label frames ``start .. stop-1`` with ``cfg`` and score them (module doc)."""
    t0 = time.perf_counter()
    with open_scene(scene_path) as scene:
        n = len(scene)
        if not 0 <= start < stop <= n:
            raise InputError(scene_path, f"frame range {start}:{stop} is not within 0:{n}")
        has_poses = all(scene.has_key(i, "pose") for i in range(n))
        rep = QualityReport()
        rows, labels = [], {}
        no_flow = no_ego = 0
        checked = []
        for i, lab in label_frames(scene, start, stop, cfg, context):
            labels[i] = lab
            checked.append(frame_sanity(i, scene.frame(i, only=()).points, lab))
            quality = None
            if i + 1 < n:
                pair = scene.pair(i)
                if has_ground_truth(pair):
                    rep.add(pair, lab, min_gt_points)
                    one = QualityReport()
                    one.add(pair, lab, min_gt_points)
                    quality = one.summary()
                elif pair.frame0.flow is None:
                    no_flow += 1
                else:
                    no_ego += 1
            rows.append(_row(i, lab, quality))
        stamps = [scene.timestamps[i] for i in range(start, stop)]
    notes = []
    if no_flow:
        notes.append(
            f"{no_flow} pair(s) have no ground-truth flow: quality needs ground truth, "
            "so only label statistics are shown for them"
        )
    if no_ego:
        notes.append(
            f"{no_ego} pair(s) have flow but no poses or ego_motion: the ego-motion error is "
            "unavailable and ψ cannot be scored without the true ego motion"
        )
    if not has_poses:
        notes.append(
            "the scene has no poses: DUFOMap's world poses are chained from ICP ego motion"
        )
    if stop == n:
        notes.append(f"frame {n - 1} is the scene's last: it has no pair to score")
    summary = rep.summary() if rep.frames else None
    if summary is not None and math.isnan(summary["ego_trans_err_m"]):
        notes.append("ego-motion error unavailable: no scored frame has an estimate and a truth")
    return TuneResult(
        scene=str(scene_path),
        start=start,
        stop=stop,
        context=context,
        config=cfg.to_dict(),
        summary=summary,
        rows=tuple(rows),
        labels=labels,
        notes=tuple(notes),
        seconds=time.perf_counter() - t0,
        warnings=tuple(scene_warnings(stamps, checked)),
    )


def _row(i: int, lab: FrameLabels, quality: dict | None) -> FrameRow:
    ground = lab.ground.astype(bool)
    ng = max(int((~ground).sum()), 1)
    return FrameRow(
        frame=i,
        points=len(ground),
        ground_share=float(ground.mean()) if len(ground) else 0.0,
        dynamic_share=float(lab.dufo.astype(bool)[~ground].sum()) / ng,
        clusters_raw=len(np.setdiff1d(np.unique(lab.cluster_raw), [0])),
        clusters=len(np.setdiff1d(np.unique(lab.cluster), [0])),
        ego_source=lab.ego_source or "(last frame)",
        icp_fitness=float(lab.icp_fitness),
        quality=quality,
    )


def with_value(cfg: CoarseConfig, section: str, name: str, value) -> CoarseConfig:
    """``cfg`` with one threshold changed (raises InputError when the result is invalid)."""
    sub = dataclasses.replace(getattr(cfg, section), **{name: value})
    return dataclasses.replace(cfg, **{section: sub})


@dataclass(frozen=True)
class TopDown:
    """A subsampled frame for display: (M, 2) xy and (M,) class per point."""

    xy: np.ndarray
    classes: np.ndarray
    names: dict[int, str]
    counts: dict[int, int]  # class -> points in the whole frame
    total: int  # points in the frame


# Without ground truth: colour by the labels themselves.
PSI_STATIC, PSI_DYNAMIC, PSI_GROUND = 10, 11, 12
PSI_NAMES = {PSI_STATIC: "ψ static", PSI_DYNAMIC: "ψ dynamic", PSI_GROUND: "ground"}


def top_down(
    scene_path: str | Path, index: int, labels: FrameLabels, max_points: int = 25000
) -> TopDown:
    """Frame ``index`` coloured by ψ confusion (TN/FP/FN/TP, ground and invalid points
    unscored), or by ψ itself without ground truth. Errors and dynamic points are kept
    first when subsampling, so the few that matter survive the cut."""
    with open_scene(scene_path) as scene:
        f = scene.frame(index)
        pair = scene.pair(index) if index + 1 < len(scene) else None
    confusion = None
    if pair is not None and has_ground_truth(pair):
        confusion = frame_state(index, pair, labels, None).confusion
    if confusion is not None:
        classes, names = confusion, dict(CONFUSION_NAMES)
    else:
        classes = np.where(labels.dufo.astype(bool), PSI_DYNAMIC, PSI_STATIC).astype(np.uint8)
        classes[labels.ground.astype(bool)] = PSI_GROUND
        names = dict(PSI_NAMES)
    keep = _subsample(classes, max_points)
    counts = {k: int((classes == k).sum()) for k in names}
    return TopDown(f.points[keep, :2], classes[keep], names, counts, f.num_points)


def _subsample(classes: np.ndarray, max_points: int) -> np.ndarray:
    common = np.isin(classes, [TN, UNSCORED, PSI_STATIC, PSI_GROUND])
    rare = np.flatnonzero(~common)
    rest = np.flatnonzero(common)
    rng = np.random.default_rng(0)  # the same points on every rerun
    room = max(max_points - len(rare), 0)
    if len(rest) > room:
        rest = rng.choice(rest, room, replace=False)
    if len(rare) > max_points:
        rare = rng.choice(rare, max_points, replace=False)
    return np.sort(np.concatenate([rest, rare]))
