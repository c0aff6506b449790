"""Hand-worked answers for small pieces of the coarse stage: relabel, DufoMap's sensor
frame, coarse_psi's vote and trace records, and the quality report."""

import dataclasses
import json
import math

import numpy as np

from semanticflow_core.coarse.cluster import relabel
from semanticflow_core.coarse.config import DynamicConfig
from semanticflow_core.coarse.dynamic import DufoMap, coarse_psi
from semanticflow_core.coarse.pipeline import FrameLabels
from semanticflow_core.coarse.report import QualityReport
from semanticflow_core.data.frame import Frame, FramePair
from semanticflow_core.trace import Trace


def test_relabel_numbers_by_first_appearance_and_keeps_singletons_by_default():
    labels = np.array([7, 7, 3, 0, 3, 9])
    out = relabel(labels)
    assert out.dtype == np.int32
    assert out.tolist() == [1, 1, 2, 0, 2, 3]
    assert relabel(labels, 2).tolist() == [1, 1, 2, 0, 2, 0]


def test_dufomap_sensor_frame_by_hand():
    mount = np.array(  # ego<-lidar: yawed 90°, 1.2 m forward and 1.8 m up
        [[0.0, -1.0, 0.0, 1.2], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.8], [0, 0, 0, 1]]
    )
    pose = np.eye(4)
    pose[:3, 3] = [10.0, 20.0, 0.0]
    ego = np.array([[1.2, 0.0, 1.8], [2.2, 0.0, 1.8], [1.2, 3.0, 0.8]])
    p, T = DufoMap._sensor(ego, pose, mount)
    # x_lidar = Rᵀ (x_ego − t), Rᵀ maps ego x to lidar −y and ego y to lidar x
    np.testing.assert_allclose(p, [[0, 0, 0], [0, -1, 0], [3, 0, -1]], atol=1e-6)
    np.testing.assert_allclose(T[:3, 3], [11.2, 20.0, 1.8], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], mount[:3, :3], atol=1e-12)
    # no mount: the lidar is at the ego origin
    p, T = DufoMap._sensor(ego, pose, None)
    np.testing.assert_allclose(p, ego, atol=1e-6)
    np.testing.assert_array_equal(T, pose)


def _line_object():
    """20 points 0.1 m apart (one vote cluster) 10 m ahead, plus one ground point; the
    ratio test flags 6 of the 20 (30 %), DUFOMap none."""
    pts = np.c_[np.arange(10.0, 11.95, 0.1), np.zeros(20), np.zeros(20)]
    pts = np.concatenate([pts, [[3.0, 0.0, -1.5]]]).astype(np.float32)
    ground = np.zeros(21, bool)
    ground[20] = True
    dufo = np.zeros(20, bool)
    ratio = np.r_[np.full(6, 0.0625), np.zeros(14)]
    return pts, ground, dufo, ratio


def test_coarse_psi_without_dufomap_support_stays_static_and_traces_every_step():
    """Defaults: 'or', vote_ratio 0.2, vote_min_dufomap 3, vote_ratio_alone 0.4. The
    cluster is 30 % flagged (≥ 0.2) but holds no DUFOMap point and 30 % < 40 %: static."""
    pts, ground, dufo, ratio = _line_object()
    trace = Trace()
    psi = coarse_psi(pts, ground, dufo, ratio, DynamicConfig(), trace, 42)
    assert not psi.any()
    d = trace.stage("coarse/dynamic", 42)
    assert set(d) == {"dufomap", "ratio", "ratio_test", "combined", "vote_clusters", "psi"}
    flagged = [True] * 6 + [False] * 15
    assert d["ratio"].dtype == np.float32
    np.testing.assert_array_equal(d["ratio"], np.r_[np.full(6, 0.0625), np.zeros(15)])
    assert d["ratio_test"].tolist() == flagged
    assert d["combined"].tolist() == flagged
    assert d["dufomap"].tolist() == [False] * 21
    assert d["vote_clusters"].tolist() == [1] * 20 + [0]
    assert d["psi"].tolist() == [False] * 21


def test_coarse_psi_ratio_alone_needs_no_dufomap_support():
    """combine='ratio': the vote has no DUFOMap to ask, so 30 % ≥ vote_ratio spreads ψ
    over the whole cluster (never over ground)."""
    pts, ground, dufo, ratio = _line_object()
    cfg = dataclasses.replace(DynamicConfig(), combine="ratio")
    trace = Trace()
    psi = coarse_psi(pts, ground, dufo, ratio, cfg, trace, 7)
    assert psi.tolist() == [True] * 20 + [False]
    assert trace.get("coarse/dynamic", "psi", 7).tolist() == [True] * 20 + [False]
    # no next frame: no ratio records
    trace = Trace()
    coarse_psi(pts, ground, dufo, None, cfg, trace, 8)
    assert "ratio" not in trace.stage("coarse/dynamic", 8)


def _report():
    """Four non-ground points: 0 and 1 are object 5, moving 1 m in 0.1 s; 2 and 3 static.
    ψ = [1, 0, 1, 0]: tp 1 (point 0), fp 1 (point 2), fn 1 (point 1). Cluster 1 holds
    point 0 only."""
    pts = np.array([[10, 0, 0], [10.2, 0, 0], [0, 12, 0], [0, 14, 0]], np.float32)
    flow = np.zeros((4, 3), np.float32)
    flow[:2, 0] = 1.0
    f0 = Frame(
        pts,
        0,
        pose=np.eye(4),
        ground_mask=np.zeros(4, bool),
        flow=flow,
        flow_valid=np.ones(4, bool),
        instance_id=np.array([5, 5, 0, 0], np.int32),
    )
    pair = FramePair.from_frames(f0, Frame(pts, 100_000_000, pose=np.eye(4)))
    lab = FrameLabels(
        timestamp_ns=0,
        ground=np.zeros(4, bool),
        dufo=np.array([1, 0, 1, 0], np.uint8),
        cluster_raw=np.array([1, 0, 0, 0], np.int32),
        cluster=np.array([1, 0, 0, 0], np.int32),
        ego_motion=None,
        ego_source="pose",
    )
    rep = QualityReport()
    rep.add(pair, lab, min_gt_points=1)
    return rep


def test_rand_index_is_over_the_points_in_a_cluster_or_an_object():
    # Points 0 and 1 only (2 and 3 are in neither): one pair, object-mates split apart.
    assert _report().rand_index == [0.0]


def test_quality_report_to_json():
    out = _report().to_json()
    assert out["frames"] == 1
    assert math.isclose(out["psi_iou"], 1 / 3)
    assert out["psi_precision"] == 0.5 and out["psi_recall"] == 0.5
    assert out["rand_index"] == 0.0
    for k in ("ego_trans_err_m", "ego_trans_err_max_m", "ego_rot_err_deg"):
        assert out[k] is None  # NaN (no ego motion scored) becomes null
    assert out["psi_counts"] == {"tp": 1, "fp": 1, "fn": 1}
    assert out["ego_sources"] == {"pose": 1}
    json.dumps(out, allow_nan=False)  # valid JSON: no NaN left
