"""The label-failure review: hand-made frames with known answers, and the real coarse
labels of sample_logs/scene_000.h5 checked against direct metrics."""

import math

import numpy as np
import pytest

from semanticflow_core.coarse.labels_file import open_labels
from semanticflow_core.coarse.pipeline import FrameLabels
from semanticflow_core.data import Frame, FramePair, SceneWriter, open_scene
from semanticflow_core.errors import InputError
from semanticflow_core.eval.objects import dynamic_objects
from semanticflow_core.eval.segmentation import binary_counts, iou_matrix
from semanticflow_core.review.frame import connected_segments, review_inputs
from semanticflow_core.review.kinds import review_frame
from semanticflow_core.review.report import GT_KINDS, ReviewConfig, rank, severity
from semanticflow_core.review.scene import ReviewInputs, review_scene
from tests.conftest import toy_frame
from tests.review_sample import sample4

CFG = ReviewConfig()


def _box(center, size, n, seed):
    rng = np.random.default_rng(seed)
    return (np.asarray(center) + rng.uniform(-0.5, 0.5, (n, 3)) * np.asarray(size)).astype(
        np.float32
    )


# A wall 20 m ahead, car 7 (10 m/s along x) and car 8 (5 m/s along y), a static blob G.
WALL = (_box((20, 0, 1), (0.3, 8, 2), 150, 0), (0, 0, 0), 0)
CAR7 = (_box((10, 5, 0.8), (4, 2, 1.5), 100, 1), (1.0, 0, 0), 7)
CAR8 = (_box((10, -5, 0.8), (4, 2, 1.5), 60, 2), (0, 0.5, 0), 8)
BLOB = (_box((0, 15, 1), (1, 1, 1), 40, 3), (0, 0, 0), 0)


def _frame(parts, psi, cluster, pred_flow=None, pred_label=None, gt=True, index=0):
    """Review inputs of a frame made of ``parts`` (points, flow, instance), identity ego."""
    pts = np.concatenate([p for p, _, _ in parts])
    n = len(pts)
    flow = np.concatenate([np.tile(np.float32(f), (len(p), 1)) for p, f, _ in parts])
    inst = np.concatenate([np.full(len(p), i, np.int32) for p, _, i in parts])
    ts = 1_000_000_000 * (index + 1)
    kw = dict(flow=flow, flow_valid=np.ones(n, bool), instance_id=inst) if gt else {}
    f0 = Frame(points=pts, timestamp_ns=ts, pose=np.eye(4), ground_mask=np.zeros(n, bool), **kw)
    f1 = Frame(points=pts, timestamp_ns=ts + 100_000_000, pose=np.eye(4))
    cluster = np.asarray(cluster, np.int32)
    lab = FrameLabels(ts, np.zeros(n, bool), np.asarray(psi, np.uint8), cluster, cluster, np.eye(4))
    return review_inputs(index, FramePair.from_frames(f0, f1), lab, pred_flow, pred_label)


def _parts_mask(parts, *chosen):
    return np.concatenate([np.full(len(p[0]), any(p is c for c in chosen)) for p in parts])


def _ids(parts, mapping):
    return np.concatenate([np.full(len(p[0]), mapping.get(id(p), 0), np.int64) for p in parts])


def test_a_missed_object_of_100_points():
    parts = [WALL, CAR7]
    n = 250
    (e,) = review_frame(_frame(parts, np.zeros(n), np.zeros(n)), CFG)
    assert (e.kind, e.source, e.object_id, e.points) == ("missed", "labels", 7, 100)
    assert e.details["share_missed"] == 1.0 and e.details["speed_mps"] == pytest.approx(10.0)
    assert e.severity == pytest.approx(math.log2(101))
    assert np.allclose(e.centroid, CAR7[0].mean(axis=0), atol=1e-4)
    assert "moving object 7 (100 points, 10.0 m/s" in e.reason and "100% of its points" in e.reason


def test_a_static_wall_in_psi_is_false_dynamic():
    parts = [WALL, CAR7]
    psi = np.ones(250)
    cluster = _ids(parts, {id(WALL): 3, id(CAR7): 1})
    (e,) = review_frame(_frame(parts, psi, cluster), CFG)
    assert (e.kind, e.object_id, e.points, e.badness) == ("false_dynamic", 3, 150, 1.0)
    assert e.details["range_m"] == pytest.approx(20.0, abs=0.3)
    assert "150 ψ-dynamic points" in e.reason and "static background" in e.reason


def test_an_object_split_in_two_clusters():
    parts = [CAR7]
    cluster = np.r_[np.ones(50), np.full(50, 2)]
    (e,) = review_frame(_frame(parts, np.ones(100), cluster), CFG)
    assert (e.kind, e.object_id, e.points, e.badness) == ("split", 7, 50, 0.5)
    assert e.severity == pytest.approx(0.5 * math.log2(51))
    assert e.details["pieces"] == 2 and e.details["best_iou"] == 0.5
    assert "split over 2 clusters: 1 (50%), 2 (50%)" in e.reason


