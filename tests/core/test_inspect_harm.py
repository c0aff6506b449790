"""The per-frame ‖F − F_ego‖ and harm scores of ``frame_state``, on a synthetic pair whose
answers are known by construction."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from semanticflow_core.coarse.pipeline import FrameLabels
from semanticflow_core.data import Frame
from semanticflow_core.data.frame import FramePair
from semanticflow_core.eval.harm import HarmConfig, pair_harm
from semanticflow_core.inspect import frame_state
from semanticflow_core.inspect.harm_view import band_key, harm_metrics
from semanticflow_core.model.infer import Prediction


def _pair_and_prediction(with_flow_labels: bool = False):
    """100 non-ground points in the box and 20 ground points; the ego moves 1 m forward.
    The prediction is the ego flow plus 0 on 80 non-ground points, 0.15 m (up) on 10
    (ψ-static, predicted instance 1) and 0.5 m on 10 (ψ-dynamic, instance 2)."""
    rng = np.random.default_rng(3)
    pts = np.concatenate(
        [
            np.c_[rng.uniform(-30, 30, (100, 2)), rng.uniform(0.5, 3.0, 100)],
            np.c_[rng.uniform(-30, 30, (20, 2)), np.zeros(20)],
        ]
    ).astype(np.float32)
    n = len(pts)
    ground = np.r_[np.zeros(100, bool), np.ones(20, bool)]
    pose1 = np.eye(4)
    pose1[0, 3] = 1.0
    f0 = Frame(pts, 0, pose=np.eye(4), ground_mask=ground)
    if with_flow_labels:
        f0 = dataclasses.replace(f0, flow=np.tile([-1.0, 0, 0], (n, 1)).astype(np.float32),
                                 flow_valid=np.ones(n, bool))  # fmt: skip
    f1 = Frame(pts - np.array([1.0, 0, 0], np.float32), 100_000_000, pose=pose1,
               ground_mask=ground)  # fmt: skip
    pair = FramePair.from_frames(f0, f1)
    d = np.zeros(n)
    d[80:90], d[90:100] = 0.15, 0.5
    flow = (pair.ego_flow() + d[:, None] * [0, 0, 1]).astype(np.float32)
    instance = np.zeros(n, np.int32)
    instance[80:90], instance[90:100] = 1, 2
    pred = Prediction(
        flow=flow, label=instance.copy(), score=np.ones(n, np.float32), seen=np.ones(n, bool),
        ego_motion=pair.ego_motion, output=None, instance=instance,
        instance_score=np.ones(n, np.float32),
    )  # fmt: skip
    dufo = np.zeros(n, np.uint8)
    dufo[90:100] = 1
    labels = FrameLabels(0, ground, dufo, np.zeros(n, np.int32), np.zeros(n, np.int32),
                         pair.ego_motion)  # fmt: skip
    return pair, labels, pred, d


def test_residual_and_harm_have_the_known_answers():
    pair, labels, pred, d = _pair_and_prediction()
    st = frame_state(0, pair, labels, None, prediction=pred)
    np.testing.assert_allclose(st.residual, d, atol=1e-5)  # every point, ground included
    h = st.harm
    assert h.points == 100  # the ground is left out
    assert h.median_m == pytest.approx(0.0, abs=1e-5)
    # p90 of 80 zeros, 10 × 0.15 and 10 × 0.5: numpy's linear rule at rank 89.1
    assert h.high_m == pytest.approx(0.15 + 0.1 * 0.35, abs=1e-5)
    assert [h.share_above(t) for t in (0.05, 0.1, 0.2)] == pytest.approx([0.2, 0.2, 0.1])
    assert (h.static.points, h.static.harmed) == (90, 10)  # the 0.15 m points are harmed
    assert [x.instance_id for x in h.instances] == [1]  # 2 lies on ψ-dynamic points
    m = st.metrics
    assert m["harm/median"] == pytest.approx(0.0, abs=1e-5)
    assert m["harm/p90"] == pytest.approx(0.185, abs=1e-5)
    assert m["harm/share/above_0.05"] == pytest.approx(0.2)
    assert m["harm/share/above_0.2"] == pytest.approx(0.1)
    assert m["harm/share/static_moved_0.1"] == pytest.approx(10 / 90)
    assert m["harm/static_instances"] == 1.0
    bands = {k for k in m if k.startswith("harm/band/")}
    assert bands == {
        "harm/band/range_0-10m", "harm/band/range_10-20m", "harm/band/range_20-35m",
        "harm/band/range_35m_up", "harm/band/height_below_0.5m", "harm/band/height_0.5-1.5m",
        "harm/band/height_1.5-3m", "harm/band/height_3m_up",
    }  # fmt: skip
    # the flat metrics are harm.py's own figures for this pair
    cfg = HarmConfig()
    want = pair_harm(pair.frame0.points, pred.flow, pair.ego_flow(), pair.frame0.ground_mask,
                     labels.dufo, pred.instance, cfg)  # fmt: skip
    mine = {k: v for k, v in m.items() if k.startswith("harm/")}
    assert harm_metrics(want, cfg) == pytest.approx(mine, nan_ok=True)


def test_with_flow_labels_the_residual_stays_and_the_harm_goes():
    pair, labels, pred, d = _pair_and_prediction(with_flow_labels=True)
    st = frame_state(0, pair, labels, None, prediction=pred)
    np.testing.assert_allclose(st.residual, d, atol=1e-5)
    assert st.harm is None and not any(k.startswith("harm/") for k in st.metrics)
    assert "flow/three_way" in st.metrics
    # without an ego motion (no poses) there is neither
    bare = FramePair(dataclasses.replace(pair.frame0, pose=None, flow=None, flow_valid=None),
                     dataclasses.replace(pair.frame1, pose=None), None)  # fmt: skip
    st = frame_state(0, bare, labels, None, prediction=pred)
    assert st.residual is None and st.harm is None


def test_band_keys_need_no_escaping():
    assert band_key("range", 35.0, np.inf) == "range_35m_up"
    assert band_key("height", -np.inf, 0.5) == "height_below_0.5m"
    assert band_key("height", 0.5, 1.5) == "height_0.5-1.5m"
