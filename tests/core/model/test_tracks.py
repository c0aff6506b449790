"""Tracks from the flow (model/tracks.py) and their scores (eval/tracking.py), on
hand-built sequences with known answers: two objects that cross, and one missed for a
frame that comes back."""

from __future__ import annotations

import numpy as np
import pytest

from semanticflow_core.eval.tracking import tracking_scores
from semanticflow_core.model.tracks import (
    FrameInstances,
    TrackingConfig,
    centroid_tracks,
    flow_tracks,
)

RNG = np.random.default_rng(0)
BOX = RNG.uniform(-0.3, 0.3, (120, 3))  # one object's points about its centre


def _sequence(paths: list[list[tuple[float, float] | None]], ids_per_frame=None):
    """Frames of static-sensor objects: ``paths[o][t]`` the centre of object o at frame t
    (None: not segmented that frame, its points still there as background). Returns the
    frames (true flow to the next centre) and the ground-truth ids per frame (o + 1)."""
    frames, gt = [], []
    n_frames = len(paths[0])
    for t in range(n_frames):
        pts, flow, inst, g = [], [], [], []
        for o, path in enumerate(paths):
            here = path[t] if path[t] is not None else _between(path, t)
            nxt = _next(path, t)
            c = np.array([here[0], here[1], 0.5])
            pts.append(BOX + c)
            flow.append(np.tile([nxt[0] - here[0], nxt[1] - here[1], 0.0], (len(BOX), 1)))
            label = (ids_per_frame[t][o] if ids_per_frame else o + 1) if path[t] else 0
            inst.append(np.full(len(BOX), label))
            g.append(np.full(len(BOX), o + 1))
        frames.append(FrameInstances(np.vstack(pts), np.vstack(flow), np.concatenate(inst),
                                     np.eye(4), 0.1))  # fmt: skip
        gt.append(np.concatenate(g))
    return frames, gt


def _between(path, t):
    before = next(path[k] for k in range(t, -1, -1) if path[k] is not None)
    after = next(path[k] for k in range(t, len(path)) if path[k] is not None)
    k0 = max(k for k in range(t + 1) if path[k] is not None)
    k1 = min(k for k in range(t, len(path)) if path[k] is not None)
    w = (t - k0) / (k1 - k0)
    return (before[0] + w * (after[0] - before[0]), before[1] + w * (after[1] - before[1]))


def _next(path, t):
    if t + 1 < len(path):
        return path[t + 1] if path[t + 1] is not None else _between(path, t + 1)
    here = path[t] if path[t] is not None else _between(path, t)
    prev = path[t - 1] if path[t - 1] is not None else _between(path, t - 1)
    return (2 * here[0] - prev[0], 2 * here[1] - prev[1])


# A moves +1.2 m a frame along y = 0, B −1.2 m along y = 0.9: from frame 1 to 2 each
# lands 0.9 m from the other's last centroid and 1.2 m from its own.
CROSSING = [[(-1.8, 0.0), (-0.6, 0.0), (0.6, 0.0), (1.8, 0.0)],
            [(1.8, 0.9), (0.6, 0.9), (-0.6, 0.9), (-1.8, 0.9)]]  # fmt: skip
# the instance decoding numbers objects anew each frame: ids swap at random
RENUMBERED = [[1, 2], [2, 1], [1, 2], [2, 1]]


def test_two_crossing_objects_keep_their_tracks_by_the_flow():
    frames, gt = _sequence(CROSSING, RENUMBERED)
    tr = flow_tracks(frames)
    a, b = (gt[0] == 1), (gt[0] == 2)
    assert all(len(np.unique(ids[a])) == 1 for ids in tr.ids)
    assert [int(ids[a][0]) for ids in tr.ids] == [1] * 4
    assert [int(ids[b][0]) for ids in tr.ids] == [2] * 4
    s = tracking_scores(gt, tr.ids)
    assert s.s_assoc == pytest.approx(1.0) and s.id_switches == 0 and s.object_frames == 8
    assert [t.frames for t in tr.tracks] == [(0, 1, 2, 3), (0, 1, 2, 3)]
    assert tr.tracks[0].mean_speed_mps == pytest.approx(12.0)  # 1.2 m a 0.1 s frame


