import itertools

import numpy as np
import pytest

from semanticflow_core.errors import InputError
from semanticflow_core.eval.segmentation import (
    average_precision,
    binary_counts,
    iou_matrix,
    match_instances,
    mean_iou,
    rand_index,
)


def test_matching_by_hand():
    # gt: object 1 = points 0-9, object 2 = 10-19, object 3 (small, 3 points) = 20-22.
    gt = np.array([1] * 10 + [2] * 10 + [3] * 3 + [0] * 7)
    # pred: A covers object 1 exactly; B covers 10-13 only (IoU 0.4, a miss);
    # C covers the small object exactly (ignored, not a false positive); D is spurious.
    pred = np.array([5] * 10 + [6] * 4 + [0] * 6 + [7] * 3 + [8] * 2 + [0] * 5)
    m = match_instances(pred, gt, min_gt_points=5)
    assert m.tp == 1 and m.num_gt == 2 and m.num_pred == 3  # A, B, D counted
    assert m.precision == 1 / 3 and m.recall == 0.5
    assert np.isclose(m.f1, 2 * 1 / (3 + 2))
    assert np.isclose(m.pq, 1.0 / (1 + 0.5 * 2 + 0.5 * 1))


def test_iou_exactly_half_matches():
    gt = np.array([1, 1, 0, 0])
    pred = np.array([2, 2, 2, 2])  # IoU 2/4
    assert match_instances(pred, gt, min_gt_points=1).tp == 1


def test_rand_index_against_brute_force():
    rng = np.random.default_rng(0)
    for _ in range(5):
        a, b = rng.integers(0, 4, 40), rng.integers(0, 3, 40)
        pairs = list(itertools.combinations(range(40), 2))
        agree = sum((a[i] == a[j]) == (b[i] == b[j]) for i, j in pairs)
        assert np.isclose(rand_index(a, b), agree / len(pairs))
    assert rand_index(np.array([1, 1, 2]), np.array([7, 7, 9])) == 1.0


def test_rand_index_scales_without_an_nxn_matrix():
    n = 200_000
    a = np.arange(n) % 7
    assert rand_index(a, a.copy()) == 1.0


def test_binary_counts():
    c = binary_counts(np.array([1, 1, 0, 0], bool), np.array([1, 0, 1, 0], bool))
    assert (c.tp, c.fp, c.fn) == (1, 1, 1) and c.iou == 1 / 3


# --- average precision (COCO 101-point) and Hungarian mIoU ------------------------------


def test_iou_matrix_against_brute_force():
    rng = np.random.default_rng(1)
    pred, gt = rng.integers(0, 5, 300), rng.integers(0, 4, 300)
    p_ids, g_ids, g_size, iou = iou_matrix(pred, gt)
    assert p_ids.tolist() == [1, 2, 3, 4] and g_ids.tolist() == [1, 2, 3]
    for i, p in enumerate(p_ids):
        for j, g in enumerate(g_ids):
            a, b = pred == p, gt == g
            assert np.isclose(iou[i, j], (a & b).sum() / (a | b).sum())
            assert g_size[j] == b.sum()


def test_ap_perfect_predictions_is_one():
    gt1 = np.array([1] * 60 + [2] * 70 + [0] * 10)
    gt2 = np.array([5] * 80 + [0] * 20)
    frames = [
        (np.where(gt1 == 1, 7, np.where(gt1 == 2, 3, 0)), {7: 0.9, 3: 0.2}, gt1),
        (np.where(gt2 == 5, 1, 0), {1: 0.5}, gt2),
    ]
    assert average_precision(frames) == 1.0


def test_ap_one_tp_one_fp_by_hand():
    gt = np.array([1] * 60 + [0] * 60)
    pred = np.array([2] * 60 + [3] * 60)  # 2 matches object 1 exactly, 3 is spurious
    # FP ranked first: precision [0, 1/2], recall [0, 1]. Made monotone: [1/2, 1/2]; every
    # recall threshold 0..1 reads 1/2, so AP = 0.5.
    assert np.isclose(average_precision([(pred, {2: 0.8, 3: 0.9}, gt)]), 0.5)
    # TP ranked first: precision [1, 1/2] at recall [1, 1] -> every threshold reads 1.
    assert np.isclose(average_precision([(pred, {2: 0.9, 3: 0.8}, gt)]), 1.0)


def test_ap_pooled_over_frames_by_hand():
    gt = np.array([1] * 60 + [0] * 60)
    hit, miss = np.array([4] * 60 + [0] * 60), np.array([0] * 60 + [4] * 60)
    # Ranked: TP (0.9, frame 1), FP (0.8, frame 2), TP (0.7, frame 3); 2 objects counted
    # (frame 2 has none). precision [1, 1/2, 2/3], recall [1/2, 1/2, 1];
    # monotone precision [1, 2/3, 2/3]. Recalls 0..0.50 (51 thresholds) read 1, recalls
    # 0.51..1 (50 thresholds) read 2/3.
    frames = [
        (hit, {4: 0.9}, gt),
        (miss, {4: 0.8}, np.zeros(120, int)),
        (hit, {4: 0.7}, gt),
    ]
    assert np.isclose(average_precision(frames), (51 * 1.0 + 50 * 2 / 3) / 101)


