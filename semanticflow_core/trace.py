"""Trace: what each stage computed, as plain arrays, for the workbench to render.

Stages call ``trace.put(stage, key, array, frame=ts)`` only when a Trace was given, so
recording costs nothing otherwise. A Trace is never a viewer object: it holds numpy
arrays keyed by (frame, stage) and key.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np


class Trace:
    """Arrays keyed by frame (timestamp or None) and stage, then by name."""

    def __init__(self) -> None:
        self._data: dict[tuple[int | None, str], dict[str, np.ndarray]] = defaultdict(dict)

    def put(self, stage: str, key: str, value, frame: int | None = None) -> None:
        self._data[(frame, stage)][key] = np.asarray(value)

    def get(self, stage: str, key: str, frame: int | None = None) -> np.ndarray:
        return self._data[(frame, stage)][key]

    def stage(self, stage: str, frame: int | None = None) -> dict[str, np.ndarray]:
        return dict(self._data.get((frame, stage), {}))

    def frames(self) -> list[int]:
        return sorted({f for f, _ in self._data if f is not None})

    def stages(self, frame: int | None = None) -> list[str]:
        return sorted(s for f, s in self._data if f == frame)

    def drop_frame(self, frame: int) -> None:
        """Forget a frame's arrays (long sequences stream instead of accumulating)."""
        for k in [k for k in self._data if k[0] == frame]:
            del self._data[k]

    def pop_frame(self, frame: int) -> Trace:
        """Move a frame's arrays into a Trace of their own (and out of this one)."""
        out = Trace()
        for k in [k for k in self._data if k[0] == frame]:
            out._data[k] = self._data.pop(k)
        return out