def test_two_objects_in_one_cluster_are_merged():
    parts = [CAR7, CAR8]
    (e,) = review_frame(_frame(parts, np.ones(160), np.ones(160)), CFG)
    assert (e.kind, e.object_id, e.points) == ("merged", 1, 60)
    assert e.badness == pytest.approx(60 / 160)
    assert "covers 2 moving objects: 7 (100 points, 100% of it), 8 (60 points" in e.reason


def test_flow_outliers_on_an_object_and_on_the_background():
    parts = [WALL, CAR7, BLOB]
    psi = _parts_mask(parts, CAR7)
    pred = np.zeros((290, 3), np.float32)
    pred[_parts_mask(parts, BLOB)] = (0.5, 0, 0)  # a static blob predicted to move 5 m/s
    label = _ids(parts, {id(CAR7): 1})
    got = review_frame(_frame(parts, psi, psi.astype(int), pred, label), CFG)
    rows = [(e.kind, e.source, e.object_id, e.points, round(e.badness, 6)) for e in got]
    assert sorted(rows) == sorted(
        [
            ("missed", "pred", 7, 100, 1.0),  # car 7's predicted flow is zero
            ("flow_outlier", "pred", 7, 100, 1.0),  # EPE 1.0 m = epe_severe_m
            ("false_dynamic", "pred", 0, 40, 1.0),  # the blob moves in the prediction
            ("flow_outlier", "pred", 0, 40, 0.5),  # EPE 0.5 m on the blob
        ]
    )
    out = next(e for e in got if e.kind == "flow_outlier" and e.object_id == 7)
    assert out.details["mean_epe_m"] == pytest.approx(1.0)
    assert "off by 1.00 m on average" in out.reason


def test_without_ground_truth_the_model_is_compared_with_the_labels():
    parts = [WALL, CAR7]
    psi = _parts_mask(parts, CAR7)
    label = _ids(parts, {id(WALL): 5})  # the model: the wall moves as instance 5, car static
    x = _frame(parts, psi, psi.astype(int), np.zeros((250, 3), np.float32), label, gt=False)
    got = review_frame(x, CFG)
    rows = sorted((e.kind, e.object_id, e.points, e.details["side"]) for e in got)
    assert rows == [
        ("disagree_dynamic", 1, 100, "cluster"),
        ("disagree_dynamic", 5, 150, "prediction"),
        ("disagree_flow", 1, 100, "ψ moves"),
    ]
    assert all(
        e.source == "pred-vs-labels" and e.reason.startswith("no ground truth: ") for e in got
    )
    # A ψ cluster split over two predicted segments (that move with it) disagrees on instances.
    flow = np.tile(np.float32((1, 0, 0)), (100, 1))
    label = np.r_[np.full(50, 2), np.full(50, 3)]
    (e,) = review_frame(_frame([CAR7], np.ones(100), np.ones(100), flow, label, gt=False), CFG)
    assert (e.kind, e.object_id, e.points, e.badness) == ("disagree_instance", 1, 50, 0.5)
    assert "split over 2 predicted segments" in e.reason
    # Neither ground truth nor predictions: nothing to compare.
    assert review_frame(_frame(parts, psi, psi.astype(int), gt=False), CFG) == []


def test_connected_segments_and_ranking():
    pts = np.r_[_box((0, 0, 0), (1, 1, 1), 30, 0), _box((5, 0, 0), (1, 1, 1), 30, 1)]
    mask = np.ones(60, bool)
    mask[0] = False
    seg = connected_segments(pts, mask, 0.5)
    assert seg[0] == 0 and len(set(seg[1:30])) == 1 and len(set(seg[30:])) == 1
    assert seg[1] != seg[30] and seg[1:].min() >= 1
    a = review_frame(_frame([WALL, CAR7], np.zeros(250), np.zeros(250), index=0), CFG)
    b = review_frame(_frame([CAR7, CAR8], np.ones(160), np.ones(160), index=1), CFG)
    rep = rank(a + b, [(0, 1, True), (1, 2, True), (2, 3, True)], "s.h5", "l.h5", None, CFG)
    assert [e.kind for e in rep.entries] == ["missed", "merged"]
    assert [(f.frame, f.entries) for f in rep.frames] == [(0, 1), (1, 1), (2, 0)]
    assert rep.frames[0].score == pytest.approx(math.log2(101))
    assert rep.frames[1].counts == {"merged": 1} and rep.frames[2].score == 0.0
    assert rep.to_json()["entries"][0]["id"] == 7


