"""The coarse stage over a few frames of a scene, with some context around them.

DUFOMap and the temporal consensus need neighbouring frames, so labelling frames
``start .. stop-1`` runs :func:`label_scene` over ``context`` more frames on each side
(clipped to the scene) and keeps the wanted ones. With the whole scene as context the
labels equal ``semanticflow label``'s; with a few frames DUFOMap sees less free space, so
ψ can differ near the frames' edges of view (the viewers say which context they used).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

from ..data.scene import Scene
from ..data.scene_range import SceneRange
from ..errors import InputError
from ..trace import Trace
from .config import CoarseConfig
from .pipeline import FrameLabels, label_scene


def label_frames(
    scene: Scene,
    start: int,
    stop: int,
    cfg: CoarseConfig,
    context: int = 3,
    trace: Trace | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Iterator[tuple[int, FrameLabels]]:
    """Yield ``(scene frame index, labels)`` for frames ``start .. stop-1`` in order.

    The trace receives only the wanted frames' records (context frames are dropped as
    they pass), so a caller streaming a long range holds a few frames at a time.
    """
    if context < 0:
        raise InputError("context", f"must be 0 or more, got {context}")
    lo, hi = max(start - context, 0), min(stop + context, len(scene))
    view = SceneRange(scene, lo, hi)
    for k, lab in enumerate(label_scene(view, cfg, trace, progress)):
        i = lo + k
        if trace is not None and not start <= i < stop:
            trace.drop_frame(lab.timestamp_ns)
        if start <= i < stop:
            yield i, lab
        if i == stop - 1:  # frame stop's early records are context too; stop labelling
            if trace is not None:
                for ts in scene.timestamps[stop:hi]:
                    trace.drop_frame(ts)
            return


def label_frame(
    scene: Scene, index: int, cfg: CoarseConfig, context: int = 2, trace: Trace | None = None
) -> FrameLabels:
    """The coarse labels of one frame (see :func:`label_frames`)."""
    return next(label_frames(scene, index, index + 1, cfg, context, trace))[1]
