"""Argoverse 2 sensor-log reader and converter to the scene format.

Reads a log laid out as the AV2 sensor dataset ships it::

    LOG/sensors/lidar/<timestamp_ns>.feather   x, y, z (ego frame), intensity, ...
    LOG/city_SE3_egovehicle.feather            ego poses (qw qx qy qz tx_m ty_m tz_m)
    LOG/calibration/egovehicle_SE3_sensor.feather
    LOG/annotations.feather                    cuboids (optional: no ground truth)
    LOG/map/*_ground_height_surface____*.npy   ground-height raster (optional)
    LOG/map/*___img_Sim2_city.json

and writes ground truth computed as AV2 defines its scene-flow labels
(:mod:`semanticflow_core.data.av2_labels`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry import inv_se3, make_se3, quat_to_mat, transform_points
from .av2_labels import Cuboids, cuboid_flow_labels
from .feather import read_columns
from .frame import Frame
from .scene import SceneWriter

_POSE_COLS = ["qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m"]
_CUBOID_COLS = [
    "timestamp_ns",
    "track_uuid",
    "category",
    "length_m",
    "width_m",
    "height_m",
    *_POSE_COLS,
]
#: AV2 map API: a point within 0.3 m of the raster's ground height (or below it) is ground.
GROUND_HEIGHT_THRESHOLD_M = 0.3
#: The lidar whose origin stands for the sweep (the upper of AV2's two stacked sensors).
REFERENCE_LIDAR = "up_lidar"


@dataclass(frozen=True)
class GroundRaster:
    """AV2 ground-height raster: ``height[row, col]`` with a city -> image Sim(2)."""

    height: np.ndarray
    R: np.ndarray
    t: np.ndarray
    s: float

    def height_at(self, xy_city: np.ndarray) -> np.ndarray:
        """(N,) ground height at city (x, y); NaN outside the raster (as AV2 does)."""
        img = ((xy_city @ self.R.T + self.t) * self.s).astype(np.int64)
        out = np.full(len(xy_city), np.nan)
        h, w = self.height.shape
        ok = (img[:, 0] >= 0) & (img[:, 0] < w) & (img[:, 1] >= 0) & (img[:, 1] < h)
        out[ok] = self.height[img[ok, 1], img[ok, 0]]
        return out

    def ground_mask(self, points_city: np.ndarray) -> np.ndarray:
        """(N,) bool: near (≤ 0.3 m) or below the ground surface; False off the raster."""
        gh = self.height_at(points_city[:, :2])
        z = points_city[:, 2]
        with np.errstate(invalid="ignore"):
            return (np.abs(z - gh) <= GROUND_HEIGHT_THRESHOLD_M) | (z < gh)


@dataclass
class AV2Log:
    """An opened AV2 sensor log. Sweeps are read on demand."""

    root: Path
    timestamps: list[int]
    poses: dict[int, np.ndarray]
    sensor_pose: np.ndarray | None
    cuboids: dict[int, Cuboids] = field(default_factory=dict)
    raster: GroundRaster | None = None
    track_ids: dict[str, int] = field(default_factory=dict)

    @property
    def has_annotations(self) -> bool:
        return bool(self.cuboids)

    def sweep_path(self, ts: int) -> Path:
        return self.root / "sensors" / "lidar" / f"{ts}.feather"

    def read_sweep(self, ts: int) -> Frame:
        """The sweep at ``ts`` as a Frame with pose, ground (when mapped) and intensity."""
        path = self.sweep_path(ts)
        cols = read_columns(path, ["x", "y", "z"], optional=("intensity",))
        points = np.stack([cols["x"], cols["y"], cols["z"]], axis=1).astype(np.float32)
        if ts not in self.poses:
            raise InputError(self.root / "city_SE3_egovehicle.feather", f"no pose for sweep {ts}")
        pose = self.poses[ts]
        ground = None
        if self.raster is not None:
            ground = self.raster.ground_mask(
                points.astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]
            )
        intensity = cols.get("intensity")
        return Frame(
            points=points,
            timestamp_ns=ts,
            pose=pose,
            ground_mask=ground,
            intensity=None if intensity is None else intensity.astype(np.float32),
            sensor_pose=self.sensor_pose,
        ).validate(str(path))


def open_av2_log(root: str | Path) -> AV2Log:
    """Index an AV2 sensor log: sweep timestamps, poses, calibration, cuboids and map."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "no such log directory")
    lidar_dir = root / "sensors" / "lidar"
    if not lidar_dir.is_dir():
        raise InputError(root, "not an AV2 sensor log (no sensors/lidar/ folder)")
    stamps = []
    for p in lidar_dir.glob("*.feather"):
        if not p.stem.isdigit():
            raise InputError(p, "sweep file name is not a nanosecond timestamp")
        stamps.append(int(p.stem))
    if not stamps:
        raise InputError(lidar_dir, "no lidar sweeps (*.feather)")
    stamps.sort()

    pose_cols = read_columns(root / "city_SE3_egovehicle.feather", ["timestamp_ns", *_POSE_COLS])
    poses = _se3_rows(pose_cols, root / "city_SE3_egovehicle.feather")
    pose_by_ts = {int(t): poses[i] for i, t in enumerate(pose_cols["timestamp_ns"])}

    sensor_pose = None
    calib = root / "calibration" / "egovehicle_SE3_sensor.feather"
    if calib.exists():
        c = read_columns(calib, ["sensor_name", *_POSE_COLS])
        names = list(c["sensor_name"])
        if REFERENCE_LIDAR in names:
            sensor_pose = _se3_rows(c, calib)[names.index(REFERENCE_LIDAR)]

    log = AV2Log(
        root=root,
        timestamps=stamps,
        poses=pose_by_ts,
        sensor_pose=sensor_pose,
        raster=_read_raster(root / "map"),
    )
    ann = root / "annotations.feather"
    if ann.exists():
        a = read_columns(ann, _CUBOID_COLS)
        # Instance ids follow the sorted track uuids, so they do not depend on row order.
        log.track_ids = {u: i + 1 for i, u in enumerate(sorted(set(a["track_uuid"])))}
        T = _se3_rows(a, ann)
        for ts in np.unique(a["timestamp_ns"]):
            rows = np.flatnonzero(a["timestamp_ns"] == ts)
            log.cuboids[int(ts)] = Cuboids(
                track_ids=np.array([log.track_ids[u] for u in a["track_uuid"][rows]], np.int32),
                categories=tuple(a["category"][rows]),
                size=np.stack([a["length_m"][rows], a["width_m"][rows], a["height_m"][rows]], 1),
                ego_SE3_obj=T[rows],
            )
    return log


