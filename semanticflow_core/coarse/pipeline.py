"""The coarse stage over a scene: pseudo-labels ψ, clusters and F_ego per frame.

Two streaming passes, so memory stays at a few frames whatever the scene's length:

1. **Integrate.** For each pair, the initial ego motion is the poses' (or, without poses,
   robust ICP over all points, seeded by the previous pair: constant velocity), and
   without poses the world poses are chained from it. Every frame's non-ground points go
   into DUFOMap at the lidar's pose; free space is propagated once.
2. **Label**, with one frame of look-ahead: DUFOMap segments frame t, the ratio test
   compares it with t+1, the vote spreads ψ over clusters, DBSCAN clusters the dynamic
   points, consensus checks them against t−1 and t+1, and ICP between the static
   backgrounds (every point not in ψ, ground included) of t and t+1 gives the final F_ego.
"""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from ..data.frame import Frame
from ..data.scene import Scene
from ..data.scene_range import SceneRange
from ..geometry import inv_se3, transform_points
from ..trace import Trace
from .cluster import cluster_points, consensus
from .config import CoarseConfig
from .dynamic import DufoMap, coarse_psi, ratio_values
from .ego import EgoEstimate, icp_ego_motion
from .ground import ground_mask


@dataclass(frozen=True)
class FrameLabels:
    """The coarse pseudo-labels of one frame.

    Attributes:
        timestamp_ns: the frame's timestamp.
        ground: (N,) bool ground mask used.
        dufo: (N,) uint8 coarse ψ (1 = dynamic).
        cluster_raw: (N,) int32 clusters before consensus (0 = none).
        cluster: (N,) int32 clusters after consensus (0 = none).
        ego_motion: (4, 4) estimated F_ego to the next frame; None for the last frame.
        ego_source: 'icp' or the fallback used ('pose', 'previous', 'identity'); '' last.
        icp_fitness, icp_rmse: ICP's inlier share and RMSE (NaN where not run).
        seconds: time spent per stage on this frame.
    """

    timestamp_ns: int
    ground: np.ndarray
    dufo: np.ndarray
    cluster_raw: np.ndarray
    cluster: np.ndarray
    ego_motion: np.ndarray | None
    ego_source: str = ""
    icp_fitness: float = float("nan")
    icp_rmse: float = float("nan")
    seconds: dict[str, float] = field(default_factory=dict)


@dataclass
class _Work:
    """Frame t's intermediate results while it waits in the look-ahead window."""

    index: int
    frame: Frame
    ground: np.ndarray
    psi: np.ndarray
    raw: np.ndarray
    seconds: dict[str, float]


class _Clock:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self._t = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.seconds[stage] += now - self._t
        self._t = now


