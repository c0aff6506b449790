"""Known-answer tests of the scene-flow metrics; every expected number is worked out here."""

import math

import numpy as np
import pytest

from semanticflow_core.categories import INDEX
from semanticflow_core.errors import InputError
from semanticflow_core.eval.flow import (
    REGION_PRESETS,
    SPEED_BUCKETS_MPS,
    EvalRegionConfig,
    FlowScores,
    accuracy,
    angle_error,
    bucket_table,
    bucketed_epe,
    dynamic_iou,
    ego_flow,
    eval_mask,
    three_way_epe,
)
from semanticflow_core.geometry import make_se3, rot_z

CAR, SIGN, PED = INDEX["REGULAR_VEHICLE"], INDEX["SIGN"], INDEX["PEDESTRIAN"]
ANIMAL = INDEX["ANIMAL"]  # index 1: the first foreground category
X, Z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])


def _scene(residuals, errors, seed=0):
    """Points with a rotating ego motion; gt = ego + residual·x, pred = gt + error·z.

    Residuals lie along x and errors along z, so ||gt - ego|| = residual and
    ||pred - gt|| = error exactly (up to float rounding).
    """
    n = len(residuals)
    pts = np.random.default_rng(seed).uniform(-20, 20, (n, 3))
    ego = ego_flow(pts, make_se3(rot_z(0.05), np.array([1.0, 0.2, 0.0])))
    gt = ego + np.asarray(residuals, float)[:, None] * X
    pred = gt + np.asarray(errors, float)[:, None] * Z
    return pts, pred, gt, ego


def test_ego_flow_moves_points_by_the_transform():
    pts = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 1.0]])
    T = make_se3(rot_z(math.pi / 2), np.array([1.0, 0.0, 0.0]))
    # Rz(90°) maps (1,0,0) -> (0,1,0) and (0,2,1) -> (-2,0,1); then +1 in x.
    expected = np.array([[1.0, 1.0, 0.0], [-1.0, 0.0, 1.0]]) - pts
    assert np.allclose(ego_flow(pts, T), expected)


def test_region_config_presets_and_bounds():
    assert REGION_PRESETS["opensceneflow"].half_extent_m == 35.0
    assert REGION_PRESETS["paper"].half_extent_m == 50.0
    assert REGION_PRESETS["opensceneflow"].exclude_ground
    with pytest.raises(InputError, match="half_extent_m"):
        EvalRegionConfig(half_extent_m=0.5)
    with pytest.raises(InputError, match="dynamic_speed_mps"):
        EvalRegionConfig(dynamic_speed_mps=0.0)


def test_eval_mask_box_valid_and_ground():
    pts = np.array(
        [
            [35.0, -35.0, 0.0],  # on the box edge: in
            [35.1, 0.0, 0.0],  # out in x
            [-10.0, -36.0, 0.0],  # out in y
            [0.0, 0.0, 500.0],  # z does not matter: in
            [1.0, 1.0, 0.0],  # ground
            [2.0, 2.0, 0.0],  # invalid flow
            [40.0, 0.0, 0.0],  # inside the paper's 50 m box only
        ]
    )
    ground = np.array([0, 0, 0, 0, 1, 0, 0], bool)
    valid = np.array([1, 1, 1, 1, 1, 0, 1], bool)
    assert eval_mask(pts, ground, valid).tolist() == [1, 0, 0, 1, 0, 0, 0]
    keep_ground = EvalRegionConfig(exclude_ground=False)
    assert eval_mask(pts, ground, valid, keep_ground).tolist() == [1, 0, 0, 1, 1, 0, 0]
    paper = eval_mask(pts, ground, valid, REGION_PRESETS["paper"])
    assert paper.tolist() == [1, 1, 1, 1, 0, 0, 1]
    assert eval_mask(pts, None, None).tolist() == [1, 0, 0, 1, 1, 1, 0]


def _three_way_case():
    # 3 points per bucket. dt = 0.1 s, so dynamic means a residual of at least 0.05 m.
    residuals = [0, 0, 0] + [0.01, 0.02, 0.0] + [0.5, 0.5, 1.0] + [0.3, 0.0]
    errors = [0.1, 0.2, 0.3] + [0.0, 0.3, 0.6] + [1.0, 2.0, 3.0] + [100.0, 100.0]
    category = np.array([0, 0, 0, ANIMAL, SIGN, CAR, CAR, PED, CAR, 0, CAR])
    mask = np.ones(11, bool)
    mask[10] = False  # a huge error outside the mask
    # point 9: category 0 but dynamic (background-dynamic): in no bucket.
    return residuals, errors, category, mask


