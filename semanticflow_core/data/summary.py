"""What a scene holds: sizes from the file's metadata and ground-truth statistics."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .. import categories as cat
from .scene import Scene


@dataclass(frozen=True)
class GTStats:
    """Ground-truth statistics over the pairs of a scene (points of frame t)."""

    pairs: int
    points: int
    valid: int
    background_static: int  # BS: category 0, residual below the dynamic threshold
    foreground_static: int  # FS: inside an object, not moving
    foreground_dynamic: int  # FD: inside an object, moving
    background_dynamic: int  # should be ~0; a sign of label trouble when it is not
    instances: int  # distinct instance ids over the scene
    dynamic_instances: int  # instances with at least one dynamic point
    category_points: dict[str, int] = field(default_factory=dict)
    max_speed_mps: float = 0.0  # fastest residual motion of a valid point


@dataclass(frozen=True)
class SceneSummary:
    path: str
    frames: int
    duration_s: float
    points_min: int
    points_mean: float
    points_max: int
    has_poses: bool
    has_ground: bool
    has_sensor_pose: bool
    source: str
    gt: GTStats | None


def summarize(scene: Scene, read_frames: bool = True) -> SceneSummary:
    """Summarise ``scene``. ``read_frames`` reads (and so validates) every frame once and
    counts the ground-truth classes; without it only the file's metadata is used."""
    counts = [scene.num_points(i) for i in range(len(scene))]
    has = {
        k: all(scene.has_key(i, k) for i in range(len(scene)))
        for k in ("pose", "ground_mask", "sensor_pose")
    }
    gt = _gt_stats(scene) if read_frames else None
    return SceneSummary(
        path=str(scene.path),
        frames=len(scene),
        duration_s=(scene.timestamps[-1] - scene.timestamps[0]) * 1e-9,
        points_min=min(counts),
        points_mean=float(np.mean(counts)),
        points_max=max(counts),
        has_poses=has["pose"],
        has_ground=has["ground_mask"],
        has_sensor_pose=has["sensor_pose"],
        source=str(scene.attrs.get("source", "unknown")),
        gt=gt,
    )


def _gt_stats(scene: Scene) -> GTStats | None:
    """Read each frame once (validating it); statistics over the pairs with ground truth."""
    tot: Counter = Counter()
    cats: Counter = Counter()
    ids, dyn_ids = set(), set()
    max_speed = 0.0
    pairs = 0
    if scene.num_pairs == 0:
        scene.frame(0)  # still validate the only frame
        return None
    for pair in scene.pairs():
        f = pair.frame0
        if f.flow is None or pair.ego_motion is None:
            continue
        pairs += 1
        valid = f.valid_flow_mask()
        dyn = pair.dynamic_mask() & valid
        fg = f.category > 0 if f.category is not None else np.zeros(f.num_points, bool)
        tot["points"] += f.num_points
        tot["valid"] += int(valid.sum())
        tot["bs"] += int((valid & ~fg & ~dyn).sum())
        tot["bd"] += int((~fg & dyn).sum())
        tot["fs"] += int((valid & fg & ~dyn).sum())
        tot["fd"] += int((fg & dyn).sum())
        if f.category is not None:
            for c, n in zip(*np.unique(f.category[fg], return_counts=True), strict=True):
                cats[cat.name_of(int(c))] += int(n)
        if f.instance_id is not None:
            ids.update(np.unique(f.instance_id[f.instance_id > 0]).tolist())
            dyn_ids.update(np.unique(f.instance_id[dyn & (f.instance_id > 0)]).tolist())
        if valid.any():
            res = np.linalg.norm(f.flow - pair.ego_flow(), axis=1)[valid]
            max_speed = max(max_speed, float(res.max()) / max(pair.dt_s, 1e-9))
    if pairs == 0:
        return None
    return GTStats(
        pairs=pairs,
        points=tot["points"],
        valid=tot["valid"],
        background_static=tot["bs"],
        foreground_static=tot["fs"],
        foreground_dynamic=tot["fd"],
        background_dynamic=tot["bd"],
        instances=len(ids),
        dynamic_instances=len(dyn_ids),
        category_points=dict(cats.most_common()),
        max_speed_mps=max_speed,
    )