def test_config_bounds_and_invariants():
    with pytest.raises(InputError, match="epe_severe_m"):
        ReviewConfig(epe_threshold_m=0.5, epe_severe_m=0.4)
    with pytest.raises(InputError, match="missed_share: must be > 0.0"):
        ReviewConfig(missed_share=0.0)
    assert severity(2.0, 3) == 2.0  # badness is clipped to 1: log2(4) = 2


def test_review_needs_ground_truth_or_predictions(tmp_path):
    path = tmp_path / "nogt.h5"
    with SceneWriter(path) as w:
        for i in range(3):
            w.add(toy_frame(i * 100_000_000, flow=None, flow_valid=None, instance_id=None))
    with pytest.raises(InputError, match="review needs ground truth or --pred"):
        review_scene(open_scene(path))


# -- the real coarse labels of the sample scene ------------------------------------------


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    scene_path, labels_path = sample4(tmp_path_factory)
    scene = open_scene(scene_path)
    labels = open_labels(labels_path, scene)
    return scene, labels, review_scene(scene, CFG, ReviewInputs(labels))


def test_real_entries_agree_with_direct_metrics(real):
    scene, labels, rep = real
    assert sorted(f.frame for f in rep.frames) == [0, 1, 2] and rep.entries
    assert {e.kind for e in rep.entries} <= set(GT_KINDS) - {"flow_outlier"}
    assert all(e.source == "labels" for e in rep.entries)
    assert {"missed", "split"} <= {e.kind for e in rep.entries}  # the checks below bite
    assert [e.severity for e in rep.entries] == sorted(
        (e.severity for e in rep.entries), reverse=True
    )
    for f in rep.frames:
        pair, lab = scene.pair(f.frame), labels.frame(f.frame)
        scored = pair.frame0.valid_flow_mask() & ~lab.ground
        gt_dyn = pair.dynamic_mask() & scored
        objects = dynamic_objects(pair)
        psi = lab.dufo.astype(bool)
        mine = [e for e in rep.entries if e.frame == f.frame]
        assert f.score == pytest.approx(sum(e.severity for e in mine))
        counts = binary_counts(psi[scored], gt_dyn[scored])
        assert sum(e.points for e in mine if e.kind == "false_dynamic") <= counts.fp
        assert sum(e.points for e in mine if e.kind == "missed") <= counts.fn
        # Missed objects: those (>= 50 points) with at least half and 20 points outside ψ.
        expect = set()
        for o in np.unique(objects[scored & (objects > 0)]):
            m = scored & (objects == o)
            out = int((m & ~psi).sum())
            if m.sum() >= 50 and out / m.sum() >= 0.5 and out >= 20:
                expect.add(int(o))
        assert {e.object_id for e in mine if e.kind == "missed"} == expect
        p_ids, g_ids, _, iou = iou_matrix(lab.cluster[scored], objects[scored])
        for e in mine:
            assert e.points == len(e.affected) and set(e.affected) <= set(e.indices)
            assert np.allclose(e.centroid, pair.frame0.points[e.indices].mean(axis=0), atol=1e-3)
            if e.kind == "missed":  # no cluster can match it at IoU >= 0.5 (F1's false negative)
                assert iou[:, list(g_ids).index(e.object_id)].max(initial=0) < 0.5
            if e.kind == "split":
                best = iou[:, list(g_ids).index(e.object_id)].max()
                assert e.details["best_iou"] == pytest.approx(best)


def test_real_perfect_and_ego_only_predictions(real):
    scene, labels, rep = real
    for f in rep.frames:
        pair, lab = scene.pair(f.frame), labels.frame(f.frame)
        labels_only = review_frame(review_inputs(f.frame, pair, lab), CFG)
        perfect = review_inputs(f.frame, pair, lab, pair.frame0.flow, dynamic_objects(pair))
        got = review_frame(perfect, CFG)
        assert [e.reason for e in got] == [e.reason for e in labels_only]  # no 'pred' entry
        ego = pair.ego_flow().astype(np.float32)
        got = review_frame(review_inputs(f.frame, pair, lab, ego, np.zeros(len(ego))), CFG)
        scored = pair.frame0.valid_flow_mask() & ~lab.ground
        objects = dynamic_objects(pair)
        residual = np.linalg.norm(pair.frame0.flow - ego, axis=1)
        big = [
            o
            for o in np.unique(objects[scored & (objects > 0)])
            if (scored & (objects == o)).sum() >= 50
        ]
        missed = {e.object_id for e in got if e.source == "pred" and e.kind == "missed"}
        assert big and missed == {int(o) for o in big}  # ego-only flow misses every mover
        outliers = {e.object_id for e in got if e.kind == "flow_outlier" and e.object_id in big}
        assert outliers == {int(o) for o in big if residual[scored & (objects == o)].mean() > 0.3}