def test_three_way_epe_by_hand():
    residuals, errors, category, mask = _three_way_case()
    _, pred, gt, ego = _scene(residuals, errors)
    r = three_way_epe(pred, gt, ego, category, mask, dt_s=0.1)
    assert (r["n_bs"], r["n_fs"], r["n_fd"]) == (3, 3, 3)
    assert np.isclose(r["bs"], 0.2) and np.isclose(r["fs"], 0.3) and np.isclose(r["fd"], 2.0)
    assert np.isclose(r["three_way"], (0.2 + 0.3 + 2.0) / 3)


def test_three_way_threshold_scales_with_dt():
    # A residual of 0.07 m is dynamic at 10 Hz (>= 0.05 m) but static at 5 Hz (< 0.1 m).
    _, pred, gt, ego = _scene([0.07, 0.0], [0.4, 0.2])
    cat = np.array([CAR, CAR])
    fast = three_way_epe(pred, gt, ego, cat, None, dt_s=0.1)
    slow = three_way_epe(pred, gt, ego, cat, None, dt_s=0.2)
    assert (fast["n_fs"], fast["n_fd"]) == (1, 1) and np.isclose(fast["fd"], 0.4)
    assert (slow["n_fs"], slow["n_fd"]) == (2, 0) and np.isclose(slow["fs"], 0.3)
    # An empty bucket is NaN and left out of the 3-way mean.
    assert math.isnan(slow["fd"]) and math.isnan(slow["bs"])
    assert np.isclose(slow["three_way"], 0.3)
    lenient = EvalRegionConfig(dynamic_speed_mps=1.0)  # 0.1 m at 10 Hz
    assert three_way_epe(pred, gt, ego, cat, None, 0.1, lenient)["n_fd"] == 0


def test_flow_scores_frame_average_and_pooled():
    nan = float("nan")
    s = FlowScores()
    s.add({"bs": 0.2, "n_bs": 3, "fs": 0.1, "n_fs": 1, "fd": nan, "n_fd": 0})
    s.add({"bs": 0.5, "n_bs": 1, "fs": 0.3, "n_fs": 3, "fd": 1.0, "n_fd": 2})
    out = s.summary()
    assert out["frames"] == 2 and (out["n_bs"], out["n_fs"], out["n_fd"]) == (4, 4, 2)
    assert np.isclose(out["bs"], (0.2 + 0.5) / 2)
    assert np.isclose(out["pooled_bs"], (0.2 * 3 + 0.5) / 4)
    assert np.isclose(out["fs"], 0.2) and np.isclose(out["pooled_fs"], (0.1 + 0.9) / 4)
    # fd only exists in frame 2: the empty frame is not averaged in as 0.
    assert np.isclose(out["fd"], 1.0) and np.isclose(out["pooled_fd"], 1.0)
    assert np.isclose(out["three_way"], (0.35 + 0.2 + 1.0) / 3)
    assert np.isclose(out["pooled_three_way"], (0.275 + 0.25 + 1.0) / 3)
    assert math.isnan(FlowScores().summary()["three_way"])


def test_flow_scores_accept_three_way_results():
    residuals, errors, category, mask = _three_way_case()
    _, pred, gt, ego = _scene(residuals, errors)
    s = FlowScores()
    s.add(three_way_epe(pred, gt, ego, category, mask, 0.1))
    assert np.isclose(s.summary()["three_way"], (0.2 + 0.3 + 2.0) / 3)


def test_speed_bucket_edges():
    assert len(SPEED_BUCKETS_MPS) == 52 and SPEED_BUCKETS_MPS[-1] == math.inf
    assert SPEED_BUCKETS_MPS[:4] == (0.0, 0.4, 0.8, 1.2) and SPEED_BUCKETS_MPS[-2] == 20.0
    assert np.allclose(np.diff(SPEED_BUCKETS_MPS[:-1]), 0.4)


