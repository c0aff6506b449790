"""Pose, timestamp and extrinsic files that come with a user's own sweeps.

Pose files hold one pose per sweep, row k for sweep k, in one of three layouts:

* ``kitti``: 12 numbers per line, a 3 x 4 matrix row-major (KITTI odometry's poses);
* ``4x4``: 16 numbers per line, a 4 x 4 matrix row-major, or blocks of four lines of
  four numbers each;
* ``tum``: ``timestamp tx ty tz qx qy qz qw`` (TUM RGB-D / evo), the timestamp in
  seconds and the quaternion scalar-last.

``auto`` tells them apart by the count of numbers per line. Blank lines and lines that
start with ``#`` are skipped; commas count as spaces. Every pose must be a finite rigid
transform. Times are converted to integer nanoseconds exactly (decimal arithmetic, no
float rounding of epoch seconds).
"""

from __future__ import annotations

from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry import quat_to_mat

POSE_FORMATS = ("auto", "kitti", "4x4", "tum")
TIMESTAMP_UNITS = ("s", "ns")
_COUNTS = {12: "kitti", 16: "4x4", 8: "tum"}
#: Rotation blocks further than this from orthonormal are not rotations.
_ORTHO_TOL = 1e-3
#: Seconds beyond this (year 5138) are nanoseconds read as seconds.
_MAX_SECONDS = 1e11


@dataclass(frozen=True)
class PoseFile:
    """A parsed pose file.

    Attributes:
        poses: (K, 4, 4) float64, in the file's own frame convention.
        format: the layout read (``kitti``, ``4x4`` or ``tum``), resolved from ``auto``.
        timestamps_ns: (K,) int64 nanoseconds (TUM only), else None.
    """

    poses: np.ndarray
    format: str
    timestamps_ns: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.poses)


def _lines(path: Path) -> list[tuple[int, list[str]]]:
    """(line number, fields) of the file's content lines."""
    if not path.exists():
        raise InputError(path, "no such file")
    if not path.is_file():
        raise InputError(path, "not a file")
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise InputError(path, "not a text file") from None
    out = []
    for no, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if s and not s.startswith("#"):
            out.append((no, s.replace(",", " ").split()))
    if not out:
        raise InputError(path, "is empty (no numbers)")
    return out


def _floats(path: Path, no: int, fields: list[str]) -> list[float]:
    try:
        vals = [float(v) for v in fields]
    except ValueError:
        raise InputError(path, f"line {no} is not numbers: {' '.join(fields)[:60]!r}") from None
    if not np.isfinite(vals).all():
        raise InputError(path, f"line {no} holds NaN or Inf")
    return vals


def _check_rigid(path: Path, T: np.ndarray, lines: list[int], what: str = "pose") -> None:
    for k, M in enumerate(T):
        R = M[:3, :3]
        bad = np.abs(R.T @ R - np.eye(3)).max() > _ORTHO_TOL or np.linalg.det(R) < 0
        if bad or np.abs(M[3] - [0, 0, 0, 1]).max() > 1e-9:
            name = f"line {lines[k]}: pose {k}" if what == "pose" else what
            raise InputError(path, f"{name} is not a rigid transform (rotation and shift)")