def test_reasons_name_a_ground_truth_instance_by_what_it_is():
    from semanticflow_core.categories import INDEX
    from semanticflow_core.review.frame import ReviewFrame, describe_instance

    inst = np.array([70, 70, 70, 12, 12, 3, 5, 5, 9])
    names = ["REGULAR_VEHICLE"] * 3 + ["PEDESTRIAN"] * 2 + ["BOLLARD"] + ["BICYCLIST"] * 2
    cat = np.array([INDEX[n] for n in names] + [0])
    dyn = np.array([0, 0, 0, 0, 0, 0, 1, 1, 0], bool)
    n = len(inst)
    x = ReviewFrame(0, 0, np.zeros((n, 3), np.float32), np.ones(n, bool), np.zeros(n, bool),
                    np.zeros(n, np.int64), gt_dynamic=dyn, gt_instance=inst,
                    gt_category=cat)  # fmt: skip
    every = np.arange(n)
    assert describe_instance(x, 70, every) == "parked regular vehicle 70"
    assert describe_instance(x, 12, every) == "standing pedestrian 12"
    assert describe_instance(x, 3, every) == "static bollard 3"
    assert describe_instance(x, 5, every) == "moving bicyclist 5"
    assert describe_instance(x, 9, every) == "static ground-truth instance 9"


def test_an_object_failing_in_several_frames_is_one_row():
    # car 7 missed in frames 0, 1 and 3; car 7 and car 8 merged into one cluster in frame 2
    missed = [review_frame(_frame([WALL, CAR7], np.zeros(250), np.zeros(250), index=i), CFG)
              for i in (0, 1, 3)]  # fmt: skip
    merged = review_frame(_frame([CAR7, CAR8], np.ones(160), np.ones(160), index=2), CFG)
    entries = [e for m in missed for e in m] + merged
    rep = rank(entries, [(i, i + 1, True) for i in range(4)], "s.h5", "l.h5", None, CFG)
    assert [e.kind for e in rep.entries] == ["missed"] * 3 + ["merged"]
    (car, merge) = rep.top_objects(10)
    assert car.frames == (0, 1, 3) and car.first.object_id == 7 and len(car.entries) == 3
    assert merge.frames == (2,) and merge.first.kind == "merged"
    assert car.severity == max(e.severity for e in car.entries)
    assert rep.top_objects(1) == (car,)


# -- A/B: where model B is worse (or better) than model A -------------------------------


def test_ab_lists_the_object_b_gets_worse_and_better_with_its_numbers():
    from semanticflow_core.review.compare import compare_frame

    parts = [WALL, CAR7, CAR8, BLOB]
    x = _frame(parts, _parts_mask(parts, CAR7, CAR8), np.zeros(350))
    gt = np.concatenate([np.tile(np.float32(f), (len(p), 1)) for p, f, _ in parts])
    a = gt.copy()
    a[_parts_mask(parts, CAR8)] += (0.4, 0, 0)  # A is 0.4 m off on car 8
    b = gt.copy()
    b[_parts_mask(parts, CAR7)] += (0, 0.3, 0)  # B is 0.3 m off on car 7, exact on car 8
    b[_parts_mask(parts, BLOB)] += (0.2, 0, 0)  # and moves the static blob
    worse = compare_frame(x, a, b, gt, CFG)
    assert [(e.kind, e.object_id) for e in worse] == [("worse", 7), ("worse", 0)]
    car, blob = worse
    assert car.points == 100 and car.details["delta_m"] == pytest.approx(0.3, abs=1e-5)
    assert car.severity == pytest.approx(0.3 * math.log2(101), rel=1e-4)
    assert "mean EPE 0.30 m with B against 0.00 m with A (+0.30 m)" in car.reason
    assert blob.points == 40 and "static background" in blob.reason  # not an instance: a segment
    better = compare_frame(x, a, b, gt, CFG, improved=True)
    assert [(e.kind, e.object_id, e.points) for e in better] == [("better", 8, 60)]
    assert better[0].details["delta_m"] == pytest.approx(-0.4, abs=1e-5)
    # the same model against itself: nothing to list
    assert compare_frame(x, a, a.copy(), gt, CFG) == []


def test_ab_without_ground_truth_lists_where_the_flows_differ():
    from semanticflow_core.review.compare import compare_frame

    parts = [WALL, CAR7, BLOB]
    x = _frame(parts, _parts_mask(parts, CAR7), np.zeros(290), gt=False)
    a = np.zeros((290, 3), np.float32)
    b = a.copy()
    b[_parts_mask(parts, CAR7)] = (0.5, 0, 0)
    got = compare_frame(x, a, b, None, CFG)
    assert [(e.kind, e.points) for e in got] == [("differs", 100)]
    assert got[0].details["mean_diff_m"] == pytest.approx(0.5)
    assert "no ground truth to say which is right" in got[0].reason
