"""Training pairs with their self-supervision: pseudo-labels read from the label cache
(or computed once into the run folder) or, for SemanticFlow_sup, ground truth."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..coarse.config import CoarseConfig
from ..coarse.ground import ground_mask
from ..coarse.labels_file import default_labels_path, open_labels, up_to_date, write_labels
from ..coarse.pipeline import label_scene
from ..data.scene import Scene, distinct_names
from ..errors import InputError
from ..geometry import ground_height, transform_points
from ..losses.neighbourhoods import SmcGraph
from ..losses.slow_targets import (
    OtherFrame,
    discover_slow_movers,
    other_frames,
    slow_cluster_targets,
    walking,
)
from ..losses.terms import LossInputs, cluster_flow_targets, smc_graph_for
from ..model.network import ModelBatch
from .config import TrainConfig
from .pair_cache import entry_path, load_sample
from .teacher import load_teacher, teacher_flow


@dataclass(frozen=True)
class TrainSample:
    """One cropped pair and its supervision (numpy; see :func:`pack`)."""

    pc0: np.ndarray
    pc1: np.ndarray
    ego_motion: np.ndarray
    dyn0: np.ndarray
    dyn1: np.ndarray
    cluster0: np.ndarray
    gt_flow: np.ndarray | None = None
    gt_valid: np.ndarray | None = None
    gt_instance: np.ndarray | None = None
    gt_foreground: np.ndarray | None = None  # (N,) bool: a foreground category
    smc: SmcGraph | None = None  # L_SMC's neighbour graph of pc0, built once per pair
    cluster_target: np.ndarray | None = None  # (N, 3) SeFlow's cluster-flow targets
    cluster_has: np.ndarray | None = None  # (N,) bool: the point has a target
    ground_z: float = 0.0  # frame t+1's ground height (geometry.ground_height)
    teacher_flow: np.ndarray | None = None  # (N, 3) the teacher's flow (.teacher)
    teacher_moving: np.ndarray | None = None  # (N,) bool: beyond F_ego by teacher_moving_m
    walker: np.ndarray | None = None  # (N,) bool: measured at walking speed (.slow_targets)


def prepare_labels(
    scenes: list[Path],
    cfg: CoarseConfig,
    cache_dir: Path,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """A label file per scene: the scene's own sidecar when it is up to date with ``cfg``,
    else one computed into ``cache_dir`` (the user's data folder is never written)."""
    out = []
    for path, name in zip(scenes, distinct_names(scenes), strict=True):
        with Scene(path) as scene:
            beside = default_labels_path(path)
            if up_to_date(beside, scene, cfg):
                out.append(beside)
                continue
            cached = default_labels_path(cache_dir / name)
            if not up_to_date(cached, scene, cfg):
                if progress:
                    progress(f"pseudo-labelling {path.name}")
                write_labels(cached, scene, label_scene(scene, cfg), cfg)
            out.append(cached)
    return out


class TrainingPairs(torch.utils.data.Dataset):
    """Every pair of the scenes with its supervision. With ``cache`` (a folder that
    :func:`~.pair_cache.prepare_pairs` filled) items are read from it; otherwise, and for
    a pair missing there, they are computed from the scene (:meth:`compute`)."""

    def __init__(
        self, scenes: list[Path], labels: list[Path], cfg: TrainConfig, cache: Path | None = None
    ):
        self.cfg = cfg
        self.cache = cache
        self.scenes = [Scene(p) for p in scenes]
        self.names = distinct_names(list(scenes))  # cache entries of two scene_000.h5 apart
        if cfg.supervised:
            labels = []  # supervision and ground come from the scenes themselves
        self.labels = [
            open_labels(p, s, fresh=False) for p, s in zip(labels, self.scenes, strict=False)
        ]
        self.index = [(k, i) for k, s in enumerate(self.scenes) for i in range(s.num_pairs)]
        self._teacher: tuple | None = None
        if not self.index:
            raise InputError(scenes[0], "no frame pairs to train on")

    def __len__(self) -> int:
        return len(self.index)

    def _keep(self, points: np.ndarray, ground: np.ndarray) -> np.ndarray:
        keep = ~ground if self.cfg.data.remove_ground else np.ones(len(points), bool)
        if self.cfg.data.range_m > 0:
            keep &= (np.abs(points[:, :2]) < self.cfg.data.range_m).all(axis=1)
        return keep

    def cached_path(self, k: int, folder: Path) -> Path:
        s, i = self.index[k]
        return entry_path(folder, self.names[s], i)

    def __getitem__(self, k: int) -> TrainSample:
        if self.cache is not None:
            path = self.cached_path(k, self.cache)
            if path.is_file():
                return load_sample(path, TrainSample)
        return self.compute(k)

    def compute(self, k: int) -> TrainSample:
        """Pair ``k`` from its scene and labels (what the cache holds)."""
        s, i = self.index[k]
        scene = self.scenes[s]
        if self.cfg.supervised:  # ground truth needs no pseudo-labels; ground as labelled
            pair = scene.pair(i)
            f0, f1 = pair.frame0, pair.frame1
            g0, g1 = (ground_mask(f, self.cfg.coarse.ground) for f in (f0, f1))
        else:  # the pseudo-labels bring ground and ego motion: read the points alone
            f0, f1 = scene.frame(i, only=()), scene.frame(i + 1, only=())
            lab0 = self.labels[s].frame(i, f0.num_points)
            lab1 = self.labels[s].frame(i + 1, f1.num_points)
            g0, g1 = lab0.ground, lab1.ground
        k0, k1 = self._keep(f0.points, g0), self._keep(f1.points, g1)
        if self.cfg.supervised:
            if f0.flow is None or pair.ego_motion is None:
                raise InputError(self.scenes[s].path, "supervised training needs ground truth")
            ego = pair.ego_motion
            dyn0 = pair.dynamic_mask()[k0]
            return TrainSample(
                f0.points[k0],
                f1.points[k1],
                ego,
                dyn0,
                np.zeros(k1.sum(), bool),
                np.zeros(k0.sum(), np.int32),
                f0.flow[k0],
                f0.valid_flow_mask()[k0],
                None if f0.instance_id is None else f0.instance_id[k0],
                None if f0.category is None else f0.category[k0] > 0,
                ground_z=ground_height(f1.points, g1),
            )
        ego = lab0.ego_motion if lab0.ego_motion is not None else np.eye(4)
        pc0, pc1 = f0.points[k0], f1.points[k1]
        dyn0, dyn1 = lab0.dufo[k0].astype(bool), lab1.dufo[k1].astype(bool)
        cluster0 = lab0.cluster[k0]
        loss = self.cfg.loss
        # What depends only on the fixed points is made here, in a DataLoader worker.
        smc = smc_graph_for(pc0, loss) if loss.smc > 0 else None
        span = loss.cluster_target_frames
        others = self._other_frames(s, i, span) if span > 0 else []
        found = np.zeros((len(pc0), 3))
        if loss.discover_slow_movers and others:  # walkers ψ missed join it (.slow_targets)
            dyn0, cluster0, found = discover_slow_movers(
                pc0, dyn0, cluster0, others, self.cfg.coarse.cluster, ground_height(f0.points, g0)
            )
        target = has = walker = None
        if loss.cluster > 0:
            t = torch.from_numpy
            ego_flow = (transform_points(ego, pc0) - pc0).astype(np.float32)
            x = LossInputs(t(pc0), t(pc1), t(ego_flow), t(dyn0), t(dyn1), t(cluster0))
            tt, th = cluster_flow_targets(x, loss)
            target, has = tt.numpy(), th.numpy()
            if others:
                target, measured = slow_cluster_targets(pc0, ego, cluster0, target, has, others)
                walker = walking(measured) | walking(found)
        teach = moving = None
        if self.cfg.teacher:
            teach, moving = self._teach(s, i, ego)
            teach, moving = teach[k0], moving[k0]
        return TrainSample(
            pc0,
            pc1,
            ego,
            dyn0,
            dyn1,
            cluster0,
            smc=smc,
            cluster_target=target,
            cluster_has=has,
            ground_z=ground_height(f1.points, g1),
            teacher_flow=teach,
            teacher_moving=moving,
            walker=walker,
        )

    def _other_frames(self, s: int, i: int, span: int) -> list[OtherFrame]:
        """Frames i−span … i+span of scene ``s`` (those that exist, i itself left out) as
        :func:`~..losses.slow_targets.slow_cluster_targets` needs them: non-ground points in
        frame i's coordinates by the labels' chained ego motions, with ψ."""
        scene, labels = self.scenes[s], self.labels[s]
        lo, hi = max(0, i - span), min(len(scene) - 1, i + span)
        frames = {j: scene.frame(j, only=()) for j in range(lo, hi + 1)}
        labs = {j: labels.frame(j, frames[j].num_points) for j in frames}
        chain = [np.eye(4)] * hi  # egos[m]: frame m to m+1 (those below lo are unused)
        for m in range(lo, hi):
            ego = labs[m].ego_motion
            if ego is None:
                return []
            chain[m] = ego
        keep = {j: self._keep(frames[j].points, labs[j].ground) for j in frames}
        points = {j: frames[j].points[keep[j]] for j in frames}
        return other_frames(points, chain, i, {j: labs[j].dufo[keep[j]] for j in frames})

    def _teach(self, s: int, i: int, label_ego: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The teacher's flow of pair ``i`` of scene ``s`` over all of frame t's points, and
        which points it moves; F_ego from the poses as infer takes it, else the labels'."""
        if self._teacher is None:  # loaded here, in the worker, not pickled into it
            self._teacher = load_teacher(self.cfg.teacher)
        model, tcfg = self._teacher
        pair = self.scenes[s].pair(i)
        ego = pair.ego_motion if pair.ego_motion is not None else label_ego
        flow = teacher_flow(model, tcfg, pair, ego)
        pc0 = pair.frame0.points
        moving = np.linalg.norm(flow - (transform_points(ego, pc0) - pc0), axis=1)
        return flow, moving >= self.cfg.teacher_moving_m


def pack(samples: list[TrainSample], device: torch.device | str = "cpu"):
    """A :class:`ModelBatch` and, per pair, its :class:`LossInputs` (and ground truth)."""
    t = lambda a, dt=torch.float32: torch.as_tensor(a, dtype=dt, device=device)  # noqa: E731
    batch0 = torch.cat(
        [torch.full((len(s.pc0),), i, dtype=torch.long) for i, s in enumerate(samples)]
    )
    batch1 = torch.cat(
        [torch.full((len(s.pc1),), i, dtype=torch.long) for i, s in enumerate(samples)]
    )
    mb = ModelBatch(
        t(np.concatenate([s.pc0 for s in samples])),
        batch0.to(device),
        t(np.concatenate([s.pc1 for s in samples])),
        batch1.to(device),
        t(np.stack([s.ego_motion for s in samples])),
        t([float(s.ground_z) for s in samples]),
    )
    ego_flow = mb.ego_flow()
    inputs, offset = [], 0
    for s in samples:
        n = len(s.pc0)
        inputs.append(
            LossInputs(
                t(s.pc0),
                t(s.pc1),
                ego_flow[offset : offset + n],
                t(s.dyn0, torch.bool),
                t(s.dyn1, torch.bool),
                t(s.cluster0, torch.long),
                s.smc,
                None if s.cluster_target is None else t(s.cluster_target),
                None if s.cluster_has is None else t(s.cluster_has, torch.bool),
                None if s.walker is None else t(s.walker, torch.bool),
            )
        )
        offset += n
    return mb, inputs