def _bucketed_case():
    # dt = 0.1 s: speed (m/s) = 10 x residual (m).
    residuals = [0.01, 0.02]  # CAR, static bucket [0, 0.4) m/s
    errors = [0.02, 0.04]  # -> static 0.03
    residuals += [0.09, 0.11]  # CAR, 0.9 and 1.1 m/s: bucket [0.8, 1.2)
    errors += [0.01, 0.03]  # -> 0.02 / 0.1 = 0.2
    residuals += [1.02]  # CAR, 10.2 m/s: bucket [10.0, 10.4)
    errors += [0.51]  # -> 0.51 / 1.02 = 0.5
    residuals += [0.0]  # PEDESTRIAN, static, error 0.1
    errors += [0.1]
    residuals += [0.0, 0.1]  # BACKGROUND: all static, even the one moving 1 m/s
    errors += [0.2, 0.4]  # -> 0.3
    residuals += [0.5, 0.0]  # a SIGN (no meta-class) and a masked-out CAR
    errors += [50.0, 50.0]
    category = np.array([CAR] * 5 + [PED, 0, 0, SIGN, CAR])
    mask = np.ones(10, bool)
    mask[9] = False
    return residuals, errors, category, mask


def test_bucketed_epe_by_hand():
    residuals, errors, category, mask = _bucketed_case()
    _, pred, gt, ego = _scene(residuals, errors)
    r = bucketed_epe(pred, gt, ego, category, mask, dt_s=0.1)
    assert set(r) == {"BACKGROUND", "CAR", "OTHER_VEHICLES", "PEDESTRIAN", "WHEELED_VRU", "MEAN"}
    assert np.allclose(r["CAR"], (0.03, (0.2 + 0.5) / 2))
    assert np.isclose(r["PEDESTRIAN"][0], 0.1) and math.isnan(r["PEDESTRIAN"][1])
    assert np.isclose(r["BACKGROUND"][0], 0.3) and math.isnan(r["BACKGROUND"][1])
    assert all(math.isnan(v) for v in r["OTHER_VEHICLES"] + r["WHEELED_VRU"])
    assert np.allclose(r["MEAN"], ((0.3 + 0.03 + 0.1) / 3, 0.35))


def test_bucket_tables_pool_count_weighted():
    residuals, errors, category, mask = _bucketed_case()
    _, pred, gt, ego = _scene(residuals, errors)
    a = bucket_table(pred[:5], gt[:5], ego[:5], category[:5], None, 0.1)
    b = bucket_table(pred[5:], gt[5:], ego[5:], category[5:], mask[5:], 0.1)
    whole = bucketed_epe(pred, gt, ego, category, mask, 0.1)
    pooled = (a + b).scores()
    for k in whole:
        assert np.allclose(pooled[k], whole[k], equal_nan=True)
    # Two frames of the same CAR bucket pool by points, not by frames:
    # frame 1: 1 point, error 0.1, residual 0.1; frame 2: 3 points, error 0.3, residual 0.1.
    f1 = _scene([0.1], [0.1])[1:]
    f2 = _scene([0.1] * 3, [0.3] * 3, seed=1)[1:]
    t = bucket_table(*f1, np.array([CAR]), None, 0.1)
    t += bucket_table(*f2, np.array([CAR] * 3), None, 0.1)
    assert np.isclose(t.scores()["CAR"][1], ((0.1 + 0.9) / 4) / 0.1)


def test_bucketed_epe_custom_buckets_and_bad_input():
    _, pred, gt, ego = _scene([0.05, 0.15], [0.1, 0.3])
    cat = np.array([CAR, CAR])
    # Two buckets only: static [0, 1) m/s and dynamic [1, inf).
    r = bucketed_epe(pred, gt, ego, cat, None, 0.1, speed_buckets=(0.0, 1.0, math.inf))
    assert np.allclose(r["CAR"], (0.1, 0.3 / 0.15))
    with pytest.raises(InputError, match="speed_buckets"):
        bucketed_epe(pred, gt, ego, cat, None, 0.1, speed_buckets=(0.0, 1.0))
    with pytest.raises(InputError, match="category"):
        bucketed_epe(pred, gt, ego, cat[:1], None, 0.1)
    with pytest.raises(InputError, match="dt_s"):
        bucketed_epe(pred, gt, ego, cat, None, 0.0)