def test_ap_small_objects_are_ignored():
    # Object 1 is counted (60 points); object 2 has 10 points, below min_gt_points=50.
    gt = np.array([1] * 60 + [2] * 10 + [0] * 30)
    pred = np.array([5] * 60 + [6] * 10 + [0] * 30)
    # 6 (highest score) matches the small object: neither TP nor FP (as an FP ranked first
    # it would make AP 0.5), and object 2 is not a miss.
    assert np.isclose(average_precision([(pred, {5: 0.1, 6: 0.9}, gt)]), 1.0)
    # A spurious 7 ranked between them is an FP: ranked FP, TP -> AP 0.5 (1/3 if 6 were an FP).
    pred7 = np.array([5] * 60 + [6] * 10 + [7] * 30)
    assert np.isclose(average_precision([(pred7, {5: 0.1, 6: 0.9, 7: 0.5}, gt)]), 0.5)
    # With min_gt_points=5 both objects count and both predictions are TPs.
    assert np.isclose(average_precision([(pred, {5: 0.1, 6: 0.9}, gt)], min_gt_points=5), 1.0)
    # With min_gt_points=80 no object counts: AP is undefined.
    assert np.isnan(average_precision([(pred, {5: 0.9, 6: 0.1}, gt)], min_gt_points=80))


def test_ap_higher_score_takes_the_object():
    # Object 1 has 4 points; segments 2 and 3 each cover half of it (IoU exactly 0.5), so
    # both could match. The higher-scored one takes it; the other is an FP ranked below.
    gt = np.array([1, 1, 1, 1])
    pred = np.array([2, 2, 3, 3])
    assert average_precision([(pred, {2: 0.9, 3: 0.1}, gt)], min_gt_points=1) == 1.0
    assert average_precision([(pred, {2: 0.1, 3: 0.9}, gt)], min_gt_points=1) == 1.0
    # Had the lower score taken it: FP ranked first, then TP -> 0.5.


def test_ap_edge_cases():
    gt = np.array([1] * 60 + [0] * 10)
    assert average_precision([(np.zeros(70, int), {}, gt)]) == 0.0  # nothing predicted
    assert np.isnan(average_precision([(np.ones(70, int), {1: 1.0}, np.zeros(70, int))]))
    with pytest.raises(InputError, match="no score"):
        average_precision([(np.ones(70, int), {2: 1.0}, gt)])


def test_miou_hungarian_beats_greedy():
    # Objects A (label 1) and B (label 2), 10 points each. P1 covers 7 of A and 5 of B,
    # P2 the other 3 of A; the other 5 of B are unlabelled.
    gt = np.array([1] * 10 + [2] * 10)
    pred = np.array([1] * 7 + [2] * 3 + [1] * 5 + [0] * 5)
    # IoU(P1, A) = 7/15, IoU(P1, B) = 5/17, IoU(P2, A) = 3/10, IoU(P2, B) = 0.
    # Greedy takes P1-A then P2-B: (7/15 + 0) / 2. Hungarian: P1-B, P2-A.
    assert np.isclose(mean_iou(pred, gt, min_gt_points=1), (5 / 17 + 3 / 10) / 2)


def test_miou_unmatched_and_small_objects():
    gt = np.array([1] * 60 + [2] * 60 + [3] * 5 + [0] * 5)
    # Only object 1 is predicted, by a segment that also spills over the small object 3.
    pred = np.array([9] * 60 + [0] * 60 + [9] * 5 + [0] * 5)
    # Object 3 (5 points < 50) and its points are dropped: IoU(9, 1) = 1; object 2 counts 0.
    assert np.isclose(mean_iou(pred, gt), (1.0 + 0.0) / 2)
    # Counting object 3: IoU(9, 1) = 60/65, IoU with 3 is 5/65, object 2 unmatched.
    assert np.isclose(mean_iou(pred, gt, min_gt_points=1), (60 / 65 + 0 + 0) / 3)
    assert mean_iou(np.zeros(130, int), gt) == 0.0
    assert np.isnan(mean_iou(pred, np.zeros(130, int)))


def test_miou_perfect_and_large():
    n = 1_000_000
    gt = (np.arange(n) // 1000) % 50  # 49 objects and background, no N x N matrix
    assert np.isclose(mean_iou((gt * 7 + 3) % 353 * (gt > 0), gt), 1.0)


def test_one_object_and_no_points_by_hand():
    from semanticflow_core.eval.segmentation import iou_matrix, mean_iou

    gt = np.array([1] * 60 + [0] * 40)
    pred = np.array([2] * 30 + [0] * 70)
    assert mean_iou(pred, gt) == pytest.approx(0.5)  # one object, half of it found
    p, g, sizes, iou = iou_matrix(np.zeros(0, np.int32), np.zeros(0, np.int64))
    assert p.dtype == np.int32 and g.dtype == np.int64 and iou.shape == (0, 0)
