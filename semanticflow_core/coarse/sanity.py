"""Sanity warnings on a scene's pseudo-labels: signs that they, or the data under them,
are broken, found before self-supervised training learns them.

Four checks, each a plain threshold (:class:`SanityConfig`):

- ψ marks too large a share of a frame's non-ground points dynamic, or far more than in
  the scene's other frames (KITTI frame 0 once had 49 % against 0.4–10 % elsewhere, from a
  ratio-test bug; the simulator's traffic truly moves up to 49 %);
- the frame interval is far from the 0.1 s the model was trained on (a 2 Hz nuScenes
  sequence is accepted, and every motion is five times what the model knows);
- many points lie in the ego vehicle's box (its own returns become the top review
  entries; ``convert points --ego-box`` drops them);
- ICP's inlier share is low (its ego motion, and every ψ built on it, is suspect).

:func:`frame_sanity` measures one frame, :func:`scene_warnings` turns a scene's
measurements into one line per check that fails. ``label`` stores the lines in the
sidecar (attribute ``warnings``); ``log``, ``view`` and ``tune`` show them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import Config, param
from .pipeline import FrameLabels


@dataclass(frozen=True)
class SanityConfig(Config):
    """When the labels of a scene are called suspect."""

    max_dynamic_share: float = param(
        0.5,
        "warn when ψ marks more than this share of a frame's non-ground points dynamic "
        "(the simulator's traffic truly reaches 0.49, real sweeps 0.1)",
        lo=0.01,
        hi=1.0,
        step=0.01,
    )
    outlier_factor: float = param(
        3.0,
        "also warn when a frame's ψ share is this many times the scene's median share ...",
        lo=1.0,
        hi=100.0,
        step=0.5,
    )
    outlier_min_share: float = param(
        0.15,
        "... and above this share (KITTI frame 0 once had 0.49 against a median of 0.01)",
        lo=0.0,
        hi=1.0,
        step=0.01,
    )
    min_interval_s: float = param(
        0.05, "warn when the median frame interval is below this (s)", lo=0.0, hi=1.0, step=0.01
    )
    max_interval_s: float = param(
        0.2, "warn when the median frame interval is above this (s)", lo=0.01, hi=10.0, step=0.01
    )
    ego_box_m: tuple[float, float, float, float] = param(
        (-2.5, 2.5, -1.25, 1.25),
        "the ego vehicle's box in the ego frame: x min, x max, y min, y max (m)",
    )
    max_ego_box_points: int = param(
        500, "warn when a frame has more points than this in the ego box", lo=0, hi=1_000_000
    )
    min_icp_fitness: float = param(
        0.3,
        "warn when ICP's inlier share is below this on a pair it estimated "
        "(simulated 0.66, KITTI 0.86, AV2 0.83)",
        lo=0.0,
        hi=1.0,
        step=0.01,
    )


@dataclass(frozen=True)
class FrameSanity:
    """What the checks measure on one frame."""

    index: int
    dynamic_share: float  # of the non-ground points; NaN without any
    ego_box_points: int
    icp_fitness: float  # NaN where ICP did not run (poses, last frame)


def frame_sanity(
    index: int, points: np.ndarray, labels: FrameLabels, cfg: SanityConfig | None = None
) -> FrameSanity:
    """Measure frame ``index``: its points (ego frame) and its labels."""
    cfg = cfg or SanityConfig()
    non_ground = ~np.asarray(labels.ground, bool)
    share = float(labels.dufo[non_ground].mean()) if non_ground.any() else math.nan
    x0, x1, y0, y1 = cfg.ego_box_m
    p = np.asarray(points)
    in_box = (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
    fitness = labels.icp_fitness if labels.ego_source == "icp" else math.nan
    return FrameSanity(index, share, int(in_box.sum()), float(fitness))


def scene_warnings(
    timestamps_ns: list[int], frames: list[FrameSanity], cfg: SanityConfig | None = None
) -> list[str]:
    """One line per failed check over a scene's frames (none when all pass)."""
    cfg = cfg or SanityConfig()
    out = []
    if len(timestamps_ns) > 1:
        dt = float(np.median(np.diff(np.asarray(timestamps_ns, np.int64)))) / 1e9
        if not cfg.min_interval_s <= dt <= cfg.max_interval_s:
            out.append(
                f"the frame interval is {dt:.3g} s ({1 / dt:.3g} Hz), far from the 0.1 s "
                "the model was trained on: every motion it sees is scaled by as much"
            )
    share = [f for f in frames if f.dynamic_share > cfg.max_dynamic_share]
    if share:
        worst = max(share, key=lambda f: f.dynamic_share)
        out.append(
            f"ψ marks over {cfg.max_dynamic_share:.0%} of the non-ground points dynamic in "
            f"{_count(share, frames)} ({_frames(share)}; worst frame {worst.index}: "
            f"{worst.dynamic_share:.0%}): the labels are likely wrong there"
        )
    shares = [f.dynamic_share for f in frames if not math.isnan(f.dynamic_share)]
    median = float(np.median(shares)) if shares else math.nan
    odd = [
        f
        for f in frames
        if f not in share
        and f.dynamic_share > max(cfg.outlier_min_share, cfg.outlier_factor * median)
    ]
    if odd:
        worst = max(odd, key=lambda f: f.dynamic_share)
        out.append(
            f"ψ marks far more of the non-ground points dynamic in {_count(odd, frames)} "
            f"than the scene's median of {median:.1%} ({_frames(odd)}; worst frame "
            f"{worst.index}: {worst.dynamic_share:.0%}): the labels are likely wrong there"
        )
    box = [f for f in frames if f.ego_box_points > cfg.max_ego_box_points]
    if box:
        worst = max(box, key=lambda f: f.ego_box_points)
        out.append(
            f"over {cfg.max_ego_box_points} points lie in the ego vehicle's box in "
            f"{_count(box, frames)} (up to {worst.ego_box_points:,} in frame {worst.index}): "
            "its own returns? drop them (convert points --ego-box)"
        )
    low = [f for f in frames if f.icp_fitness < cfg.min_icp_fitness]  # NaN compares False
    if low:
        worst = min(low, key=lambda f: f.icp_fitness)
        out.append(
            f"ICP's inlier share is under {cfg.min_icp_fitness:g} in {_count(low, frames)} "
            f"({_frames(low)}; {worst.icp_fitness:.2f} in frame {worst.index}): their ego "
            "motion, and the ψ built on it, are suspect"
        )
    return out