def test_the_centroid_baseline_swaps_them_where_they_cross():
    """Worked by hand: from frame 1 to 2 the swap costs 0.9 + 0.9 m against 1.2 + 1.2 m,
    so each object changes track once; each track then holds half of each object, and
    S_assoc = 2 · ½ · ⅓ = ⅓."""
    frames, gt = _sequence(CROSSING, RENUMBERED)
    s = tracking_scores(gt, centroid_tracks(frames).ids)
    assert s.id_switches == 2 and s.switches_per_100 == pytest.approx(25.0)
    assert s.s_assoc == pytest.approx(1 / 3)
    assert s.s_cls == pytest.approx(1.0)  # every object point is on some track


def test_an_object_missed_for_a_frame_comes_back_with_its_id():
    """Seen in frames 0, 1, 3, 4, missed (not segmented) in 2: within max_gap the track
    waits, moved on by its own motion. S_assoc: the track holds 4/5 of the object and
    nothing else, IoU 0.8, so 0.8 · 0.8 = 0.64; without the gap, two tracks of 2/5
    each: 2 · 0.4 · 0.4 = 0.32 and one switch."""
    path = [[(0.0, 0.0), (1.0, 0.0), None, (3.0, 0.0), (4.0, 0.0)]]
    frames, gt = _sequence(path)
    tr = flow_tracks(frames)
    assert [set(np.unique(ids).tolist()) for ids in tr.ids] == [{1}, {1}, {0}, {1}, {1}]
    s = tracking_scores(gt, tr.ids)
    assert s.s_assoc == pytest.approx(0.64) and s.id_switches == 0
    no_gap = flow_tracks(frames, TrackingConfig(max_gap=0))
    assert [set(np.unique(ids).tolist()) for ids in no_gap.ids] == [{1}, {1}, {0}, {2}, {2}]
    s0 = tracking_scores(gt, no_gap.ids)
    assert s0.s_assoc == pytest.approx(0.32) and s0.id_switches == 1


def test_scores_of_a_perfect_and_of_an_empty_prediction():
    frames, gt = _sequence(CROSSING)
    perfect = tracking_scores(gt, gt)
    assert (perfect.s_assoc, perfect.s_cls, perfect.lstq) == (1.0, 1.0, 1.0)
    none = tracking_scores(gt, [np.zeros_like(g) for g in gt])
    assert none.s_assoc == 0.0 and none.s_cls == 0.0 and none.id_switches == 0


def test_an_object_under_50_points_in_a_frame_is_ignored_there():
    """The 4D panoptic rule: a far object of 30 points is left out of both sides, so a
    track that misses it costs nothing; at 120 points the same miss halves S_assoc."""
    big = np.r_[np.full(120, 1), np.full(120, 2)]
    small = np.r_[np.full(120, 1), np.full(30, 2)]
    only_first = lambda g: np.where(g == 1, 7, 0)  # noqa: E731
    assert tracking_scores([small], [only_first(small)]).s_assoc == pytest.approx(1.0)
    assert tracking_scores([small], [only_first(small)]).objects == 1
    assert tracking_scores([big], [only_first(big)]).s_assoc == pytest.approx(0.5)


def test_a_merge_of_the_decoding_is_split_between_the_tracks_that_land_on_it():
    """Two cars side by side, 1 m apart, both 1 m a frame; in frame 2 the decoding makes
    them one instance. Both tracks' moved points land on it whole, so its points go each
    to the nearer track: every object keeps its one track. The centroid baseline gives
    the merged instance one track and one object's frame to the other's."""
    side_by_side = [[(float(t), 0.0) for t in range(5)], [(float(t), 1.0) for t in range(5)]]
    ids = [[1, 2], [1, 2], [1, 1], [1, 2], [1, 2]]  # frame 2: one instance
    frames, gt = _sequence(side_by_side, ids)
    tr = flow_tracks(frames)
    s = tracking_scores(gt, tr.ids)
    assert s.s_assoc == pytest.approx(1.0) and s.id_switches == 0
    a, b = gt[2] == 1, gt[2] == 2
    assert set(tr.ids[2][a]) == {1} and set(tr.ids[2][b]) == {2}
    base = tracking_scores(gt, centroid_tracks(frames).ids)
    assert base.s_assoc < 0.8
