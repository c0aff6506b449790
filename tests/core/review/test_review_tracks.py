"""Failure tracks: ground-truth ids over consecutive frames, linking by flow without
them, the track severity and the stable ids (known answers on hand-made entries)."""

import math

import numpy as np

from semanticflow_core.review.report import ReviewEntry
from semanticflow_core.review.tracks import EntryFacts, TrackConfig, build_tracks, track_id


def _f(frame, kind="missed", gt=None, c=(0.0, 0.0), move=(0.0, 0.0), sev=1.0, oid=0, side=""):
    e = ReviewEntry(frame, frame * 100, kind, "labels" if not side else "pred-vs-labels", oid,
                    10, sev, 1.0, f"{kind} at {frame}", (c[0], c[1], 0.0), {})  # fmt: skip
    moved = (c[0] + move[0], c[1] + move[1], 0.0)
    return EntryFacts(e, gt, "regular vehicle", 0.0, moved, side)


def test_ground_truth_ids_make_runs_with_at_most_max_gap_missing_frames():
    facts = [_f(i, gt="gt:7", sev=float(i)) for i in (2, 3, 5, 9, 10)] + [_f(3, gt="gt:8")]
    tracks = build_tracks("a.h5", facts, TrackConfig(max_gap=1))
    got = sorted((t.key, t.frames) for t in tracks)
    assert got == [("labels/gt:7", (2, 3, 5)), ("labels/gt:7", (9, 10)), ("labels/gt:8", (3,))]
    strict = build_tracks("a.h5", facts, TrackConfig(max_gap=0))
    assert sorted(t.frames for t in strict if t.key == "labels/gt:7") == [(2, 3), (5,), (9, 10)]
    t = next(t for t in tracks if t.frames == (9, 10))
    assert t.worst.frame == 10 and t.severity == 10.0 * math.log2(3)
    assert t.points == 20 and (t.first, t.last) == (9, 10)
    assert t.id == track_id("a.h5", "missed", "labels/gt:7", 9)
    assert [x.key for x in tracks][0] == "labels/gt:7" and tracks[0].frames == (9, 10)


def test_linking_follows_the_flow_and_keeps_two_objects_apart():
    # object A drives +3 m a frame along x from (0, 0); object B stands at (1.5, 0.5) but
    # its flow says static. A's moved centroid lands on A, B's on B, though A passes B.
    a = [_f(t, c=(3.0 * t, 0.0), move=(3.0, 0.0), oid=1) for t in range(4)]
    b = [_f(t, c=(1.5, 0.5), oid=2) for t in range(4)]
    tracks = build_tracks("s.h5", a + b, TrackConfig(link_radius_m=1.0))
    chains = sorted(tuple(f.entry.object_id for f in t.entries) for t in tracks)
    assert chains == [(1, 1, 1, 1), (2, 2, 2, 2)]
    # without the flow A's next centroid is 3 m away: four one-frame tracks
    still = [_f(t, c=(3.0 * t, 0.0), oid=1) for t in range(4)]
    assert len(build_tracks("s.h5", still, TrackConfig(link_radius_m=1.0))) == 4
    # another kind never joins: the same place, a different failure
    mixed = a[:2] + [_f(2, kind="split", c=(6.0, 0.0), oid=1)]
    assert sorted(len(t.entries) for t in build_tracks("s.h5", mixed)) == [1, 2]


def test_model_moving_static_points_rank_first_and_ids_are_stable():
    big = [_f(t, kind="false_dynamic", gt="gt:3", sev=9.0) for t in range(3)]
    moves = [_f(0, kind="disagree_flow", sev=2.0, side="model moves", oid=4)]
    other = [_f(0, kind="disagree_flow", sev=5.0, side="ψ moves", c=(9.0, 9.0), oid=5)]
    tracks = build_tracks("k.h5", big + moves + other)
    assert [t.kind for t in tracks] == ["disagree_flow", "false_dynamic", "disagree_flow"]
    assert tracks[0].tier == 0 and tracks[0].key == "pred-vs-labels/model moves/link:4@0,0"
    again = build_tracks("k.h5", list(reversed(big + moves + other)))
    assert [t.id for t in again] == [t.id for t in tracks]
    assert len({t.id for t in tracks}) == 3 and all(len(t.id) == 12 for t in tracks)
    assert np.isclose(tracks[1].severity, 9.0 * 2)


def test_the_model_s_own_tracks_group_its_failures_where_linking_would_not():
    """A prediction file with tracks (infer writes them): entries about the model on one
    track form one failure track, though the object jumps 6 m between frames (beyond
    any link radius); without the tracks, the linking keeps them apart."""
    from semanticflow_core.review.frame import ReviewFrame
    from semanticflow_core.review.tracks import entry_facts

    def entry(frame, x):
        return ReviewEntry(frame, frame * 100, "disagree_dynamic", "pred-vs-labels", 3, 10,
                           1.0, 1.0, "why", (x, 0.0, 0.0), {"side": "prediction"},
                           indices=np.arange(10))  # fmt: skip

    def frame(i, track):
        n = 12
        z = np.zeros(n, bool)
        return ReviewFrame(i, i * 100, np.zeros((n, 3), np.float32), ~z, z, np.zeros(n, int),
                           pred_track=track)  # fmt: skip

    on_7 = np.r_[np.full(10, 7), 0, 0]
    facts = [entry_facts(entry(t, 6.0 * t), frame(t, on_7), None) for t in range(3)]
    assert [f.track_key for f in facts] == ["track:7"] * 3
    (tr,) = build_tracks("s.h5", facts, TrackConfig(link_radius_m=2.0))
    assert tr.key == "pred-vs-labels/track:7" and tr.frames == (0, 1, 2)
    old = [entry_facts(entry(t, 6.0 * t), frame(t, None), None) for t in range(3)]
    assert len(build_tracks("s.h5", old, TrackConfig(link_radius_m=2.0))) == 3
    half = np.r_[np.full(4, 7), np.zeros(8, int)]  # under half of the entry on a track
    assert entry_facts(entry(0, 0.0), frame(0, half), None).track_key is None
