"""`Frame` and `FramePair`: the typed containers every stage passes around.

Flow convention (AV2, OpenSceneFlow): ``pc0 + flow`` is where each point of t is at t+1,
in frame t+1's coordinates. ``ego_motion = inv(pose1) @ pose0`` maps frame t's
coordinates into frame t+1's, so the flow of a static point is
``transform(ego_motion, pc0) - pc0``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry import inv_se3, transform_points
from .validity import MAX_COORD_M

#: A point is dynamic when its residual flow is at least this speed (0.05 m per 0.1 s).
DYNAMIC_SPEED_MPS = 0.5

_PER_POINT = ("ground_mask", "intensity", "flow", "flow_valid", "category", "instance_id")


@dataclass(frozen=True)
class Frame:
    """One LiDAR sweep and what is known about it.

    Attributes:
        points: (N, 3) float32, in the ego frame.
        timestamp_ns: sweep time in nanoseconds.
        pose: (4, 4) float64 world<-ego, or None when the scene has no poses.
        ground_mask: (N,) bool, or None when unknown.
        intensity: (N,) float32, optional.
        sensor_pose: (4, 4) float64 ego<-lidar; its translation is the ray origin that
            ray casting (DUFOMap) needs. None means the lidar sits at the ego origin.
        flow: (N, 3) float32 ground-truth flow to the next frame, optional.
        flow_valid: (N,) bool, where ``flow`` is trustworthy.
        category: (N,) uint8 AV2 scene-flow category index, 0 = none.
        instance_id: (N,) int32, 0 = background.
    """

    points: np.ndarray
    timestamp_ns: int
    pose: np.ndarray | None = None
    ground_mask: np.ndarray | None = None
    intensity: np.ndarray | None = None
    sensor_pose: np.ndarray | None = None
    flow: np.ndarray | None = None
    flow_valid: np.ndarray | None = None
    category: np.ndarray | None = None
    instance_id: np.ndarray | None = None

    @property
    def num_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def has_flow(self) -> bool:
        return self.flow is not None

    @property
    def sensor_origin(self) -> np.ndarray:
        """(3,) float64 lidar origin in the ego frame."""
        return np.zeros(3) if self.sensor_pose is None else self.sensor_pose[:3, 3].copy()

    def validate(self, source: str, hint: str = "") -> Frame:
        """Check dtypes, shapes and finiteness; raise :class:`InputError` naming ``source``
        (``hint`` follows the message about invalid points)."""
        self._check_points(source)
        p = self.points
        if p.shape[0] == 0:
            raise InputError(source, "empty frame (0 points)")
        bad = ~np.isfinite(p).all(axis=1)
        if bad.any():
            raise InputError(source, f"{int(bad.sum())} points have NaN or Inf coordinates{hint}")
        far = np.abs(p).max(axis=1) > MAX_COORD_M
        if far.any():
            count = int(far.sum())
            raise InputError(
                source, f"{count} points lie beyond {MAX_COORD_M:g} m (corrupt coordinates?){hint}"
            )
        self.check_rows(source)
        if self.flow is not None:
            if not np.isfinite(self.flow[self.valid_flow_mask()]).all():
                raise InputError(source, "flow has NaN or Inf values at valid points")
        for name in ("pose", "sensor_pose"):
            T = getattr(self, name)
            if T is not None and (T.shape != (4, 4) or not np.isfinite(T).all()):
                raise InputError(source, f"{name} must be a finite (4, 4) matrix")
        return self

    def _check_points(self, source: str) -> None:
        p = self.points
        if p.ndim != 2 or p.shape[1] != 3:
            raise InputError(source, f"points must have shape (N, 3), got {p.shape}")

    def check_rows(self, source: str) -> Frame:
        """Check that ``points`` is (N, 3) and every per-point field has N rows (what
        :meth:`select` needs; :meth:`validate` checks the values too)."""
        self._check_points(source)
        n = self.points.shape[0]
        for name in _PER_POINT:
            a = getattr(self, name)
            if a is None:
                continue
            if a.ndim != (2 if name == "flow" else 1):
                want = "(N, 3)" if name == "flow" else "(N,)"
                raise InputError(source, f"'{name}' must have shape {want}, got {a.shape}")
            if a.shape[0] != n:
                raise InputError(source, f"'{name}' has {a.shape[0]} rows but there are {n} points")
        if self.flow is not None and self.flow.shape != (n, 3):
            raise InputError(source, f"flow must have shape ({n}, 3), got {self.flow.shape}")
        return self

    def valid_flow_mask(self) -> np.ndarray:
        """(N,) bool: points whose ground-truth flow is valid (all False without flow)."""
        if self.flow is None:
            return np.zeros(self.num_points, dtype=bool)
        if self.flow_valid is None:
            return np.ones(self.num_points, dtype=bool)
        return self.flow_valid.astype(bool)

    def select(self, mask: np.ndarray) -> Frame:
        """A frame with only the points where ``mask`` is True; per-frame fields kept."""
        changes = {"points": self.points[mask]}
        for name in _PER_POINT:
            a = getattr(self, name)
            if a is not None:
                changes[name] = a[mask]
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class FramePair:
    """Two consecutive frames and the ego motion between them.

    Attributes:
        frame0: the frame at t; its ground truth (if any) is the flow to ``frame1``.
        frame1: the frame at t+1.
        ego_motion: (4, 4) float64 mapping frame t's coordinates into frame t+1's,
            ``inv(pose1) @ pose0``; None when neither poses nor a stored ego motion exist
            (the coarse stage estimates it).
    """

    frame0: Frame
    frame1: Frame
    ego_motion: np.ndarray | None = None

    @staticmethod
    def from_frames(f0: Frame, f1: Frame, ego_motion: np.ndarray | None = None) -> FramePair:
        """Pair two frames; ego motion from the poses when not given explicitly."""
        if ego_motion is None and f0.pose is not None and f1.pose is not None:
            ego_motion = inv_se3(f1.pose) @ f0.pose
        return FramePair(f0, f1, ego_motion)

    @property
    def dt_s(self) -> float:
        """Time between the two sweeps in seconds."""
        return (self.frame1.timestamp_ns - self.frame0.timestamp_ns) * 1e-9

    def ego_flow(self) -> np.ndarray:
        """(N0, 3) flow every point of t would have if the world were static."""
        if self.ego_motion is None:
            raise ValueError("this pair has no ego motion (no poses and none estimated)")
        p = self.frame0.points
        return transform_points(self.ego_motion, p) - p

    def dynamic_mask(self, flow: np.ndarray | None = None, threshold_m: float | None = None):
        """(N0,) bool: ‖flow − ego flow‖ ≥ threshold.

        ``flow`` defaults to the ground truth. ``threshold_m`` defaults to 0.5 m/s times
        the pair's time gap (0.05 m at 10 Hz), so other frame rates are handled.
        """
        flow = self.frame0.flow if flow is None else flow
        if flow is None:
            raise ValueError("no flow given and the frame has no ground truth")
        if threshold_m is None:
            threshold_m = DYNAMIC_SPEED_MPS * self.dt_s
        residual = flow - self.ego_flow()
        return np.linalg.norm(residual, axis=1) >= threshold_m
