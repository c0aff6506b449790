"""Invalid points (``--drop-invalid``): which points of a sweep are not measurements, and
how per-point outputs computed without them line up with the file's points again.

A scene read with ``drop_invalid`` hands every stage only the valid points of each frame.
What a stage writes per point (labels, predictions) is expanded back to the file's rows,
with a fill value at the dropped ones and a ``point_valid`` (N,) bool dataset that marks
them; readers of those files keep the valid rows again (:func:`valid_rows`), so row k of
every output is still point k of the scene.
"""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np

from . import checks

#: The dataset of a per-point output file that marks the points a stage did not see.
VALID_KEY = "point_valid"
#: Coordinates beyond this (m) are not a LiDAR's: a corrupt file, and squared they
#: overflow float32 in the distance computations downstream.
MAX_COORD_M = 1e5


def valid_points(points: np.ndarray) -> np.ndarray:
    """(N,) bool: finite coordinates within :data:`MAX_COORD_M` of the sensor."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(points).all(axis=1) & (np.abs(points).max(axis=1) <= MAX_COORD_M)


def expand(values: np.ndarray, valid: np.ndarray | None, fill: Any) -> np.ndarray:
    """``values`` (one row per valid point) as one row per point of the file, ``fill``
    (a scalar or one row) at the invalid ones; ``valid`` None means none was dropped."""
    if valid is None:
        return values
    out = np.empty((len(valid),) + values.shape[1:], values.dtype)
    out[~valid] = fill
    out[valid] = values
    return out


def with_validity(data: dict[str, np.ndarray], valid: np.ndarray | None) -> dict:
    """``data`` plus the ``point_valid`` mask when points were dropped (files of scenes
    without invalid points stay as they were)."""
    return data if valid is None else {**data, VALID_KEY: valid}


def valid_rows(where: str, group: h5py.Group, rows: int) -> np.ndarray | None:
    """The ``point_valid`` mask of a per-point output group with ``rows`` rows, or None
    when it has none (every row is a point the stage saw)."""
    if VALID_KEY not in group:
        return None
    return checks.per_point(where, VALID_KEY, group[VALID_KEY], rows, np.bool_)


def drop_message(counts: dict[int, tuple[int, int]], path: Any) -> str:
    """One warning line: how many invalid points each frame (index, timestamp) lost."""
    parts = ", ".join(f"{n} in frame {i} (t={ts})" for i, (ts, n) in sorted(counts.items()))
    total = sum(n for _, n in counts.values())
    return f"{path}: dropped {total} invalid points (NaN, Inf or beyond {MAX_COORD_M:g} m): {parts}"