def _count(hit: list[FrameSanity], frames: list[FrameSanity]) -> str:
    return f"{len(hit)} of {len(frames)} frames"


def _frames(hit: list[FrameSanity], most: int = 6) -> str:
    ids = [str(f.index) for f in hit[:most]]
    return "frames " + ", ".join(ids) + (", …" if len(hit) > most else "")


def frame_warnings(
    sanity: FrameSanity, interval_s: float | None = None, cfg: SanityConfig | None = None
) -> list[str]:
    """The checks on one frame, as the viewers show them beside it; ``interval_s``: the
    time to the next frame, when there is one."""
    cfg = cfg or SanityConfig()
    out = []
    if interval_s is not None and not cfg.min_interval_s <= interval_s <= cfg.max_interval_s:
        out.append(f"{interval_s:.3g} s to the next frame, far from the 0.1 s the model knows")
    if sanity.dynamic_share > cfg.max_dynamic_share:
        out.append(
            f"ψ marks {sanity.dynamic_share:.0%} of the non-ground points dynamic "
            f"(over {cfg.max_dynamic_share:.0%}): the labels are likely wrong"
        )
    if sanity.ego_box_points > cfg.max_ego_box_points:
        out.append(
            f"{sanity.ego_box_points:,} points in the ego vehicle's box "
            f"(over {cfg.max_ego_box_points}): its own returns?"
        )
    if sanity.icp_fitness < cfg.min_icp_fitness:
        out.append(
            f"ICP's inlier share is {sanity.icp_fitness:.2f} (under {cfg.min_icp_fitness:g}): "
            "the ego motion is suspect"
        )
    return out
