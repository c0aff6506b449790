"""Scene files: one HDF5 file per scene, one group per timestamp (OpenSceneFlow layout).

Keys of a group (DESIGN.md, "Scene file"): ``lidar`` (N,3 f32), ``pose`` (4,4 f64),
``ground_mask`` (N bool), ``flow`` (N,3 f32), ``flow_is_valid`` (N bool),
``flow_category_indices`` (N u8), ``flow_instance_id`` (N int), ``ego_motion`` (4,4).
Two extra keys are this project's: ``intensity`` (N f32) and ``sensor_pose`` (4,4,
ego<-lidar). Other extra keys are ignored. ``flow`` and ``ego_motion`` of group t
describe t -> t+1, so the last frame carries neither.

Reading is lazy: :class:`Scene` lists the groups on open and reads a frame's datasets
only when that frame is asked for. Opened with ``drop_invalid``, a scene hands out only
each frame's valid points (:mod:`.validity`); without it, one invalid point refuses the
frame.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..atomic import atomic_path
from ..errors import InputError
from . import checks, validity
from .frame import Frame, FramePair

# file key -> (Frame field, dtype)
_KEYS: dict[str, tuple[str, Any]] = {
    "lidar": ("points", np.float32),
    "pose": ("pose", np.float64),
    "ground_mask": ("ground_mask", np.bool_),
    "intensity": ("intensity", np.float32),
    "sensor_pose": ("sensor_pose", np.float64),
    "flow": ("flow", np.float32),
    "flow_is_valid": ("flow_valid", np.bool_),
    "flow_category_indices": ("category", np.uint8),
    "flow_instance_id": ("instance_id", np.int32),
}


class Scene:
    """A scene file opened for lazy reading. Use as a context manager or call ``close``.

    The HDF5 handle is opened on first use in each process, so a Scene can be handed to
    DataLoader workers. With ``drop_invalid``, frames hold only their valid points
    (:meth:`point_valid` says which rows of the file those are).
    """

    def __init__(self, path: str | Path, drop_invalid: bool = False):
        self.path = Path(path)
        self.drop_invalid = drop_invalid
        self._valid: dict[int, np.ndarray | None] = {}
        self._digests: dict[int, str] = {}
        if not self.path.exists():
            raise InputError(self.path, "no such file")
        if not self.path.is_file():
            raise InputError(self.path, "not a file")
        self._file: h5py.File | None = None
        self._pid: int | None = None
        f = self._h5()
        kind = f.attrs.get("kind")
        if kind is not None:  # label and review files are HDF5 too, and a glob picks them up
            self.close()
            raise InputError(self.path, f"a '{_plain(kind)}' file, not a scene")
        names = [k for k in f.keys() if isinstance(f.get(k, getlink=True), h5py.HardLink)]
        groups = [k for k in names if isinstance(f[k], h5py.Group)]
        if not groups:
            raise InputError(self.path, "no frames (the file has no timestamp groups)")
        try:
            stamps = sorted((int(k), k) for k in groups)
        except ValueError:
            bad = next(k for k in groups if not k.lstrip("-").isdigit())
            raise InputError(self.path, f"group '{bad}' is not a nanosecond timestamp") from None
        self.timestamps: list[int] = [t for t, _ in stamps]
        self._keys: list[str] = [k for _, k in stamps]
        self.attrs: dict[str, Any] = {k: _plain(v) for k, v in f.attrs.items()}

    # -- file handle ---------------------------------------------------------------------
    def _h5(self) -> h5py.File:
        if self._file is None or self._pid != os.getpid():
            try:
                self._file = h5py.File(self.path, "r")
            except OSError as e:
                raise InputError(self.path, f"not a readable HDF5 file ({_short(e)})") from None
            self._pid = os.getpid()
        return self._file

    def close(self) -> None:
        if self._file is not None and self._pid == os.getpid():
            self._file.close()
        self._file = None

    def __enter__(self) -> Scene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_file"] = None
        state["_pid"] = None
        state["_valid"] = {}
        return state

    # -- frames --------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.timestamps)

    @property
    def num_pairs(self) -> int:
        return max(len(self) - 1, 0)

    def file_points(self, i: int) -> int:
        """Row count of frame ``i``'s points in the file, from the dataset's shape, without
        reading it (what per-point output files hold)."""
        lidar = self._lidar_group(i)["lidar"]
        if not isinstance(lidar, h5py.Dataset) or len(lidar.shape or ()) != 2:
            shape = getattr(lidar, "shape", None)
            raise InputError(self._where(i), f"points must have shape (N, 3), got {shape}")
        return int(lidar.shape[0])

    def num_points(self, i: int) -> int:
        """Point count of frame ``i`` as :meth:`frame` returns it: the file's rows, less
        the invalid points when they are dropped (then the points are read once)."""
        valid = self.point_valid(i)
        return self.file_points(i) if valid is None else int(valid.sum())

    def point_valid(self, i: int) -> np.ndarray | None:
        """(N,) bool over the file's points of frame ``i``: the ones :meth:`frame` keeps.
        None when every point is kept (always, without ``drop_invalid``)."""
        if not self.drop_invalid:
            return None
        i %= len(self)
        if i not in self._valid:
            where = self._where(i)
            pts = checks.as_dtype(where, "lidar", self._lidar_group(i)["lidar"], np.float32)
            self._keep(i, where, Frame(pts, 0).check_rows(where).points)
        return self._valid[i]

    def _keep(self, i: int, where: str, points: np.ndarray) -> None:
        valid = validity.valid_points(points)
        if len(valid) and not valid.any():
            raise InputError(where, "every point is invalid (NaN, Inf or corrupt)")
        self._valid[i] = None if valid.all() else valid

    def dropped(self) -> dict[int, tuple[int, int]]:
        """Frame index -> (timestamp, invalid points dropped), for frames that lost any."""
        out = {}
        for i, ts in enumerate(self.timestamps):
            valid = self.point_valid(i)
            if valid is not None:
                out[i] = (ts, int((~valid).sum()))
        return out

    def has_key(self, i: int, key: str) -> bool:
        return key in self._group(i)

    def poses(self) -> np.ndarray | None:
        """(K, 4, 4) float64, every frame's pose read alone (no points); None when a frame
        has none."""
        out = []
        for i in range(len(self)):
            g = self._group(i)
            if "pose" not in g:
                return None
            out.append(checks.matrix4(self._where(i), "pose", g["pose"][()]))
        return np.stack(out) if out else None

    def _where(self, i: int) -> str:
        return frame_where(self.path, i % len(self), self._keys[i])

    def _lidar_group(self, i: int) -> h5py.Group:
        """Frame ``i``'s group, which must hold the points."""
        g = self._group(i)
        if "lidar" not in g:
            raise InputError(self._where(i), "missing the 'lidar' dataset")
        return g

    def _group(self, i: int) -> h5py.Group:
        if not -len(self) <= i < len(self):
            raise IndexError(f"frame {i} out of range for {len(self)} frames")
        return self._h5()[self._keys[i]]

    def frame(self, i: int, only: tuple[str, ...] | None = None) -> Frame:
        """Read and validate frame ``i`` (negative indices count from the end); ``only``
        names the HDF5 keys to read besides ``lidar`` (default: every known key)."""
        g = self._lidar_group(i)
        where = self._where(i)
        values: dict[str, Any] = {}
        for key, (field, dtype) in _KEYS.items():
            if only is not None and key != "lidar" and key not in only:
                continue
            if key in g:
                values[field] = checks.as_dtype(where, key, g[key], dtype)
        if only is None and i % len(self) not in self._digests:  # every key was read
            arrays = {k: values[f] for k, (f, _) in _KEYS.items() if f in values}
            self._digests[i % len(self)] = _digest({**arrays, "ego_motion": self.ego_motion(i)})
        frame = Frame(timestamp_ns=self.timestamps[i], **values)
        if not self.drop_invalid:
            return frame.validate(where, hint=" (--drop-invalid drops them)")
        frame.check_rows(where)
        i %= len(self)
        if i not in self._valid:
            self._keep(i, where, frame.points)
        keep = self._valid[i]
        if keep is not None:
            frame = frame.select(keep)
        return frame.validate(where)

    def frame_digest(self, i: int) -> str:
        """A hash of frame ``i``'s arrays as the file holds them (points, poses, ground
        truth, every row, invalid ones included): any change of the frame changes it. Kept
        from the frame's first full read, so a labelling pass pays nothing more."""
        i %= len(self)
        if i not in self._digests:
            try:
                self.frame(i)
            except InputError:  # a frame refused for its invalid points still has a hash
                if i not in self._digests:
                    raise
        return self._digests[i]

    def ego_motion(self, i: int) -> np.ndarray | None:
        """Stored ``ego_motion`` of frame ``i`` (t -> t+1), or None."""
        g = self._group(i)
        if "ego_motion" not in g:
            return None
        return checks.matrix4(self._where(i), "ego_motion", g["ego_motion"])

    def pair(self, i: int) -> FramePair:
        """Frames ``i`` and ``i + 1``; ego motion stored, else from the poses, else None."""
        if self.num_pairs == 0:
            raise InputError(self.path, "the scene has only one frame; a pair needs two")
        if not 0 <= i < self.num_pairs:
            raise IndexError(f"pair {i} out of range for {self.num_pairs} pairs")
        return FramePair.from_frames(self.frame(i), self.frame(i + 1), self.ego_motion(i))

    def frames(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self.frame(i)

    def pairs(self) -> Iterator[FramePair]:
        """Every consecutive pair in order, reading (and validating) each frame once."""
        if self.num_pairs == 0:
            raise InputError(self.path, "the scene has only one frame; a pair needs two")
        nxt = self.frame(0)
        for i in range(self.num_pairs):
            f, nxt = nxt, self.frame(i + 1)
            yield FramePair.from_frames(f, nxt, self.ego_motion(i))


def frame_name(index: int | None, timestamp: int | str) -> str:
    """How errors name a frame: its index (what --frame and --frames take) and timestamp."""
    return f"frame t={timestamp}" if index is None else f"frame {index}, t={timestamp}"


def frame_where(path: str | Path, index: int | None, timestamp: int | str) -> str:
    """An error's source for a frame of the file ``path``."""
    return f"{path} [{frame_name(index, timestamp)}]"


# What a file's ``kind`` attribute says it is: the project's other HDF5 outputs, which
# sit beside the scenes and which a glob picks up. A scene has no ``kind``.
KINDS = {
    "semanticflow-coarse-labels": "label sidecar",
    "semanticflow-predictions": "prediction file",
}


# ... and the names `label` and `infer` give them by default.
_NAMED = {
    ".labels.h5": KINDS["semanticflow-coarse-labels"],
    ".pred.h5": KINDS["semanticflow-predictions"],
}


@dataclass(frozen=True)
class Discovery:
    """What the roots named: the scene files, the other project files skipped (path and
    what it is), and the error of each file that cannot be read."""

    scenes: list[Path]
    skipped: list[tuple[Path, str]]
    broken: list[InputError]


def file_kind(path: Path) -> str | None:
    """What ``path`` is by its ``kind`` attribute: None for a scene, else a description
    (e.g. "label sidecar"). Raises :class:`InputError` when it is not readable HDF5."""
    try:
        with h5py.File(path, "r") as f:
            kind = f.attrs.get("kind")
    except OSError as e:
        raise InputError(path, f"not a readable HDF5 file ({_short(e)})") from None
    if kind is None:
        return None
    kind = _plain(kind)
    return KINDS.get(kind, f"'{kind}' file")


def discover(roots: Sequence[str | Path]) -> Discovery:
    """The scenes ``roots`` name, taken by their ``kind`` attribute: a file is itself, a
    folder gives its ``*.h5`` files, sorted. Sidecars and predictions (by the attribute,
    or by their default names ``*.labels.h5``, ``*.pred.h5``) are skipped, also when named
    explicitly (as a shell glob does); an unreadable file is reported, not raised, so a
    dataset goes on past a broken member. A missing root is raised."""
    scenes: list[Path] = []
    skipped: list[tuple[Path, str]] = []
    broken: list[InputError] = []
    for root in map(Path, roots):
        if not root.exists():
            raise InputError(root, "no such file or folder")
        for path in sorted(root.glob("*.h5")) if root.is_dir() else [root]:
            named = next((k for end, k in _NAMED.items() if path.name.endswith(end)), None)
            try:  # by the attribute; by the name too, so a truncated sidecar is no scene
                kind = file_kind(path) or named
            except InputError as e:
                if named:
                    skipped.append((path, named))
                else:
                    broken.append(e)
                continue
            if kind is None:
                scenes.append(path)
            else:
                skipped.append((path, kind))
    return Discovery(scenes, skipped, broken)


def scene_files(root: str | Path, skip_broken: bool = False) -> list[Path]:
    """The scenes ``root`` names (:func:`discover`): a file is itself, a folder gives
    its scene files without the sidecars and predictions beside them, sorted. A file that
    cannot be read is raised unless ``skip_broken`` (a caller that reported it)."""
    root = Path(root)
    found = discover([root])
    if found.broken and (not skip_broken or not found.scenes):  # nothing else to go on with
        raise found.broken[0]
    if not root.is_dir():
        if found.skipped:
            raise InputError(root, f"a {found.skipped[0][1]}, not a scene")
        return found.scenes or [root]
    if not found.scenes:
        raise InputError(root, "no scene files (*.h5) in this folder")
    return found.scenes


def pooled_scene_files(roots: Sequence[str | Path], skip_broken: bool = False) -> list[Path]:
    """The scenes of several roots (files or folders, :func:`scene_files`), in order; a
    scene named twice is refused, since training would count its pairs twice."""
    out: list[Path] = []
    for root in roots:
        out += scene_files(root, skip_broken)
    seen: dict[Path, Path] = {}
    for path in out:
        real = path.resolve()
        if real in seen:
            raise InputError(path, f"the same scene as {seen[real]}, given twice")
        seen[real] = path
    return out


def distinct_names(paths: list[Path]) -> list[str]:
    """A file name per scene that no other of ``paths`` shares: the name itself, or
    ``<folder>_<name>`` where two folders hold a ``scene_000.h5`` each (per-scene caches
    are keyed by it)."""
    counts: dict[str, int] = {}
    for p in paths:
        counts[p.name] = counts.get(p.name, 0) + 1
    names = [p.name if counts[p.name] == 1 else f"{p.parent.name}_{p.name}" for p in paths]
    if len(set(names)) < len(names):  # the same folder name twice: fall back on the index
        names = [f"{k:04d}_{p.name}" for k, p in enumerate(paths)]
    return names


def open_scene(path: str | Path, drop_invalid: bool = False) -> Scene:
    """Open a scene file for lazy reading (raises :class:`InputError` on a bad file).
    With ``drop_invalid``, its frames lose their invalid points, and one warning line says
    how many each frame lost (every frame's points are read once for it)."""
    scene = Scene(path, drop_invalid)
    if drop_invalid:
        try:
            counts = scene.dropped()
        except BaseException:
            scene.close()
            raise
        if counts:
            import warnings

            warnings.warn(validity.drop_message(counts, scene.path), stacklevel=2)
    return scene


class SceneWriter:
    """Write a scene frame by frame, to a temporary name renamed on success.

    ``attrs`` become file attributes (dicts are stored as JSON strings). Datasets are
    written without timestamps, so the same frames give a byte-identical file.
    """

    def __init__(
        self,
        path: str | Path,
        attrs: dict[str, Any] | None = None,
        compression: str | None = "gzip",
    ):
        self.path = Path(path)
        self.attrs = attrs or {}
        self.compression = compression
        self._stack: contextlib.ExitStack | None = None
        self._file: h5py.File | None = None
        self._last_ts: int | None = None
        self.count = 0

    def __enter__(self) -> SceneWriter:
        self._stack = contextlib.ExitStack()
        tmp = self._stack.enter_context(atomic_path(self.path))
        self._file = h5py.File(tmp, "w", libver=("earliest", "v110"), track_order=False)
        for k, v in self.attrs.items():
            self._file.attrs[k] = _attr(v)
        return self

    def add(self, frame: Frame, ego_motion: np.ndarray | None = None) -> None:
        """Append ``frame``; ``ego_motion`` is its t -> t+1 transform, if known."""
        frame.validate(frame_where(self.path, self.count, frame.timestamp_ns))
        data = {
            key: np.asarray(getattr(frame, field), dtype=dtype)
            for key, (field, dtype) in _KEYS.items()
            if getattr(frame, field) is not None
        }
        if ego_motion is not None:
            data["ego_motion"] = np.asarray(ego_motion, dtype=np.float64)
        self.add_group(frame.timestamp_ns, data)

    def add_group(self, timestamp_ns: int, data: dict[str, np.ndarray]) -> None:
        """Append one timestamp group of arbitrary datasets (sidecars use this)."""
        assert self._file is not None, "use SceneWriter as a context manager"
        if self._last_ts is not None and timestamp_ns <= self._last_ts:
            raise ValueError("groups must be added in increasing timestamp order")
        g = _create_group(self._file, str(timestamp_ns))
        for key, value in data.items():
            self._dataset(g, key, np.asarray(value))
        self._last_ts = timestamp_ns
        self.count += 1

    def set_attr(self, key: str, value: Any) -> None:
        """Set a file attribute (e.g. totals known only once every group is written)."""
        assert self._file is not None, "use SceneWriter as a context manager"
        self._file.attrs[key] = _attr(value)

    def _dataset(self, g: h5py.Group, key: str, value: np.ndarray) -> None:
        big = value.ndim >= 1 and value.shape[0] > 16 and self.compression
        opts = {"compression": self.compression, "shuffle": True} if big else {}
        g.create_dataset(key, data=value, track_times=False, **opts)

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self._file is not None and self._stack is not None
        self._file.close()
        self._file = None
        self._stack.__exit__(exc_type, exc, tb)


def _create_group(f: h5py.File, name: str) -> h5py.Group:
    """A group whose object header holds no creation time (for byte-identical files)."""
    gcpl = h5py.h5p.create(h5py.h5p.GROUP_CREATE)
    gcpl.set_obj_track_times(False)
    gid = h5py.h5g.create(f.id, name.encode(), gcpl=gcpl)
    return h5py.Group(gid)


def _attr(v: Any) -> Any:
    import json

    return json.dumps(v, sort_keys=True) if isinstance(v, dict | list) else v


def _digest(arrays: dict[str, np.ndarray | None]) -> str:
    h = hashlib.blake2b(digest_size=16)
    for key in sorted(arrays):
        a = arrays[key]
        if a is not None:
            a = np.ascontiguousarray(a)
            h.update(f"{key}:{a.dtype.str}:{a.shape};".encode())
            h.update(a.data)
    return h.hexdigest()


def _plain(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _short(e: BaseException) -> str:
    return str(e).splitlines()[0][:160] if str(e) else type(e).__name__


def scene_fingerprint(scene: Scene) -> str:
    """Identity of a scene's content: its timestamps and the hash of each frame's arrays
    (:meth:`Scene.frame_digest`), so what was made from it goes stale when any point or
    pose changes. Reads every frame once; a scene already read pays only the hashing."""
    h = hashlib.sha256()
    for i, ts in enumerate(scene.timestamps):
        h.update(f"{ts}:{scene.frame_digest(i)};".encode())
    return h.hexdigest()[:16]


#: A scene file modified less than this before a mark was made is checked by content.
RACY_NS = 2_000_000_000


def file_identity(path: str | Path) -> str:
    """A file's size and modification time (ns), what git's index compares before it
    hashes: it changes whenever the file is written."""
    st = os.stat(path)
    return f"{st.st_size}:{st.st_mtime_ns}"


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes (hex), read in 1 MB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def scene_marks(scene: Scene) -> dict[str, str]:
    """The attributes a file made from ``scene`` records (:func:`made_from`)."""
    return {
        "scene_fingerprint": scene_fingerprint(scene),
        "scene_identity": file_identity(scene.path),
        "scene_marked_ns": str(time.time_ns()),
    }


def made_from(attrs, scene: Scene) -> bool | None:
    """Whether a file with these attributes (:func:`scene_marks`) was made from the
    scene's current content: True at once when the scene file's size and modification
    time are those recorded (and were at least :data:`RACY_NS` old then), else by the
    content fingerprint (every frame read). None when the file records neither (older
    files)."""

    def text(v):
        return v.decode() if isinstance(v, bytes) else None if v is None else str(v)

    fingerprint, identity = text(attrs.get("scene_fingerprint")), text(attrs.get("scene_identity"))
    marked = text(attrs.get("scene_marked_ns"))
    if identity is not None and marked is not None and identity == file_identity(scene.path):
        # Racy, as git calls it: a file written within RACY_NS of the marking may have
        # changed again within its clock's resolution, so only older ones are trusted.
        if int(marked) - int(identity.split(":")[1]) >= RACY_NS:
            return True
    if fingerprint is None:
        return None
    return fingerprint == scene_fingerprint(scene)
