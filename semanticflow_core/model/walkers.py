"""Walkers at inference: the slow movers the network leaves still, measured over the
sequence (beyond the paper; the training targets' discovery, :mod:`..losses.slow_targets`,
run on the model's output).

A walking pedestrian moves 0.13 m a sweep. The coarse stage misses most of them, so the
network learns from its pseudo-labels that people stand still: on the validation seeds
it gives them neither motion nor an instance (normalised PEDESTRIAN EPE 1.01, where 1 is
no motion; 17 % of their points on an instance). Over ±4 frames the same walker has moved
0.5 m, which rigid fits measure well beyond their noise. So, for each pair of a
sequence (``infer --walkers``):

1. the non-ground points the network saw in frames t − ``span`` … t + ``span`` are brought
   into t's coordinates by the chained ego motions (:func:`..losses.slow_targets.
   other_frames`, as the training targets do);
2. the points of t the network saw that lie on none of its instances are clustered (the
   coarse stage's clustering, from the checkpoint's config), and each person-sized
   cluster standing on the ground is fitted to every other frame
   (:func:`..losses.slow_targets.discover_slow_movers`, with ``find``); an elongated one
   moving along its long side is a wall or a kerb that ICP slid along itself, and is
   left out;
3. one that moves at walking speed or faster along one line becomes a moving instance,
   and its flow the translation by its velocity v: p + v, carried into t+1 by the ego
   motion. With ``level``, v is kept across the ground only: an upright body's fits slide
   along its height (on the 84 validation pairs of family 12100 the normalised
   PEDESTRIAN EPE is 0.42 with the fits' vertical motion kept, 0.32 without).

Nothing the model made an instance changes, and the points it did not see (ground,
beyond the crop) are never candidates.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import cast

import numpy as np

from ..coarse.config import ClusterConfig, GroundConfig
from ..coarse.ground import ground_mask
from ..config import Config, param
from ..data.scene import Scene
from ..geometry import ground_height, inv_se3, transform_points
from ..losses.slow_targets import (
    DiscoverConfig,
    OtherFrame,
    SlowTargetConfig,
    discover_slow_movers,
    other_frames,
)


@dataclass(frozen=True)
class WalkerConfig(Config):
    """Which still clusters are measured over the sequence, and when one is a walker."""

    span: int = param(4, "frames on each side of t the walkers are fitted to", lo=1, hi=32)
    find: DiscoverConfig = dataclasses.field(
        # at 15-30 m the lowest beam on a person is 0.5-0.7 m up (32 beams): the training
        # targets' 0.5 m lost 43 of 246 walker-frames of the validation seeds; the slide
        # rule drops walls and kerbs ICP slid along themselves (docs/experiments/
        # 2026-12-24-walkers-at-inference.md)
        default_factory=lambda: DiscoverConfig(max_base_m=0.8, slide_aspect=3.0),
        metadata={"doc": "which clusters are candidates, and the least walking speed"},
    )
    level: bool = param(
        True,
        "walkers move across the ground: drop the fits' vertical motion (ICP slides an "
        "upright body along itself)",
    )
    fit: SlowTargetConfig = dataclasses.field(
        default_factory=SlowTargetConfig, metadata={"doc": "the multi-frame fits"}
    )


@dataclass(frozen=True)
class Walkers:
    """A pair's prediction with its walkers: flow (N, 3), instance (N,) int32 (the
    walkers numbered after the model's instances), and (N, 3) the walkers' velocity (m a
    sweep, frame t's axes; 0 elsewhere)."""

    flow: np.ndarray
    instance: np.ndarray
    velocity: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """(N,) bool: the walkers' points."""
        return np.abs(self.velocity).sum(axis=1) > 0


def add_walkers(
    points: np.ndarray,
    flow: np.ndarray,
    instance: np.ndarray,
    seen: np.ndarray,
    others: list[OtherFrame],
    ego_motion: np.ndarray,
    ground_z: float,
    cluster: ClusterConfig,
    cfg: WalkerConfig = WalkerConfig(),
) -> Walkers:
    """The module docstring's walkers of frame t: ``points`` (N, 3) with the model's
    ``flow`` and ``instance``, ``seen`` (N,) the points the network saw, ``others`` the
    other frames (their non-ground points in t's coordinates), ``ground_z`` t's ground
    height and ``cluster`` the coarse stage's clustering."""
    taken = (instance > 0) | ~seen
    _, clusters, velocity = discover_slow_movers(
        points, taken, instance, others, cluster, ground_z, cfg.fit, cfg.find
    )
    new = clusters > (int(instance.max()) if len(instance) else 0)
    if cfg.level:
        velocity[:, 2] = 0.0
    out_flow = np.array(flow, np.float32)
    p = points[new].astype(np.float64)
    out_flow[new] = transform_points(ego_motion, p + velocity[new]) - p
    return Walkers(
        out_flow,
        np.where(new, clusters, instance).astype(np.int32),
        np.where(new[:, None], velocity, 0.0),
    )


def scene_ego_motions(scene: Scene) -> list[np.ndarray | None]:
    """Every pair's ego motion from the scene: stored, else from the poses, else None."""
    poses = scene.poses()
    out: list[np.ndarray | None] = []
    for i in range(scene.num_pairs):
        em = scene.ego_motion(i)
        if em is None and poses is not None:
            em = inv_se3(poses[i + 1]) @ poses[i]
        out.append(em)
    return out


class FrameWindow:
    """A scene's walkers, pair by pair, while a pass walks it forward (:meth:`walkers`):
    the frames around t, each read once, its ground found once (as ``predict_pair`` finds
    it), and only the points the network sees kept (non-ground when it removes the
    ground, within the crop). ``egos[m]`` takes frame m's coordinates into frame m+1's
    (default: the scene's own, :func:`scene_ego_motions`); ``cluster`` is the coarse
    stage's clustering (the checkpoint's)."""

    def __init__(
        self,
        scene: Scene,
        crop_m: float,
        remove_ground: bool,
        cluster: ClusterConfig,
        cfg: WalkerConfig = WalkerConfig(),
        egos: list[np.ndarray | None] | None = None,
        ground_cfg: GroundConfig | None = None,
    ):
        self.scene, self.cfg, self.cluster = scene, cfg, cluster
        self.egos = scene_ego_motions(scene) if egos is None else egos
        self.span = cfg.span
        self.crop_m, self.remove_ground = crop_m, remove_ground
        self.ground_cfg = ground_cfg or GroundConfig()
        self._seen: dict[int, tuple[np.ndarray, float]] = {}

    def walkers(
        self,
        t: int,
        points: np.ndarray,
        flow: np.ndarray,
        instance: np.ndarray,
        seen: np.ndarray,
        ego_motion: np.ndarray,
    ) -> Walkers:
        """Pair t's prediction (frame t's ``points``, ``flow``, ``instance``, the points the
        network ``seen``) with its walkers (:func:`add_walkers`)."""
        return add_walkers(points, flow, instance, seen, self.others(t), ego_motion,
                           self.ground_z(t), self.cluster, self.cfg)  # fmt: skip

    def _frame(self, j: int) -> tuple[np.ndarray, float]:
        """Frame j's points the network sees, and its ground height."""
        if j not in self._seen:
            f = self.scene.frame(j, only=("ground_mask",))
            ground = ground_mask(f, self.ground_cfg)
            keep = ~ground if self.remove_ground else np.ones(f.num_points, bool)
            if self.crop_m > 0:
                keep &= (np.abs(f.points[:, :2]) < self.crop_m).all(axis=1)
            self._seen[j] = (f.points[keep], ground_height(f.points, ground))
        return self._seen[j]

    def others(self, t: int) -> list[OtherFrame]:
        """Frames t − span … t + span that exist (t left out), in t's coordinates."""
        lo, hi = max(0, t - self.span), min(len(self.scene) - 1, t + self.span)
        if any(self.egos[m] is None for m in range(lo, hi)):
            return []  # a pair without an ego motion breaks the chain: no walkers here
        for j in [j for j in self._seen if j < lo]:  # behind the window: never needed again
            del self._seen[j]
        points = {j: self._frame(j)[0] for j in range(lo, hi + 1) if j != t}
        return other_frames(points, cast(list[np.ndarray], self.egos), t)  # none is None here

    def ground_z(self, t: int) -> float:
        """Frame t's ground height (m)."""
        return self._frame(t)[1]