def test_dynamic_iou():
    # gt dynamic: residual >= 0.05 m at 10 Hz; pred dynamic: ||pred - ego|| >= 0.05 m.
    _, _, gt, ego = _scene([0.1, 0.1, 0.0, 0.0, 0.3], [0] * 5)
    pred = ego + np.array([0.1, 0.0, 0.1, 0.0, 0.0])[:, None] * X
    mask = np.array([1, 1, 1, 1, 0], bool)  # point 4 (a miss) is outside the mask
    # TP = point 0, FN = point 1, FP = point 2 -> 1/3
    assert np.isclose(dynamic_iou(pred, gt, ego, mask, 0.1), 1 / 3)
    assert np.isclose(dynamic_iou(pred, gt, ego, None, 0.1), 1 / 4)
    # At 2 m/s the threshold is 0.2 m: only point 4 (0.3 m) is gt-dynamic, and it is missed.
    assert dynamic_iou(pred, gt, ego, None, 0.1, speed=2.0) == 0.0
    assert math.isnan(dynamic_iou(ego, ego, ego, None, 0.1))


def test_accuracy_by_hand():
    gt = np.array([[1.0, 0, 0], [10.0, 0, 0], [0.5, 0, 0], [0.0, 0, 0]])
    err = np.array([0.04, 0.4, 0.08, 0.2])
    pred = gt + err[:, None] * Z
    r = accuracy(pred, gt)
    # point: epe / relative ->  strict  relaxed  outlier
    # 0: 0.04 / 0.04         ->  yes     yes      no
    # 1: 0.40 / 0.04         ->  yes     yes      yes (epe > 0.3)
    # 2: 0.08 / 0.16         ->  no      yes      yes (relative > 10 %)
    # 3: 0.20 / huge (gt 0)  ->  no      no       yes
    assert r["strict"] == 0.5 and r["relaxed"] == 0.75 and r["outliers"] == 0.75
    assert np.isclose(r["epe"], err.mean())
    only_first = np.array([1, 0, 0, 0], bool)
    assert accuracy(pred, gt, only_first)["outliers"] == 0.0
    assert all(math.isnan(v) for v in accuracy(pred, gt, np.zeros(4, bool)).values())


def test_angle_error_by_hand():
    pred = np.array([[1.0, 0, 0], [1.0, 1.0, 0], [0.0, 0, 0], [-2.0, 0, 0]])
    gt = np.array([[0.0, 1, 0], [3.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    # 90°, 45°, 0 (zero vector), 180°
    expected = (math.pi / 2 + math.pi / 4 + 0.0 + math.pi) / 4
    assert np.isclose(angle_error(pred, gt), expected)
    assert np.isclose(accuracy(pred, gt)["angle_error"], expected)
    assert np.isclose(angle_error(pred, gt, np.array([0, 1, 0, 0], bool)), math.pi / 4)


def test_shapes_are_checked():
    with pytest.raises(InputError, match="pred_flow"):
        accuracy(np.zeros((3, 3)), np.zeros((4, 3)))
    with pytest.raises(InputError, match="mask"):
        three_way_epe(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), [0, 0], [True], 0.1)


def test_every_argument_of_the_wrong_shape_is_refused_by_name():
    from semanticflow_core.errors import InputError
    from semanticflow_core.eval.flow import angle_error, dynamic_iou

    good = np.zeros((4, 3))
    with pytest.raises(InputError, match=r"angle_error: pred_flow.*\(4, 3\), got \(4, 2\)"):
        angle_error(np.zeros((4, 2)), good)
    with pytest.raises(InputError, match=r"angle_error: gt_flow.*got \(4,\)"):
        angle_error(good, np.zeros(4))
    with pytest.raises(InputError, match=r"dynamic_iou: ego_flow.*\(4, 3\), got \(5, 3\)"):
        dynamic_iou(good, good, np.zeros((5, 3)), None, 0.1)


def test_a_validity_mask_of_zeros_and_ones_is_a_boolean_mask():
    from semanticflow_core.eval.flow import eval_mask

    pts = np.array([[1.0, 0, 0], [2.0, 0, 0], [60.0, 0, 0]])
    got = eval_mask(pts, None, np.array([1, 0, 1], np.uint8))
    assert got.dtype == bool and got.tolist() == [True, False, False]