def convert_av2(
    root: str | Path,
    out: str | Path,
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Convert an AV2 sensor log into a scene file; returns the number of frames written.

    Ground truth goes on every frame whose sweep and the next one both have cuboids.
    """
    log = open_av2_log(root)
    attrs = {"source": "argoverse2", "log_id": log.root.name, "has_gt": log.has_annotations}
    with SceneWriter(out, attrs=attrs) as w:
        nxt = log.read_sweep(log.timestamps[0])
        for i, ts in enumerate(log.timestamps):
            cur = nxt
            ego_motion = None
            if i + 1 < len(log.timestamps):
                nxt = log.read_sweep(log.timestamps[i + 1])
                assert nxt.pose is not None and cur.pose is not None  # AV2 sweeps have poses
                ego_motion = inv_se3(nxt.pose) @ cur.pose
                if ts in log.cuboids and nxt.timestamp_ns in log.cuboids:
                    labels = cuboid_flow_labels(
                        cur.points, ego_motion, log.cuboids[ts], log.cuboids[nxt.timestamp_ns]
                    )
                    cur = labels.attach(cur)
            w.add(cur, ego_motion=ego_motion)
            if progress:
                progress(i + 1, len(log.timestamps))
        return w.count


def _se3_rows(cols: dict, path: Path) -> np.ndarray:
    """(K, 4, 4) float64 transforms from quaternion and translation columns of ``path``;
    a row that is not a rotation and a finite translation is refused."""
    try:
        q = np.stack([cols["qw"], cols["qx"], cols["qy"], cols["qz"]], axis=1).astype(np.float64)
        t = np.stack([cols["tx_m"], cols["ty_m"], cols["tz_m"]], axis=1).astype(np.float64)
    except (TypeError, ValueError):
        raise InputError(path, "pose columns (qw ... tz_m) that are not numbers") from None
    norm = np.linalg.norm(q, axis=1)
    bad = ~(np.isfinite(norm) & (norm > 1e-6) & np.isfinite(t).all(axis=1))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(path, f"row {k}: not a unit quaternion and a finite translation")
    R = quat_to_mat(q)
    return (
        np.stack([make_se3(R[i], t[i]) for i in range(len(q))]) if len(q) else np.zeros((0, 4, 4))
    )


def _read_raster(map_dir: Path) -> GroundRaster | None:
    arrays = sorted(map_dir.glob("*_ground_height_surface____*.npy")) if map_dir.is_dir() else []
    sims = sorted(map_dir.glob("*___img_Sim2_city.json")) if map_dir.is_dir() else []
    if not arrays or not sims:
        return None
    try:
        height = np.load(arrays[0]).astype(np.float64)
    except (ValueError, OSError) as e:
        raise InputError(arrays[0], f"not a readable .npy raster ({e})") from None
    try:
        sim = json.loads(sims[0].read_text())
        R = np.asarray(sim["R"], dtype=np.float64).reshape(2, 2)
        t = np.asarray(sim["t"], dtype=np.float64).reshape(2)
        s = float(sim["s"])
    except (ValueError, KeyError) as e:
        raise InputError(sims[0], f"not a Sim(2) json with R, t, s ({e})") from None
    return GroundRaster(height=height, R=R, t=t, s=s)


__all__ = ["AV2Log", "GroundRaster", "convert_av2", "open_av2_log", "transform_points"]
