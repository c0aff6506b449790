"""The pseudo-label sidecar: a per-timestamp HDF5 file beside the scene, never inside it.

Keys per frame (DESIGN.md): ``dufo`` (N u8, coarse ψ), ``cluster`` (N int32, 0 = none),
``ego_motion`` (4,4, estimated; absent on the last frame). Extra keys for the workbench:
``ground`` (N bool), ``cluster_raw`` (N int32, before consensus), ``icp_fitness``,
``icp_rmse`` and ``ego_source``, and ``point_valid`` (N bool) in a frame that lost invalid
points (:mod:`..data.validity`: their rows hold ψ 0 and cluster 0). File attributes: the
resolved config (JSON) and its digest, the scene's name and content fingerprint, mean
per-stage seconds, the sanity warnings (JSON list of lines, :mod:`.sanity`), the version.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .. import __version__
from ..data import checks
from ..data.conventions import scene_conventions
from ..data.scene import (  # noqa: F401 (scene_fingerprint: re-exported)
    Scene,
    SceneWriter,
    frame_where,
    made_from,
    scene_fingerprint,
    scene_marks,
)
from ..data.validity import expand, valid_rows, with_validity
from ..errors import InputError
from .config import CoarseConfig
from .pipeline import FrameLabels
from .sanity import SanityConfig, frame_sanity, scene_warnings

# The file attribute that tells a label sidecar from a scene (both are HDF5).
KIND = "semanticflow-coarse-labels"


def default_labels_path(scene_path: Path) -> Path:
    return scene_path.with_name(scene_path.stem + ".labels.h5")


#: What :func:`labels_status` says of a sidecar that :func:`up_to_date` accepts.
UP_TO_DATE = "up to date"
#: ... of one made from other content of the scene (a point or a pose changed since).
STALE = "stale"
#: ... of the label file of another scene (none of its timestamps are the scene's).
ANOTHER_SCENE = "another scene"


def labels_status(path: Path, scene: Scene, cfg: CoarseConfig | None = None) -> str:
    """Whether ``path`` holds labels of this scene's current content (made with ``cfg``
    when given): :data:`UP_TO_DATE`, :data:`STALE` (the scene changed since), or why
    not: "missing", "unreadable", :data:`ANOTHER_SCENE`, "another config", "another frame
    count"."""
    if not path.is_file():
        return "missing"
    try:
        with h5py.File(path, "r") as f:
            attrs, frames = dict(f.attrs), len(f)
            stamps = {int(k) for k in f.keys() if k.isdigit()}
    except OSError:
        return "unreadable"
    if attrs.get("kind") == KIND and stamps and not stamps & set(scene.timestamps):
        return ANOTHER_SCENE
    if cfg is not None and attrs.get("config_digest") != cfg.digest():
        return "another config"
    if frames != len(scene):
        return "another frame count"
    if not made_from(attrs, scene):  # the file's identity first: nothing read when unchanged
        return STALE
    return UP_TO_DATE


def up_to_date(path: Path, scene: Scene, cfg: CoarseConfig) -> bool:
    """True when ``path`` holds labels of this scene's content made with this config."""
    return labels_status(path, scene, cfg) == UP_TO_DATE


def write_labels(
    path: Path,
    scene: Scene,
    labels: Iterable[FrameLabels],
    cfg: CoarseConfig,
    on_frame: Callable[[FrameLabels], None] | None = None,
    sanity: SanityConfig | None = None,
) -> dict[str, float]:
    """Write ``labels`` (one per frame of ``scene``) atomically, with the scene's sanity
    warnings (:mod:`.sanity`) in the attribute ``warnings``; returns mean seconds per stage."""
    totals: dict[str, float] = {}
    count = 0
    attrs = {
        "config": cfg.to_dict(),
        "config_digest": cfg.digest(),
        "scene": scene.path.name,
        "version": __version__,
        "kind": KIND,
    }
    checked = []
    with SceneWriter(path, attrs=attrs) as w:
        for lab in labels:
            valid = scene.point_valid(count)  # rows of the file's points, not the kept ones
            checked.append(frame_sanity(count, scene.frame(count, only=()).points, lab, sanity))
            data: dict[str, Any] = {  # arrays and NumPy scalars (with_validity takes both)
                "dufo": expand(lab.dufo.astype(np.uint8), valid, 0),
                "cluster": expand(lab.cluster.astype(np.int32), valid, 0),
                "cluster_raw": expand(lab.cluster_raw.astype(np.int32), valid, 0),
                "ground": expand(lab.ground.astype(bool), valid, False),
                "icp_fitness": np.float64(lab.icp_fitness),
                "icp_rmse": np.float64(lab.icp_rmse),
                "ego_source": np.bytes_(lab.ego_source),
            }
            if lab.ego_motion is not None:
                data["ego_motion"] = np.asarray(lab.ego_motion, np.float64)
            w.add_group(lab.timestamp_ns, with_validity(data, valid))
            for k, v in lab.seconds.items():
                totals[k] = totals.get(k, 0.0) + v
            count += 1
            if on_frame:
                on_frame(lab)
        means = {k: v / max(count, 1) for k, v in totals.items()}
        w.set_attr("seconds_per_frame", means)
        # the conventions of the data under the labels (data/conventions.py) beside them
        lines = scene_warnings(scene.timestamps, checked, sanity) + scene_conventions(scene)
        w.set_attr("warnings", lines)
        # after the labels: their pass read every frame, so the hashes are kept (before
        # it, this read the whole scene once more)
        for key, value in scene_marks(scene).items():
            w.set_attr(key, value)
    return means


