"""KITTI odometry reader and converter to the scene format.

Reads a sequence as KITTI lays it out::

    SEQ/velodyne/NNNNNN.bin     float32 x, y, z, reflectance per point (Velodyne frame)
    SEQ/calib.txt               its ``Tr`` line: Velodyne -> cam0 (3 x 4, row-major)
    SEQ/times.txt               seconds per sweep (optional: 0.1036 s steps without it)
    SEQ/../../poses/SEQ.txt     cam0 poses in cam0 of frame 0 (3 x 4 per line)

The LiDAR pose of sweep i is ``Tr⁻¹ · P_i · Tr``. The scene's ego frame is the Velodyne's
moved down onto the ground (the HDL-64E sits 1.73 m up on KITTI's car), so heights mean
what they mean in simulated and Argoverse 2 scenes, and the sensor pose is that offset.
KITTI odometry has no flow or box labels: the scene has poses and no ground truth.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry import inv_se3, make_se3
from .frame import Frame
from .scene import SceneWriter
from .scene_range import parse_frames
from .validity import MAX_COORD_M, valid_points

#: Height of KITTI's Velodyne above the ground (the dataset's setup sheet).
LIDAR_HEIGHT_M = 1.73
#: KITTI's sweep spacing where ``times.txt`` is absent (its mean is about 0.1036 s).
DEFAULT_DT_NS = 103_600_000


def _rows_3x4(path: Path, text: str) -> np.ndarray:
    """(K, 4, 4) transforms from lines of 12 numbers."""
    try:
        rows = [list(map(float, ln.split())) for ln in text.splitlines() if ln.strip()]
    except ValueError:
        raise InputError(path, "not 12 numbers per line (a KITTI 3 x 4 matrix)") from None
    if any(len(r) != 12 for r in rows):
        raise InputError(path, "not 12 numbers per line (a KITTI 3 x 4 matrix)")
    if not np.isfinite(np.asarray(rows, dtype=np.float64)).all():
        raise InputError(path, "holds NaN or Inf (a KITTI 3 x 4 matrix needs finite numbers)")
    out = np.tile(np.eye(4), (len(rows), 1, 1))
    if rows:
        out[:, :3, :] = np.asarray(rows).reshape(-1, 3, 4)
    return out


def read_calib(path: str | Path) -> np.ndarray:
    """(4, 4) Velodyne -> cam0 from ``calib.txt``'s ``Tr`` (or ``Tr_velo_to_cam``) line."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no calib.txt (give --calib)")
    for line in path.read_text(errors="replace").splitlines():
        key, _, rest = line.partition(":")
        if key.strip() in ("Tr", "Tr_velo_to_cam"):
            rows = _rows_3x4(path, rest)
            if len(rows) != 1:  # "Tr:" with nothing after it
                raise InputError(path, "its Tr line is not 12 numbers (a KITTI 3 x 4 matrix)")
            return rows[0]
    raise InputError(path, "has no Tr line (the Velodyne -> cam0 transform)")


def read_poses(path: str | Path) -> np.ndarray:
    """(K, 4, 4) cam0 poses from a KITTI ``poses/NN.txt``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no poses file (give --poses)")
    return _rows_3x4(path, path.read_text(errors="replace"))


def read_sweep(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) float32 points and (N,) float32 reflectance of one ``.bin`` sweep."""
    raw = path.read_bytes()
    if len(raw) % 16:
        raise InputError(path, f"{len(raw)} bytes is not a whole number of 16-byte points")
    if not raw:
        raise InputError(path, "an empty sweep (0 bytes)")
    a = np.frombuffer(raw, np.float32).reshape(-1, 4)
    if not np.isfinite(a).all():
        raise InputError(path, f"{int((~np.isfinite(a).all(1)).sum())} points are not finite")
    far = ~valid_points(a[:, :3])  # found here, the error names the sweep, not the output
    if far.any():
        raise InputError(path, f"{int(far.sum())} points lie beyond {MAX_COORD_M:g} m")
    return a[:, :3].copy(), a[:, 3].copy()


def convert_kitti(
    seq_dir: str | Path,
    out: str | Path,
    poses: str | Path | None = None,
    calib: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    frames: str | None = None,
) -> int:
    """Convert a KITTI odometry sequence into a scene file; returns frames written.
    ``frames`` (``A:B``, slice semantics over the sorted sweeps) converts a stretch only,
    e.g. a training part and a held-out part of one sequence."""
    seq = Path(seq_dir)
    if not seq.exists():
        raise InputError(seq, "no such folder")
    if not seq.is_dir():
        raise InputError(seq, "not a folder (give the sequence folder, with velodyne/)")
    bins = sorted((seq / "velodyne").glob("*.bin"))
    if not bins:
        raise InputError(seq, "no velodyne/*.bin sweeps (not a KITTI odometry sequence)")
    bins = [bins[i] for i in parse_frames(frames, len(bins))]
    Tr = read_calib(calib or seq / "calib.txt")
    cam = read_poses(poses or seq.parent.parent / "poses" / f"{seq.name}.txt")
    index = [int(b.stem) for b in bins] if all(b.stem.isdigit() for b in bins) else None
    if index is None:
        raise InputError(bins[0].parent, "sweep names are not frame numbers (000000.bin)")
    if max(index) >= len(cam):
        raise InputError(
            poses or seq.parent.parent / "poses" / f"{seq.name}.txt",
            f"{len(cam)} poses for sweeps up to frame {max(index)}",
        )
    times = seq / "times.txt"
    if times.is_file():
        try:
            sec = np.loadtxt(times, ndmin=1, dtype=np.float64)
        except ValueError:
            raise InputError(times, "not one number (seconds) per line") from None
        if sec.ndim != 1 or not np.isfinite(sec).all():
            raise InputError(times, "not one finite number (seconds) per line")
        if len(sec) <= max(index):
            raise InputError(times, f"{len(sec)} times for sweeps up to frame {max(index)}")
        stamps = [round(float(sec[i]) * 1e9) for i in index]
        back = [k for k in range(1, len(stamps)) if stamps[k] <= stamps[k - 1]]
        if back:
            raise InputError(times, f"the time of sweep {index[back[0]]} is not after the last")
    else:
        stamps = [i * DEFAULT_DT_NS for i in index]
    lift = make_se3(np.eye(3), np.array([0.0, 0.0, LIDAR_HEIGHT_M]))  # ego <- lidar
    Tr_inv = inv_se3(Tr)
    attrs = {"source": "kitti-odometry", "sequence": seq.name, "has_gt": False}
    with SceneWriter(out, attrs=attrs) as w:
        for k, (b, i) in enumerate(zip(bins, index, strict=True)):
            pts, refl = read_sweep(b)
            lidar_pose = Tr_inv @ cam[i] @ Tr  # world (cam0 of frame 0) <- lidar
            w.add(
                Frame(
                    points=(pts + lift[:3, 3]).astype(np.float32),
                    timestamp_ns=int(stamps[k]),
                    pose=lidar_pose @ inv_se3(lift),
                    intensity=np.clip(refl * 255.0, 0, 255).astype(np.float32),
                    sensor_pose=lift,
                )
            )
            if progress:
                progress(k + 1, len(bins))
        return w.count
