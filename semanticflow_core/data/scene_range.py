"""A contiguous range of a scene's frames that reads like a whole scene.

The viewers label or inspect a few frames around the one on screen; the coarse stage and
inference take a :class:`SceneRange` wherever they take a :class:`Scene`, so they need no
frame-offset arguments.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import InputError
from .frame import Frame, FramePair
from .scene import Scene


class SceneRange:
    """Frames ``start .. stop-1`` of ``scene``; index 0 here is frame ``start`` there."""

    def __init__(self, scene: Scene, start: int, stop: int):
        n = len(scene)
        if not 0 <= start < stop <= n:
            raise InputError(scene.path, f"frame range {start}:{stop} is not within 0:{n}")
        self.scene = scene
        self.start = start
        self.stop = stop
        self.path: Path = scene.path
        self.timestamps: list[int] = scene.timestamps[start:stop]
        self.attrs = scene.attrs

    def __len__(self) -> int:
        return self.stop - self.start

    @property
    def num_pairs(self) -> int:
        return max(len(self) - 1, 0)

    def _at(self, i: int) -> int:
        if not -len(self) <= i < len(self):
            raise IndexError(f"frame {i} out of range for {len(self)} frames")
        return self.start + (i % len(self))

    def num_points(self, i: int) -> int:
        return self.scene.num_points(self._at(i))

    def has_key(self, i: int, key: str) -> bool:
        return self.scene.has_key(self._at(i), key)

    def frame(self, i: int) -> Frame:
        return self.scene.frame(self._at(i))

    def ego_motion(self, i: int) -> np.ndarray | None:
        return self.scene.ego_motion(self._at(i))

    def pair(self, i: int) -> FramePair:
        if self.num_pairs == 0:
            raise InputError(self.path, "the frame range has only one frame; a pair needs two")
        if not 0 <= i < self.num_pairs:
            raise IndexError(f"pair {i} out of range for {self.num_pairs} pairs")
        return self.scene.pair(self.start + i)

    def frames(self) -> Iterator[Frame]:
        for i in range(len(self)):
            yield self.frame(i)

    def pairs(self) -> Iterator[FramePair]:
        if self.num_pairs == 0:
            raise InputError(self.path, "the frame range has only one frame; a pair needs two")
        nxt = self.frame(0)
        for i in range(self.num_pairs):
            f, nxt = nxt, self.frame(i + 1)
            yield FramePair.from_frames(f, nxt, self.ego_motion(i))


def parse_frames(text: str | None, n: int, source: str | Path = "--frames") -> range:
    """``A:B`` (Python slice semantics, either end optional, negatives from the end) or
    ``A`` (that one frame) into a non-empty range of frame indices of an ``n``-frame scene."""
    if text is None or text.strip() in ("", ":"):
        return range(n)
    parts = text.split(":")
    try:
        ends = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        ends = []
    if len(parts) > 2 or not ends or (len(ends) == 1 and ends[0] is None):
        raise InputError(source, f"'{text}' is not a frame range (A:B)")
    if len(ends) == 1:
        (only,) = ends
        assert only is not None  # refused above
        i = only + n if only < 0 else only
        if not 0 <= i < n:
            raise InputError(source, f"frame {text} is not in a {n}-frame scene")
        return range(i, i + 1)
    if any(e is not None and not -n <= e <= n for e in ends):  # a slice would clamp quietly
        raise InputError(
            source, f"'{text}' reaches beyond the {n}-frame scene (frames 0 to {n - 1})"
        )
    r = range(n)[slice(*ends)]
    if len(r) == 0:
        raise InputError(source, f"'{text}' selects no frames of a {n}-frame scene")
    return r
