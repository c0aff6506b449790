"""A user's own sweeps into a scene file: ``semanticflow convert points DIR OUT.h5``.

The folder holds one file per sweep, all of one kind, in name order (numbers in names
sort as numbers: ``scan_2`` before ``scan_10``):

* ``.pcd`` (ascii, binary or binary_compressed) and ``.ply``, read with Open3D's tensor
  reader, which keeps an ``intensity`` field (or ``reflectance``, ``remission``, ``i``);
* ``.npy``: an (N, C) array (columns named by :attr:`PointsConfig.columns`) or a
  structured array with fields ``x``, ``y``, ``z`` [, ``intensity``];
* ``.npz``: arrays ``x``, ``y``, ``z`` [, ``intensity``], or one ``points`` array (N, C);
* ``.bin``: float32 rows of :attr:`PointsConfig.bin_columns` values (KITTI's x, y, z,
  reflectance by default).

The scene's conventions are the project's (DESIGN.md): points in the ego frame, whose
origin lies on the ground under the sensor with x forward; ``pose`` world<-ego;
``sensor_pose`` ego<-lidar; timestamps in nanoseconds. Points given in the sensor frame
are moved into the ego frame by the sensor placement (``--sensor-height`` lifts it as the
KITTI converter does, ``--extrinsic`` gives ego<-sensor outright), and their poses
(world<-sensor) become world<-ego. Without a pose file the scene has no poses, which is
valid: the coarse stage estimates ego motion.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import Config, param
from ..errors import InputError
from ..geometry import inv_se3, make_se3, transform_points
from .frame import Frame
from .poses import POSE_FORMATS, TIMESTAMP_UNITS, PoseFile, read_extrinsic, read_pose_file
from .poses import read_timestamps as read_timestamp_file
from .scene import SceneWriter
from .validity import MAX_COORD_M, valid_points

SWEEP_EXTS = (".pcd", ".ply", ".npy", ".npz", ".bin")
#: Field names taken as the intensity, first found wins.
INTENSITY_NAMES = ("intensity", "reflectance", "remission", "i")
#: The model was trained on 10 Hz sweeps: a median interval outside this warns.
INTERVAL_OK_S = (0.05, 0.2)
FRAMES = ("sensor", "ego")


@dataclass(frozen=True)
class PointsConfig(Config):
    """How to read a folder of sweeps (the flags of ``convert points``)."""

    columns: tuple[str, ...] = param(
        (),
        "names of the columns of .npy arrays, .npz 'points' arrays and .bin rows: x, y "
        "and z are required, intensity is kept, other names are ignored; empty: x,y,z "
        "(3 columns) or x,y,z,intensity (4; .bin: the first four)",
    )
    bin_columns: int = param(4, "float32 values per point of .bin sweeps", lo=3, hi=64)
    pose_format: str = param(
        "auto",
        "layout of the pose file: kitti (12 numbers a line), 4x4 (16), tum (timestamp tx "
        "ty tz qx qy qz qw); auto tells them apart by the count",
        choices=POSE_FORMATS,
    )
    timestamp_unit: str = param(
        "s", "unit of the timestamps file: s (seconds) or ns", choices=TIMESTAMP_UNITS
    )
    rate_hz: float = param(
        10.0,
        "sweeps per second, the timestamps (from 0) when no file gives them",
        lo=0.0,
        lo_open=True,
        hi=10_000.0,
    )
    sensor_height_m: float | None = param(
        None,
        "the sensor's height above the ground: the ego origin is on the ground below it "
        "(None: at the sensor, or where the extrinsic says)",
        lo=0.0,
        hi=100.0,
    )
    frame: str = param(
        "sensor",
        "the frame of the sweeps' points and of the poses: sensor (poses world<-sensor) "
        "or ego (already in the ego frame, poses world<-ego)",
        choices=FRAMES,
    )
    ego_box: tuple[float, float, float, float] | None = param(
        None,
        "(xmin, xmax, ymin, ymax) in the ego frame (m): points inside it, at any height, "
        "are dropped (the car's own returns)",
    )
    drop_invalid: bool = param(
        False, "drop NaN, Inf and far (corrupt) points instead of refusing the sweep"
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        cols = [c for c in self.columns if c not in ("", "_")]
        if self.columns:
            missing = [c for c in ("x", "y", "z") if c not in self.columns]
            if missing:
                raise InputError("--columns", f"must name x, y and z; {','.join(missing)} missing")
            if len(set(cols)) < len(cols):
                raise InputError("--columns", f"names a column twice: {','.join(self.columns)}")
        if self.ego_box is not None:
            b = self.ego_box
            if len(b) != 4 or not all(isinstance(v, int | float) for v in b):
                raise InputError("--ego-box", f"must be 4 numbers XMIN,XMAX,YMIN,YMAX, got {b}")
            if not np.isfinite(b).all() or not (b[0] < b[1] and b[2] < b[3]):
                raise InputError(
                    "--ego-box", f"must be finite with XMIN < XMAX and YMIN < YMAX, got {b}"
                )


@dataclass(frozen=True)
class Sweep:
    """One sweep as its file holds it.

    Attributes:
        path: the file.
        points: (N, 3) float32 in the file's frame (sensor or ego, :attr:`PointsConfig.frame`).
        intensity: (N,) float32, or None when the file has none.
        invalid: points dropped as NaN, Inf or corrupt (only with ``drop_invalid``).
    """

    path: Path
    points: np.ndarray
    intensity: np.ndarray | None
    invalid: int = 0


@dataclass(frozen=True)
class PointsReport:
    """What :func:`convert_points` wrote.

    Attributes:
        out: the scene file.
        frames: sweeps written.
        points: points written (after the drops).
        box_dropped: points dropped inside the ego box.
        invalid_dropped: file name -> invalid points dropped, for sweeps that lost any.
        pose_format: the pose file's layout, or None without poses.
        timestamps_from: ``file``, ``tum`` or ``rate``.
        median_interval_s: median time between sweeps (nan for one sweep).
        sensor_pose: (4, 4) ego<-lidar written with every frame.
    """

    out: Path
    frames: int
    points: int
    box_dropped: int
    invalid_dropped: dict[str, int]
    pose_format: str | None
    timestamps_from: str
    median_interval_s: float
    sensor_pose: np.ndarray


def natural_key(name: str) -> tuple:
    """Sort key that orders the numbers in names by value (``a2`` before ``a10``)."""
    return tuple((0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", name))


def list_sweeps(folder: str | Path) -> list[Path]:
    """The sweep files of ``folder``, in natural name order; other files are ignored,
    mixed sweep kinds refused."""
    folder = Path(folder)
    if not folder.exists():
        raise InputError(folder, "no such folder")
    if not folder.is_dir():
        raise InputError(folder, "not a folder (give the folder of sweep files)")
    files = [
        p
        for p in folder.iterdir()
        if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in SWEEP_EXTS
    ]
    if not files:
        raise InputError(folder, f"no sweep files ({', '.join(SWEEP_EXTS)}) in this folder")
    kinds = sorted({p.suffix.lower() for p in files})
    if len(kinds) > 1:
        counts = ", ".join(f"{sum(p.suffix.lower() == k for p in files)} {k}" for k in kinds)
        raise InputError(folder, f"mixed sweep kinds ({counts}): keep one kind per folder")
    return sorted(files, key=lambda p: natural_key(p.name))


def read_pose_folder(folder: Path, sweeps: list[Path], fmt: str = "auto") -> PoseFile:
    """One pose file per sweep (a common export): each file of ``folder`` holds one pose
    in any layout :func:`~.poses.read_pose_file` reads. Matched to the sweeps by name
    when every sweep has a pose file of its stem, else by natural order (``2`` before
    ``10``, never a shell's ``10`` before ``2``), the counts equal."""
    files = sorted(
        (p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")),
        key=lambda p: natural_key(p.name),
    )
    by_stem = {p.stem: p for p in files}
    if all(sw.stem in by_stem for sw in sweeps):
        files = [by_stem[sw.stem] for sw in sweeps]
    elif len(files) != len(sweeps):
        raise InputError(
            folder,
            f"{len(files)} pose files for {len(sweeps)} sweeps in {sweeps[0].parent} "
            "(one pose file per sweep, matched by name or in natural order)",
        )
    read = [read_pose_file(p, fmt) for p in files]
    for p, pf in zip(files, read, strict=True):
        if len(pf) != 1:
            raise InputError(p, f"{len(pf)} poses in one file of a pose folder (one per file)")
    if len({pf.format for pf in read}) > 1:
        raise InputError(folder, "the pose files mix layouts: keep one")
    stamps = [pf.timestamps_ns for pf in read if pf.timestamps_ns is not None]
    return PoseFile(
        np.stack([pf.poses[0] for pf in read]),
        read[0].format,
        np.concatenate(stamps) if len(stamps) == len(read) else None,  # TUM lines: their times
    )


def read_poses(path: Path, sweeps: list[Path], fmt: str = "auto") -> PoseFile:
    """``--poses``: a pose file with one pose per sweep, or a folder of one file each."""
    path = Path(path)
    pose_file = read_pose_folder(path, sweeps, fmt) if path.is_dir() else read_pose_file(path, fmt)
    if len(pose_file) != len(sweeps):
        raise InputError(
            path, f"{len(pose_file)} poses for {len(sweeps)} sweeps in {sweeps[0].parent}"
        )
    return pose_file


def _short(e: BaseException) -> str:
    s = str(e).splitlines()[0][:120] if str(e) else ""
    return s or type(e).__name__


def _read_open3d(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    import open3d as o3d

    kind = path.suffix.lower()[1:].upper()
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        pc = o3d.t.io.read_point_cloud(path, remove_nan_points=False)
    if "positions" not in pc.point or len(pc.point.positions) == 0:
        raise InputError(
            path,
            f"not a readable {kind} point cloud "
            "(corrupt, truncated or empty: Open3D read no points)",
        )
    pts = pc.point.positions.numpy()
    inten = None
    for name in INTENSITY_NAMES:
        if name in pc.point:
            a = pc.point[name].numpy()
            if a.ndim == 1 or a.shape[1] == 1:
                inten = a.reshape(-1)
                break
    return pts, inten


def _named(path: Path, a: np.ndarray, cfg: PointsConfig, default: tuple[str, ...] | None):
    """x, y, z (N, 3) and intensity of an (N, C) array with named columns."""
    if a.ndim != 2:
        raise InputError(path, f"an array of shape {a.shape}, not (N, C) points")
    c = a.shape[1]
    names = cfg.columns or default
    if names is None:
        raise InputError(path, f"{c} columns: name them with --columns (e.g. x,y,z,intensity,ring)")
    if len(names) != c:
        raise InputError(path, f"{c} columns, but --columns names {len(names)}")
    if c < 3:
        raise InputError(path, f"{c} columns; x, y and z need 3")
    pts = a[:, [names.index(k) for k in ("x", "y", "z")]]
    inten = next((a[:, names.index(k)] for k in INTENSITY_NAMES if k in names), None)
    return pts, inten


def _by_count(c: int) -> tuple[str, ...] | None:
    return {3: ("x", "y", "z"), 4: ("x", "y", "z", "intensity")}.get(c)


def _numbers(path: Path, a: np.ndarray, what: str = "array") -> np.ndarray:
    if a.dtype.kind not in "fiu":
        raise InputError(path, f"its {what} holds {a.dtype} values, not numbers")
    return a


def _read_npy(path: Path, cfg: PointsConfig):
    try:
        a = np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001 - any failure is a corrupt file
        raise InputError(path, f"not a readable .npy array ({_short(e)})") from None
    if not isinstance(a, np.ndarray):
        raise InputError(path, "not a .npy array")
    if a.dtype.names:
        return _fields(path, {k: a[k] for k in a.dtype.names}, "fields")
    a = _numbers(path, a)
    return _named(path, a, cfg, _by_count(a.shape[1]) if a.ndim == 2 else None)


def _fields(path: Path, arrays: dict[str, np.ndarray], what: str):
    missing = [k for k in ("x", "y", "z") if k not in arrays]
    if missing:
        have = ", ".join(sorted(arrays)) or "none"
        raise InputError(
            path, f"no 'points' array and no {', '.join(missing)} {what} (it has: {have})"
        )
    cols = {k: _numbers(path, np.asarray(v), f"'{k}'").reshape(-1) for k, v in arrays.items()
            if k in ("x", "y", "z", *INTENSITY_NAMES)}  # fmt: skip
    sizes = {k: len(v) for k, v in cols.items()}
    if len(set(sizes.values())) > 1:
        raise InputError(path, "its arrays differ in length: " + ", ".join(
            f"{k} {n}" for k, n in sizes.items()))  # fmt: skip
    pts = np.stack([cols["x"], cols["y"], cols["z"]], axis=1)
    inten = next((cols[k] for k in INTENSITY_NAMES if k in cols), None)
    return pts, inten


def _read_npz(path: Path, cfg: PointsConfig):
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - any failure is a corrupt file
        raise InputError(path, f"not a readable .npz archive ({_short(e)})") from None
    if "points" in arrays:
        a = _numbers(path, arrays["points"], "'points' array")
        pts, inten = _named(path, a, cfg, _by_count(a.shape[1]) if a.ndim == 2 else None)
        if inten is None:
            inten = next((arrays[k].reshape(-1) for k in INTENSITY_NAMES if k in arrays), None)
            if inten is not None and len(inten) != len(pts):
                raise InputError(path, f"{len(inten)} intensities for {len(pts)} points")
        return pts, inten
    return _fields(path, arrays, "arrays")


def _read_bin(path: Path, cfg: PointsConfig):
    raw = path.read_bytes()
    c = cfg.bin_columns
    if len(raw) % (4 * c):
        raise InputError(
            path, f"{len(raw)} bytes is not whole points of {c} float32 (--bin-columns {c})"
        )
    if cfg.columns and len(cfg.columns) != c:
        raise InputError("--columns", f"names {len(cfg.columns)} columns, --bin-columns is {c}")
    a = np.frombuffer(raw, np.float32).reshape(-1, c)
    default = ("x", "y", "z", "intensity")[:c] + ("",) * max(c - 4, 0)
    return _named(path, a, cfg, default)


_READERS = {".npy": _read_npy, ".npz": _read_npz, ".bin": _read_bin}


def read_sweep(path: str | Path, cfg: PointsConfig = PointsConfig()) -> Sweep:
    """One sweep file as (N, 3) float32 points and its intensity, checked: not empty, no
    NaN, Inf or corrupt coordinates (dropped with ``cfg.drop_invalid``)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in SWEEP_EXTS:
        raise InputError(path, f"not a sweep file ({', '.join(SWEEP_EXTS)})")
    if ext in (".pcd", ".ply"):
        pts, inten = _read_open3d(path)
    else:
        pts, inten = _READERS[ext](path, cfg)
    if len(pts) == 0:
        raise InputError(path, "an empty sweep (0 points)")
    pts64 = np.asarray(pts, dtype=np.float64)
    ok = valid_points(pts64)
    if inten is not None:
        inten = np.asarray(inten, dtype=np.float64)
        ok &= np.isfinite(inten)
    bad = int((~ok).sum())
    if bad and not cfg.drop_invalid:
        raise InputError(
            path,
            f"{bad} points have NaN, Inf or coordinates beyond {MAX_COORD_M:g} m "
            "(--drop-invalid drops them)",
        )
    if bad:
        if bad == len(ok):
            raise InputError(path, "every point is invalid (NaN, Inf or corrupt)")
        pts64 = pts64[ok]
        inten = None if inten is None else inten[ok]
    return Sweep(
        path,
        pts64.astype(np.float32),
        None if inten is None else inten.astype(np.float32),
        bad,
    )


def sensor_placement(cfg: PointsConfig, extrinsic: str | Path | None = None) -> np.ndarray:
    """(4, 4) ego<-lidar: the extrinsic file's, the sensor ``sensor_height_m`` above an
    ego origin on the ground, or the identity (the ego frame is the sensor's)."""
    if extrinsic is not None and cfg.sensor_height_m is not None:
        raise InputError("--extrinsic", "give --extrinsic or --sensor-height, not both")
    if extrinsic is not None:
        return read_extrinsic(extrinsic)
    h = cfg.sensor_height_m or 0.0
    return make_se3(np.eye(3), np.array([0.0, 0.0, h]))


def in_box(points: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    """(N,) bool: points whose x, y lie in ``box`` (xmin, xmax, ymin, ymax), edges included."""
    x, y = points[:, 0], points[:, 1]
    return (x >= box[0]) & (x <= box[1]) & (y >= box[2]) & (y <= box[3])


def frame_timestamps(
    n: int,
    cfg: PointsConfig,
    timestamps: str | Path | None = None,
    pose_file: PoseFile | None = None,
    folder: str | Path = "",
) -> tuple[np.ndarray, str]:
    """(n,) int64 nanoseconds and where they came from (``file``, ``tum``, ``rate``)."""
    if timestamps is not None:
        ts = read_timestamp_file(timestamps, cfg.timestamp_unit)
        if len(ts) != n:
            raise InputError(timestamps, f"{len(ts)} timestamps for {n} sweeps in {folder}")
        return ts, "file"
    if pose_file is not None and pose_file.timestamps_ns is not None:
        return pose_file.timestamps_ns, "tum"
    return np.round(np.arange(n) * (1e9 / cfg.rate_hz)).astype(np.int64), "rate"


def convert_points(
    folder: str | Path,
    out: str | Path,
    cfg: PointsConfig = PointsConfig(),
    poses: str | Path | None = None,
    timestamps: str | Path | None = None,
    extrinsic: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> PointsReport:
    """Convert the folder's sweeps into a scene file (written atomically: a failure
    leaves nothing). Warns (``warnings.warn``) when the median sweep interval is outside
    :data:`INTERVAL_OK_S`, when invalid points were dropped, and when the written scene's
    conventions look wrong (:mod:`.conventions`: speed, direction, ground height)."""
    from ..atomic import check_output_file

    folder, out = Path(folder), Path(out)
    check_output_file(out)
    sweeps = list_sweeps(folder)
    n = len(sweeps)
    pose_file = None
    if poses is not None:
        pose_file = read_poses(Path(poses), sweeps, cfg.pose_format)
    stamps, stamps_from = frame_timestamps(n, cfg, timestamps, pose_file, folder)
    X = sensor_placement(cfg, extrinsic)  # ego <- sensor
    X_inv = inv_se3(X)
    median = float(np.median(np.diff(stamps))) / 1e9 if n > 1 else float("nan")
    if n > 1 and not INTERVAL_OK_S[0] <= median <= INTERVAL_OK_S[1]:
        warnings.warn(
            f"{folder}: the median sweep interval is {median:.3g} s ({1 / median:.3g} Hz), "
            "far from 0.1 s: the model was trained on 10 Hz sweeps",
            stacklevel=2,
        )
    attrs = {
        "source": "points",
        "folder": folder.name,
        "sweep_format": sweeps[0].suffix.lower()[1:],
        "has_gt": False,
        "pose_format": pose_file.format if pose_file else "none",
        "timestamps_from": stamps_from,
        "config": cfg.to_dict(),
    }
    box_dropped, total = 0, 0
    invalid: dict[str, int] = {}
    with SceneWriter(out, attrs=attrs) as w:
        for k, path in enumerate(sweeps):
            sw = read_sweep(path, cfg)
            if sw.invalid:
                invalid[path.name] = sw.invalid
            pts, inten = sw.points, sw.intensity
            if cfg.frame == "sensor" and not np.array_equal(X, np.eye(4)):
                pts = transform_points(X, pts)
            if cfg.ego_box is not None:
                inside = in_box(pts, cfg.ego_box)
                if inside.all():
                    raise InputError(path, f"every point lies inside --ego-box {cfg.ego_box}")
                box_dropped += int(inside.sum())
                pts = pts[~inside]
                inten = None if inten is None else inten[~inside]
            pose = None
            if pose_file is not None:
                P = pose_file.poses[k]
                pose = P @ X_inv if cfg.frame == "sensor" else P.copy()
            w.add(
                Frame(
                    points=np.ascontiguousarray(pts, dtype=np.float32),
                    timestamp_ns=int(stamps[k]),
                    pose=pose,
                    intensity=inten,
                    sensor_pose=X,
                )
            )
            total += len(pts)
            if progress:
                progress(k + 1, n)
        w.set_attr("box_dropped", box_dropped)
    from .conventions import scene_conventions
    from .scene import Scene

    with Scene(out) as scene:  # what the written scene's poses and ground say
        for line in scene_conventions(scene):
            warnings.warn(f"{out}: {line}", stacklevel=2)
    if invalid:
        parts = ", ".join(f"{v} in {k}" for k, v in invalid.items())
        warnings.warn(
            f"{folder}: dropped {sum(invalid.values())} invalid points (NaN, Inf or beyond "
            f"{MAX_COORD_M:g} m): {parts}",
            stacklevel=2,
        )
    return PointsReport(
        out=out,
        frames=n,
        points=total,
        box_dropped=box_dropped,
        invalid_dropped=invalid,
        pose_format=pose_file.format if pose_file else None,
        timestamps_from=stamps_from,
        median_interval_s=median,
        sensor_pose=X,
    )