def label_scene(
    scene: Scene | SceneRange,
    cfg: CoarseConfig,
    trace: Trace | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Iterator[FrameLabels]:
    """Yield the coarse labels of every frame of ``scene`` in order.

    ``progress(done, n)`` is called after each frame of each of the two passes, so it
    counts 1..n twice (pass 1: ego motion and DUFOMap; pass 2: ψ, clusters, consensus)."""
    n = len(scene)
    # -- pass 1: initial ego motion, world poses, DUFOMap integration ----------------------
    dufo = DufoMap(cfg.dynamic)
    has_poses = all(scene.has_key(i, "pose") for i in range(n))
    init: list[np.ndarray] = []
    poses: list[np.ndarray] = []
    pass1: defaultdict[str, float] = defaultdict(float)
    # Each frame's ground mask, found here once for both passes (packed: N/8 bytes a
    # frame, 2 MB for an AV2 log of 157 sweeps). A traced run finds it again in pass 2,
    # so that the trace gets its records.
    grounds: list[np.ndarray] = []
    prev: tuple[Frame, np.ndarray] | None = None
    for i in range(n):
        c = _Clock()
        f = scene.frame(i)
        g = ground_mask(f, cfg.ground)
        grounds.append(np.packbits(g))
        c.lap("ground")
        if prev is not None:
            pf, pg = prev
            if has_poses:
                assert f.pose is not None and pf.pose is not None
                init.append(inv_se3(f.pose) @ pf.pose)
            else:
                est = icp_ego_motion(
                    pf.points, f.points, cfg.ego, fallback=init[-1] if init else None, index=i - 1
                )
                init.append(est.transform)
            c.lap("icp")
        poses.append(
            f.pose
            if has_poses and f.pose is not None
            else chain_pose(poses[-1] if poses else None, init[-1] if init else None)
        )
        dufo.integrate(f.points[~g], poses[-1], f.sensor_pose)
        c.lap("dufomap")
        for k, v in c.seconds.items():
            pass1[k] += v
        prev = (f, g)
        if progress:
            progress(i + 1, n)
    c = _Clock()
    dufo.propagate()
    c.lap("dufomap")
    pass1["dufomap"] += c.seconds["dufomap"]
    share = {k: v / n for k, v in pass1.items()}  # pass-1 cost spread over the frames

    # -- pass 2: ψ, clusters, consensus, final ICP --------------------------------------------
    window: dict[int, _Work] = {}  # frames t-1, t, t+1 around the one being finished

    def ground(k: int, frame: Frame) -> np.ndarray:
        if trace is not None:
            return ground_mask(frame, cfg.ground, trace)
        return np.unpackbits(grounds[k], count=frame.num_points).astype(bool)

    c = _Clock()  # frame 0's clock starts with its ground
    nxt = scene.frame(0)
    g_nxt = ground(0, nxt)
    c.lap("ground")
    for i in range(n):
        # Each frame's ground is found once here: as t+1 for the ratio test, then as t.
        f, g = nxt, g_nxt
        if i:
            c = _Clock()
        ng = ~g
        flags = dufo.segment(f.points[ng], poses[i], f.sensor_pose)
        c.lap("dufomap")
        ratio = None
        if i + 1 < n:
            nxt = scene.frame(i + 1)
            c.lap("ratio")
            g_nxt = ground(i + 1, nxt)
            c.lap("ground")
            # Against every point of t+1, ground included: a low static point whose
            # neighbours fell into t+1's ground mask is not dynamic (KITTI frame 0's
            # ground mask is 3.6 points in 100 smaller than frame 1's, and against t+1's
            # non-ground points alone 12 % of its points failed the test, 49 % after the
            # vote; docs/coarse.md)
            ratio = ratio_values(f.points[ng], init[i], nxt.points)
        elif i >= 1:  # the last frame looks back instead: R⁻¹ into t−1
            prev_w = window[i - 1]
            ratio = ratio_values(f.points[ng], inv_se3(init[i - 1]), prev_w.frame.points)
        far = _far_ratio(scene, i, f.points[ng], poses, cfg.dynamic.ratio_span)
        c.lap("ratio")
        psi = coarse_psi(f.points, g, flags, ratio, cfg.dynamic, trace, f.timestamp_ns, far)
        c.lap("vote")
        raw = np.zeros(f.num_points, np.int32)
        raw[psi] = cluster_points(f.points[psi], cfg.cluster)
        c.lap("cluster")
        for k, v in share.items():
            c.seconds[k] += v
        window[i] = _Work(i, f, g, psi, raw, dict(c.seconds))
        if i >= 1:
            yield _finish(window, i - 1, init, has_poses, cfg, trace)
            window.pop(i - 2, None)
        if progress:
            progress(i + 1, n)
    yield _finish(window, n - 1, init, has_poses, cfg, trace)


def _far_ratio(
    scene: Scene | SceneRange, i: int, points: np.ndarray, poses: list[np.ndarray], span: int
) -> np.ndarray | None:
    """The ratio values of frame ``i``'s ``points`` against frames i + k and i − k, the
    smaller of the two, with k = ``span`` or as many frames as the scene has on the
    nearer side; None for span 1 or fewer than 2 frames on either side. Both sides: a
    static object the ego passes is hidden or revealed on one side only (a parked car
    8 m away failed the one-sided test whole), a mover fails both."""
    k = min(span, i, len(scene) - 1 - i)
    if span <= 1 or k < 2:
        return None
    out = None
    for j in (i + k, i - k):
        motion = inv_se3(poses[j]) @ poses[i]  # frame i's coordinates into frame j's
        r = ratio_values(points, motion, scene.frame(j).points)
        out = r if out is None else np.minimum(out, r)
    return out


def chain_pose(prev: np.ndarray | None, motion: np.ndarray | None) -> np.ndarray:
    """World←ego pose of the next frame of a scene without poses: the previous pose
    composed with the inverse of the ego motion from it (which maps t−1's coordinates
    into t's); the identity for the first frame (``prev`` None)."""
    if prev is None or motion is None:
        return np.eye(4)
    return prev @ inv_se3(motion)


def neighbour_motion(motions: list[np.ndarray], t: int, j: int) -> np.ndarray | None:
    """(4, 4) mapping frame ``j``'s coordinates (j = t ± 1) into frame ``t``'s, from the
    ego motions ``motions[k]`` (frame k's coordinates into k+1's); None past either end."""
    if j == t - 1:
        return motions[t - 1] if t >= 1 else None
    if j == t + 1:
        return inv_se3(motions[t]) if t < len(motions) else None
    raise ValueError(f"neighbour_motion: frame {j} is not next to frame {t}")


def _finish(
    window: dict[int, _Work],
    t: int,
    init: list[np.ndarray],
    has_poses: bool,
    cfg: CoarseConfig,
    trace: Trace | None,
) -> FrameLabels:
    """Consensus and final ICP for frame ``t``, using its neighbours in ``window``."""
    cur = window[t]
    c = _Clock()
    neighbours = []
    for j in (t - 1, t + 1):
        motion = neighbour_motion(init, t, j)
        if j in window and motion is not None:  # neighbour's clusters in t's coordinates
            other = window[j]
            m = other.raw > 0
            neighbours.append((transform_points(motion, other.frame.points[m]), other.raw[m]))
    refined = cur.raw.copy()
    if cfg.cluster.consensus:
        m = cur.raw > 0
        refined[m] = consensus(
            cur.frame.points[m], cur.raw[m], neighbours, cfg.cluster, cfg.cluster.min_cluster_points
        )
    c.lap("consensus")
    est: EgoEstimate | None = None
    if t + 1 in window:
        nx = window[t + 1]
        src = cur.frame.points[~cur.psi]  # static background, ground included
        dst = nx.frame.points[~nx.psi]
        est = icp_ego_motion(
            src,
            dst,
            cfg.ego,
            init=init[t],
            pose_motion=init[t] if has_poses else None,
            fallback=None if has_poses else init[t],
            trace=trace,
            frame=cur.frame.timestamp_ns,
            index=t,
        )
    c.lap("icp")
    if trace is not None:
        ts = cur.frame.timestamp_ns
        trace.put("coarse/clusters", "raw", cur.raw, ts)
        trace.put("coarse/clusters", "refined", refined, ts)
    seconds = dict(cur.seconds)
    for stage, v in c.seconds.items():
        seconds[stage] = seconds.get(stage, 0.0) + v
    return FrameLabels(
        timestamp_ns=cur.frame.timestamp_ns,
        ground=cur.ground,
        dufo=cur.psi.astype(np.uint8),
        cluster_raw=cur.raw,
        cluster=refined,
        ego_motion=None if est is None else est.transform,
        ego_source="" if est is None else est.source,
        icp_fitness=float("nan") if est is None else est.fitness,
        icp_rmse=float("nan") if est is None else est.rmse,
        seconds=seconds,
    )
