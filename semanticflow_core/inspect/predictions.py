"""A predictions file of ``semanticflow infer`` read back as the :class:`Prediction` the
viewers show, so a model can be inspected (and compared) from its predictions alone."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from ..data import checks
from ..data.frame import FramePair
from ..data.validity import valid_rows
from ..errors import InputError
from ..eval.evaluate import read_prediction, read_tracks
from ..model.infer import Prediction


def file_prediction(f: h5py.File, pair: FramePair, path: Path, index: int) -> Prediction:
    """Frame ``index``'s prediction from an open predictions file (checked by
    :func:`~..eval.evaluate.open_predictions`). There is no network output: no GRU
    iterations and no loss heatmaps. Every point counts as seen; the ego motion is the
    file's when it has one, else the pair's."""
    f0 = pair.frame0
    n, ts = f0.num_points, f0.timestamp_ns
    flow, segments, segment_score = read_prediction(f, ts, n, path, index)
    g = f[str(ts)]
    where = f"{path} [frame {index}]"
    # label and label_score beside the instances: the same rows (valid_rows: a frame that
    # lost invalid points holds a row per point of the file)
    label = checks.as_dtype(where, "label", g["label"], np.int32)
    rows = len(label) if label.ndim == 1 else -1
    score = (
        checks.as_dtype(where, "label_score", g["label_score"], np.float32)
        if "label_score" in g
        else np.ones(max(rows, 0), np.float32)
    )
    valid = valid_rows(where, g, rows) if rows >= 0 else None
    want = n if valid is None else rows
    for key, a in (("label", label), ("label_score", score)):
        if a.shape != (want,):
            raise InputError(path, f"frame {index}: {key} has shape {a.shape}, not ({want},)")
    if valid is not None:
        label, score = label[valid], score[valid]
    ego = np.asarray(g["ego_motion"][()], np.float64) if "ego_motion" in g else pair.ego_motion
    if ego is None:
        raise InputError(path, f"frame {index}: no ego_motion, and the scene has no poses")
    track = read_tracks(f, pair.frame0.timestamp_ns, n, path, index)
    return Prediction(
        track=None if track is None else track.astype(np.int32),
        flow=flow.astype(np.float32),
        label=label,
        score=score,
        seen=np.ones(n, bool),
        ego_motion=ego,
        output=None,
        instance=segments.astype(np.int32),
        instance_score=segment_score.astype(np.float32),
    )
