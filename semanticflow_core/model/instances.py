"""Instances from the network's outputs (beyond the paper's l̂ = argmax m).

The paper reads instances off the mask head: l̂ = argmax m. Trained with L_BF, the head's
foreground probability p_fg = 1 − σ(m⁽⁰⁾) is good (on the validation seeds its foreground
has 1.03× as many points as the true moving objects), but the argmax is not: L_BF only
asks σ(m⁽⁰⁾) to be high on the background, so another slot's logit can still beat m⁽⁰⁾
there, and the argmax puts whole walls into object slots (docs/model.md); and our network
is translation-equivariant, so two cars that look alike get the same slot wherever they
are. On the validation seeds l̂'s moving-object PQ is 0.29. So the default decoding keeps
the head's foreground and separates it with geometry and the predicted flow:

1. a point is foreground when p_fg > 0.5 (σ(m⁽⁰⁾) < 0.5, the p_bg of L_BF);
2. gathered into ``cell_m`` cubes first, two cubes are linked when their centroids are
   within ``link_m`` and their mean flows differ by less than ``max_speed_diff_mps`` · dt
   (two cars side by side that move differently stay apart);
3. an instance is a connected component of that graph with at least ``min_points``
   points; smaller ones are dropped (label 0);
4. with frame t+1 at hand (inference), an instance is cut where t+1 shows part of it
   standing still beside a part that moves (:mod:`.split`: a parked car the mover's
   smooth flow chained in), and the rest grouped again.

Its confidence (for AP) is the mean p_fg of its points. The parameters were chosen on
the validation seeds (docs/model.md), never on test seeds: PQ 0.96 there, against 0.89
for grouping the points the flow moves and 0.29 for the argmax.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config, param
from ..grouping import group_instances
from .split import static_cut


@dataclass(frozen=True)
class InstanceConfig(Config):
    """How the foreground points are grouped into instances."""

    link_m: float = param(
        2.0, "foreground points this close are linked into one instance (m)", lo=0.01, hi=20.0
    )
    max_speed_diff_mps: float = param(
        3.0,
        "linked points' flows differ by less than this speed × dt (m/s)",
        lo=0.0,
        hi=100.0,
        lo_open=True,
    )
    min_points: int = param(50, "instances with fewer points are dropped", lo=1, hi=10**6)
    cell_m: float = param(
        0.5,
        "points are gathered into cubes of this side before linking (m)",
        lo=0.01,
        hi=5.0,
        lo_open=True,
    )
    link_per_m: float = param(
        0.0,
        "the link grows with range: link_per_m × range, between link_min_m and link_m "
        "(0 = link_m everywhere)",
        lo=0.0,
        hi=1.0,
    )
    link_min_m: float = param(
        0.0, "with link_per_m: the shortest link, near the sensor (m)", lo=0.0, hi=20.0
    )
    split: bool = param(
        True, "cut an instance where t+1 shows part of it standing still (needs t+1)"
    )
    split_margin_m: float = param(
        0.15,
        "split: a cube is evidence when moving it by F or by F_ego puts its points this much "
        "nearer t+1 (median, m)",
        lo=0.01,
        hi=5.0,
    )
    split_link_m: float = param(
        0.6,
        "split: the other cubes go with the seed nearest along cubes this close (m)",
        lo=0.01,
        hi=20.0,
    )
    split_min_share: float = param(
        0.05,
        "split: the static seeds hold at least this share of the instance's points",
        lo=0.0,
        hi=1.0,
    )
    split_still: bool = param(
        True,
        "split: an instance with static seeds and no moving one is cut too (the cubes the "
        "static seeds reach leave the foreground), the static seeds grouped across "
        "instances",
    )
    split_min_points: int = param(
        45,
        "split: evidence cubes that make a seed hold at least this many points (the "
        "validation seeds' false static seeds held 20-40, the true ones 46-179)",
        lo=1,
        hi=10**6,
    )


def instances_of(*args, **kwargs) -> np.ndarray:
    """(N,) int32 instance ids of the ``foreground`` points by ``cfg`` (module docstring):
    :func:`split_instances`'s ids, with its arguments."""
    return split_instances(*args, **kwargs)[0]


def split_instances(
    points: np.ndarray,
    flow: np.ndarray,
    foreground: np.ndarray,
    dt_s: float,
    cfg: InstanceConfig = InstanceConfig(),
    next_frame: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(N,) int32 instance ids of the ``foreground`` points by ``cfg`` (module docstring),
    and the (N,) bool mask of the foreground points step 4 cut off (t+1 shows them
    standing still beside a mover: the verified gate gives them the ego flow).
    ``next_frame`` = (ego flow (N, 3), the points of t+1 the network saw (M, 3)) turns on
    step 4 (``cfg.split``)."""

    def group(fg: np.ndarray) -> np.ndarray:
        return group_instances(
            points, flow, fg, cfg.link_m, cfg.max_speed_diff_mps * dt_s, cfg.min_points,
            cfg.cell_m, cfg.link_per_m, cfg.link_min_m,
        )  # fmt: skip

    instance = group(foreground)
    cut = np.zeros(len(points), bool)
    if cfg.split and next_frame is not None:
        cut = static_cut(points, flow, *next_frame, instance, cfg)
        if cut.any():
            instance = group(foreground & ~cut)
    return instance, cut


def instance_scores(instance: np.ndarray, fg_prob: np.ndarray) -> np.ndarray:
    """(N,) float32: each point's instance confidence, the mean ``fg_prob`` of its instance
    (1 − fg_prob off the instances, the confidence of "no instance")."""
    score = (1.0 - fg_prob).astype(np.float32)
    on = instance > 0
    if on.any():
        inv = np.unique(instance[on], return_inverse=True)[1]
        mean = np.bincount(inv, fg_prob[on]) / np.bincount(inv)
        score[on] = mean[inv]
    return score