def read_pose_file(path: str | Path, fmt: str = "auto") -> PoseFile:
    """Read a pose file in ``fmt`` (one of :data:`POSE_FORMATS`)."""
    path = Path(path)
    if fmt not in POSE_FORMATS:
        raise InputError("--pose-format", f"must be one of {', '.join(POSE_FORMATS)}, got {fmt!r}")
    rows = _lines(path)
    counts = sorted({len(f) for _, f in rows})
    if fmt == "auto":
        if counts == [4] and len(rows) % 4 == 0:
            fmt = "4x4"
        elif len(counts) == 1 and counts[0] in _COUNTS:
            fmt = _COUNTS[counts[0]]
        else:
            got = " or ".join(map(str, counts))
            raise InputError(
                path,
                f"{got} numbers per line: expected 12 (KITTI 3 x 4), 16 (4 x 4) or 8 "
                "(TUM: timestamp tx ty tz qx qy qz qw)",
            )
    if fmt == "4x4" and counts == [4]:  # blocks of four lines
        if len(rows) % 4:
            raise InputError(path, f"{len(rows)} lines of 4 numbers is not whole 4 x 4 blocks")
        vals = [v for no, f in rows for v in _floats(path, no, f)]
        T = np.asarray(vals, dtype=np.float64).reshape(-1, 4, 4)
        _check_rigid(path, T, [rows[4 * k][0] for k in range(len(T))])
        return PoseFile(T, "4x4")
    want = {"kitti": 12, "4x4": 16, "tum": 8}[fmt]
    for no, f in rows:
        if len(f) != want:
            raise InputError(
                path, f"line {no} has {len(f)} numbers, a {fmt} pose file has {want} per line"
            )
    table = np.asarray([_floats(path, no, f) for no, f in rows], dtype=np.float64)
    lines = [no for no, _ in rows]
    stamps = None
    T = np.tile(np.eye(4), (len(table), 1, 1))
    if fmt == "kitti":
        T[:, :3, :] = table.reshape(-1, 3, 4)
    elif fmt == "4x4":
        T = table.reshape(-1, 4, 4).copy()
    else:
        q = table[:, [7, 4, 5, 6]]  # qw qx qy qz
        norm = np.linalg.norm(q, axis=1)
        if (norm < 1e-6).any():
            k = int(np.argmax(norm < 1e-6))
            raise InputError(path, f"line {lines[k]}: the quaternion is zero")
        if (np.abs(norm - 1.0) > 1e-2).any():
            k = int(np.argmax(np.abs(norm - 1.0) > 1e-2))
            raise InputError(
                path, f"line {lines[k]}: the quaternion's norm is {norm[k]:.3g}, not 1"
            )
        T[:, :3, :3] = quat_to_mat(q)
        T[:, :3, 3] = table[:, 1:4]
        stamps = _stamps(path, [(no, f[0]) for no, f in rows], "s")
    _check_rigid(path, T, lines)
    return PoseFile(T, fmt, stamps)


def _to_ns(text: str, unit: str) -> int:
    """Exact integer nanoseconds of a decimal number string in ``unit``."""
    d = Decimal(text)
    if not d.is_finite():
        raise InvalidOperation
    return int((d * 1_000_000_000).to_integral_value() if unit == "s" else d.to_integral_value())


def _stamps(path: Path, items: list[tuple[int, str]], unit: str) -> np.ndarray:
    out = []
    for no, text in items:
        try:
            ns = _to_ns(text, unit)
        except (InvalidOperation, ValueError):
            raise InputError(path, f"line {no}: {text[:40]!r} is not a finite number") from None
        if unit == "s" and abs(ns) > _MAX_SECONDS * 1e9:
            raise InputError(
                path,
                f"line {no}: {text} s is past the year 5000 (nanoseconds? give "
                "--timestamp-unit ns)",
            )
        out.append(ns)
    a = np.asarray(out, dtype=np.int64)
    back = np.flatnonzero(np.diff(a) <= 0)
    if len(back):
        no = items[int(back[0]) + 1][0]
        raise InputError(path, f"line {no}: the time is not after the line before's")
    return a


def read_timestamps(path: str | Path, unit: str = "s") -> np.ndarray:
    """(K,) int64 nanoseconds from a file of one time per line in ``unit`` (``s`` or
    ``ns``), strictly increasing."""
    path = Path(path)
    if unit not in TIMESTAMP_UNITS:
        raise InputError("--timestamp-unit", f"must be s or ns, got {unit!r}")
    rows = _lines(path)
    for no, f in rows:
        if len(f) != 1:
            raise InputError(path, f"line {no} has {len(f)} values; expected one time per line")
    return _stamps(path, [(no, f[0]) for no, f in rows], unit)


def read_extrinsic(path: str | Path) -> np.ndarray:
    """(4, 4) float64 rigid transform from a file of 16 (4 x 4) or 12 (3 x 4) numbers,
    row-major, on one line or several."""
    path = Path(path)
    rows = _lines(path)
    vals = [v for no, f in rows for v in _floats(path, no, f)]
    if len(vals) not in (12, 16):
        raise InputError(path, f"{len(vals)} numbers; a 4 x 4 (16) or 3 x 4 (12) matrix needed")
    T = np.eye(4)
    T[: len(vals) // 4] = np.asarray(vals).reshape(-1, 4)
    _check_rigid(path, T[None], [rows[0][0]], what="the matrix")
    return T
