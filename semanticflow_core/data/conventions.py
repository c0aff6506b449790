"""Conventions checked against the data: what a new user's own sensor gets wrong first.

A wrong convention converts without an error and labels without one, and the model then
moves a third of the static world. Each check reads what the scene itself says, and each
warning is one line naming the frames and the flag that fixes it:

* **the speed the poses imply** at the scene's timestamps: beyond ``max_speed_mps`` (a
  2 Hz keyframe log converted at the default ``--rate 10`` drives 45 m/s), or one step
  far longer than its neighbours' (a dropped sweep: 0.97 m against 0.16 m);
* **the direction the ego moves in its own frame**: mostly along ±y or backwards means
  the sensor's forward axis is not x (``--extrinsic``);
* **the ground's height**: the densest low layer of points far from z = 0 means the
  points are in the sensor's frame without its height (``--sensor-height``).

ICP against the poses is checked per frame where the coarse stage runs ICP
(:mod:`..coarse.ego` names the frame). The thresholds were measured on the shared
scenes and the simulator, none of which warns (docs/data.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config, param
from ..geometry import inv_se3


@dataclass(frozen=True)
class ConventionsConfig(Config):
    """When a scene's conventions look wrong."""

    max_speed_mps: float = param(
        40.0,
        "warn when the poses imply a faster step (m/s; the shared KITTI frames reach 9)",
        lo=1.0,
    )
    jump_factor: float = param(
        3.0,
        "warn when one step is this many times the median of its neighbours' (a dropped sweep) ...",
        lo=1.5,
        hi=100.0,
    )
    jump_min_m: float = param(0.3, "... and longer than this (m)", lo=0.0, hi=100.0)
    moving_step_m: float = param(
        0.05, "steps shorter than this say nothing of the direction (m)", lo=0.0, hi=10.0
    )
    min_forward_share: float = param(
        0.5,
        "warn when fewer of the moving steps than this go mostly along +x",
        lo=0.0,
        hi=1.0,
    )
    max_ground_offset_m: float = param(
        0.55,
        "warn when the ground lies farther than this from z = 0 (m; AV2's ego frame puts it "
        "at -0.41, a handheld log without --sensor-height at -0.67)",
        lo=0.01,
        hi=10.0,
    )


def _frames(idx) -> str:
    idx = [int(i) for i in idx]
    shown = ", ".join(map(str, idx[:6])) + (f" and {len(idx) - 6} more" if len(idx) > 6 else "")
    return f"frame {shown}" if len(idx) == 1 else f"frames {shown}"


def pose_warnings(
    stamps_ns: np.ndarray, poses: np.ndarray, cfg: ConventionsConfig = ConventionsConfig()
) -> list[str]:
    """The speed and direction checks of the module docstring on (K,) timestamps and
    (K, 4, 4) ego poses; one line per failing check."""
    out: list[str] = []
    if len(poses) < 2:
        return out
    step = np.array([inv_se3(poses[k]) @ poses[k + 1] for k in range(len(poses) - 1)])
    move = step[:, :3, 3]  # in frame k's own axes
    length = np.linalg.norm(move, axis=1)
    dt = np.diff(np.asarray(stamps_ns, np.int64)) / 1e9
    speed = length / np.maximum(dt, 1e-9)
    fast = np.flatnonzero(speed > cfg.max_speed_mps)
    if len(fast):
        rate = 1.0 / float(np.median(dt))
        out.append(
            f"the poses imply up to {speed.max():.0f} m/s at the scene's {rate:.3g} Hz "
            f"({_frames(fast)} to the next): is the sweep rate right? (--rate, --timestamps)"
        )
    jumps = []
    for k in range(len(length)):
        near = np.r_[length[max(0, k - 5) : k], length[k + 1 : k + 6]]
        if len(near) and length[k] > cfg.jump_min_m:
            if length[k] > cfg.jump_factor * max(float(np.median(near)), 1e-3):
                jumps.append(k)
    if jumps:
        k = jumps[0]
        near = np.r_[length[max(0, k - 5) : k], length[k + 1 : k + 6]]
        out.append(
            f"{_frames(jumps)} to the next: a {length[k]:.2f} m step where the neighbours move "
            f"{np.median(near):.2f} m: a dropped sweep? (the poses and the sweeps must pair one "
            "to one)"
        )
    moving = length > cfg.moving_step_m
    if moving.sum() >= 3:
        fwd = move[moving, 0] > np.abs(move[moving, 1])
        if fwd.mean() < cfg.min_forward_share:
            sideways = np.abs(move[moving, 1]) >= np.abs(move[moving, 0])
            way = "along its y axis" if sideways.mean() >= 0.5 else "backwards (along −x)"
            out.append(
                f"the ego moves mostly {way} in its own frame ({fwd.mean():.0%} of the moving "
                "steps go forward along +x): the sensor's forward axis is not x; give "
                "--extrinsic (docs/data.md: a y-forward sensor)"
            )
    return out


def ground_level(points: np.ndarray, min_range_m: float = 3.0, max_range_m: float = 30.0):
    """The height of the densest 0.1 m layer among the lowest third of the points 3–30 m
    away horizontally: the ground, on a sweep of a street or a room (None when too few)."""
    r = np.hypot(points[:, 0], points[:, 1])
    z = points[(r > min_range_m) & (r < max_range_m), 2]
    if len(z) < 100:
        return None
    low = z[z <= np.quantile(z, 1 / 3)]
    edges = np.arange(low.min(), low.max() + 0.1, 0.1)
    if len(edges) < 2:
        return float(np.median(low))
    hist, edges = np.histogram(low, edges)
    k = int(np.argmax(hist))
    return float(np.median(low[(low >= edges[k]) & (low <= edges[k + 1])]))


def ground_warning(
    levels: dict[int, float | None], cfg: ConventionsConfig = ConventionsConfig()
) -> str | None:
    """One line when the ground (:func:`ground_level` of a few frames, by index) lies
    farther than ``max_ground_offset_m`` from z = 0, else None."""
    known = {i: z for i, z in levels.items() if z is not None}
    if not known:
        return None
    z = float(np.median(list(known.values())))
    if abs(z) <= cfg.max_ground_offset_m:
        return None
    fix = f"--sensor-height {-z:.2f}" if z < 0 else "--extrinsic (the sensor sits below z = 0?)"
    return (
        f"the ground lies at z = {z:+.2f} m ({_frames(sorted(known))}), not near 0: are the "
        f"points in the sensor's frame? give {fix}"
    )


def scene_conventions(scene, cfg: ConventionsConfig = ConventionsConfig()) -> list[str]:
    """Every check of the module docstring on a scene: its poses (read alone) and the
    ground of its first, middle and last frames."""
    out: list[str] = []
    poses = scene.poses()
    if poses is not None:
        out += pose_warnings(np.asarray(scene.timestamps), poses, cfg)
    picks = sorted({0, len(scene) // 2, len(scene) - 1}) if len(scene) else []
    line = ground_warning({i: ground_level(scene.frame(i, only=()).points) for i in picks}, cfg)
    if line:
        out.append(line)
    return out