@dataclass
class LabelsFile:
    """A sidecar opened for reading; frames are read lazily and checked against the scene."""

    path: Path
    attrs: dict
    timestamps: list[int]

    @property
    def warnings(self) -> list[str]:
        """The sanity warnings ``label`` found (:mod:`.sanity`); none in older files."""
        import json

        raw = self.attrs.get("warnings")
        return [] if raw is None else [str(w) for w in json.loads(raw)]

    def frame(self, i: int, expected_points: int | None = None) -> FrameLabels:
        """Frame ``i``'s labels, for the points a scene read with ``drop_invalid`` keeps
        when the frame lost some (``expected_points`` is the scene frame's count)."""
        with h5py.File(self.path, "r") as f:
            g = f[str(self.timestamps[i])]
            where = frame_where(self.path, i % len(self.timestamps), self.timestamps[i])
            for key in ("dufo", "cluster"):
                if key not in g:
                    raise InputError(where, f"missing '{key}'")
            dufo = checks.as_dtype(where, "dufo", g["dufo"], np.uint8)
            if dufo.ndim != 1:
                raise InputError(where, f"'dufo' must have shape (N,), got {dufo.shape}")
            rows = len(dufo)
            valid = valid_rows(where, g, rows)
            n = rows if valid is None else int(valid.sum())
            if expected_points is not None and n != expected_points:
                raise InputError(
                    where,
                    f"{n} labels but the scene frame has {expected_points} "
                    "points (labels of another scene?)",
                )
            opt = lambda k, d: g[k] if k in g else d  # noqa: E731
            cluster = checks.per_point(where, "cluster", g["cluster"], rows, np.int32)
            per_point = {
                "dufo": dufo,
                "cluster": cluster,
                "ground": checks.per_point(
                    where, "ground", opt("ground", np.zeros(rows, bool)), rows, bool
                ),
                "cluster_raw": checks.per_point(
                    where, "cluster_raw", opt("cluster_raw", cluster), rows, np.int32
                ),
            }
            if valid is not None:  # the rows of the points the scene frame kept
                per_point = {k: v[valid] for k, v in per_point.items()}
            fields: dict[str, Any] = per_point
            em = opt("ego_motion", None)
            return FrameLabels(
                timestamp_ns=self.timestamps[i],
                **fields,
                ego_motion=None if em is None else checks.matrix4(where, "ego_motion", em),
                ego_source=checks.text(opt("ego_source", b"")),
                icp_fitness=checks.scalar(where, "icp_fitness", opt("icp_fitness", np.nan)),
                icp_rmse=checks.scalar(where, "icp_rmse", opt("icp_rmse", np.nan)),
            )


def open_labels(path: str | Path, scene: Scene | None = None, fresh: bool = True) -> LabelsFile:
    """Open a label sidecar; with ``scene``, check that its timestamps are the scene's
    and, with ``fresh``, warn (one line) when the scene's content changed since the labels
    were made (:func:`scene_fingerprint`; every frame is read once for it)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "a folder, not a label file (SCENE.labels.h5)")
    if not path.is_file():
        raise InputError(path, "no such label file")
    try:
        with h5py.File(path, "r") as f:
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
            stamps = sorted(int(k) for k in f.keys())
    except (OSError, ValueError) as e:
        raise InputError(path, f"not a readable label file ({str(e).splitlines()[0]})") from None
    if attrs.get("kind") != KIND:
        what = "a scene, not" if "kind" not in attrs and "source" in attrs else "not"
        raise InputError(path, f"{what} a label file (`semanticflow label` writes those)")
    if scene is not None and stamps != scene.timestamps:
        raise InputError(path, f"its {len(stamps)} timestamps are not those of {scene.path.name}")
    if scene is not None and fresh and made_from(attrs, scene) is False:
        import warnings

        warnings.warn(
            f"{path}: stale: {scene.path.name} changed since these labels were made "
            f"(run `semanticflow label {scene.path}` again)",
            stacklevel=2,
        )
    return LabelsFile(path, attrs, stamps)
