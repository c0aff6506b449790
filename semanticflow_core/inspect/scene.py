"""Streaming :class:`FrameState` over a range of a scene's frames.

Memory holds two frames' labels and one frame's trace whatever the range's length: each
frame's records move into its own :class:`~semanticflow_core.trace.Trace` when its state
is built, and the consumer (a logger) drops the state when it has used it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path

from ..coarse.config import CoarseConfig
from ..coarse.labels_file import LabelsFile
from ..coarse.pipeline import FrameLabels
from ..coarse.window import label_frames
from ..data.frame import FramePair
from ..data.scene import Scene
from ..errors import InputError
from ..eval.flow import REGION_PRESETS, EvalRegionConfig
from ..model.infer import Prediction
from ..model.tracks import FrameInstances, Tracker
from ..trace import Trace
from .state import FrameState, ModelSetup, frame_state


def load_setup(path: str | Path, device: str = "cpu", preset: str | None = None) -> ModelSetup:
    """A checkpoint as a :class:`ModelSetup` with the crop, ground removal and losses it
    was trained with (another preset than ``preset`` is refused)."""
    from ..train.checkpoint import load_model

    model, cfg, _ = load_model(path, device, preset)
    return ModelSetup(
        model, cfg.inference_crop_m, cfg.data.remove_ground, cfg.loss, device, cfg.seed
    )


def inspect_scene(
    scene: Scene,
    frames: range,
    coarse: CoarseConfig,
    model: ModelSetup | None = None,
    labels: LabelsFile | None = None,
    context: int = 3,
    region: EvalRegionConfig = REGION_PRESETS["opensceneflow"],
    progress: Callable[[int, int], None] | None = None,
    predictions: Callable[[int, FramePair], Prediction] | None = None,
) -> Iterator[FrameState]:
    """Yield the state of every frame t in ``frames`` that has a successor.

    Coarse labels come from ``labels`` (a sidecar file) when given, else from the coarse
    stage run over the range plus ``context`` frames each side (:func:`label_frames`).
    ``predictions(index, pair)`` (e.g. read from a file) replaces running ``model``.
    """
    n = len(scene)
    wanted = [i for i in frames if i + 1 < n]
    if not wanted:
        raise InputError(scene.path, "the frame range has no frame with a successor (a pair)")
    start, stop = wanted[0], wanted[-1] + 2  # t+1 of the last wanted frame is labelled too
    shared = Trace()
    stream: Iterator[tuple[int, FrameLabels]]
    if labels is not None:
        stream = ((i, labels.frame(i, scene.num_points(i))) for i in range(start, stop))
    else:
        stream = label_frames(scene, start, stop, coarse, context, shared)
    prev = None
    done = 0
    tracker, last = Tracker(), None  # tracks for a model run on the fly (files have theirs)
    for i, lab in stream:
        if prev is not None and prev[0] in frames:
            j, lab0 = prev
            pair = scene.pair(j)
            state = frame_state(
                j, pair, lab0, lab, model, shared.pop_frame(lab0.timestamp_ns), region,
                prediction=predictions(j, pair) if predictions else None,
            )  # fmt: skip
            p = state.prediction
            if p is not None and p.track is None:
                if last is not None and j != last + 1:  # a gap in the frames: tracks restart
                    tracker = Tracker()
                fr = FrameInstances(pair.frame0.points, p.flow, p.instance, p.ego_motion,
                                    pair.dt_s)  # fmt: skip
                state = dataclasses.replace(
                    state, prediction=dataclasses.replace(p, track=tracker.step(fr))
                )
                last = j
            done += 1
            if progress:
                progress(done, len(wanted))
            yield state
        elif prev is not None:
            shared.drop_frame(prev[1].timestamp_ns)
        prev = (i, lab)
