"""Frame ranges, windowed coarse labels and the per-frame inspection state."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.pipeline import FrameLabels, label_scene
from semanticflow_core.coarse.window import label_frames
from semanticflow_core.data import open_scene
from semanticflow_core.data.frame import FramePair
from semanticflow_core.data.scene_range import SceneRange, parse_frames
from semanticflow_core.errors import InputError
from semanticflow_core.eval.scoring import score_pair
from semanticflow_core.inspect import frame_state, inspect_scene, load_setup
from semanticflow_core.inspect.state import FN, FP, TN, TP, UNSCORED
from semanticflow_core.trace import Trace
from tests.conftest import toy_frame, write_toy_scene

CKPT = Path(__file__).resolve().parents[2] / "checkpoints" / "tiny.pt"


def test_parse_frames():
    assert parse_frames(None, 8) == range(8)
    assert parse_frames("2:5", 8) == range(2, 5)
    assert parse_frames(":3", 8) == range(0, 3)
    assert parse_frames("-2:", 8) == range(6, 8)
    assert parse_frames("4", 8) == range(4, 5)
    assert parse_frames("-1", 8) == range(7, 8)
    assert parse_frames("5:8", 8) == range(5, 8) and parse_frames("-8:", 8) == range(8)
    for bad, why in (("9", "not in"), ("5:5", "no frames"), ("x:2", "not a frame range"),
                     ("1:2:3", "not a frame range"), ("5:50", "beyond the 8-frame"),
                     ("-9:", "beyond the 8-frame")):  # fmt: skip
        with pytest.raises(InputError, match=why):
            parse_frames(bad, 8)


def test_scene_range_reads_like_a_scene(tmp_path):
    with open_scene(write_toy_scene(tmp_path / "s.h5", frames=5)) as scene:
        r = SceneRange(scene, 1, 4)
        assert len(r) == 3 and r.num_pairs == 2 and r.timestamps == scene.timestamps[1:4]
        np.testing.assert_array_equal(r.frame(0).points, scene.frame(1).points)
        np.testing.assert_array_equal(r.frame(-1).points, scene.frame(3).points)
        assert r.pair(1).frame0.timestamp_ns == scene.timestamps[2]
        assert [p.frame0.timestamp_ns for p in r.pairs()] == scene.timestamps[1:3]
        with pytest.raises(IndexError):
            r.frame(3)
        with pytest.raises(InputError, match="not within"):
            SceneRange(scene, 3, 6)


def test_label_frames_with_the_whole_scene_as_context_equals_label_scene(sim_scene):
    cfg = CoarseConfig()
    with open_scene(sim_scene) as scene:
        full = list(label_scene(scene, cfg))
        trace = Trace()
        part = list(label_frames(scene, 1, 3, cfg, context=len(scene), trace=trace))
        assert [i for i, _ in part] == [1, 2]
        for i, lab in part:
            for key in ("ground", "dufo", "cluster_raw", "cluster"):
                np.testing.assert_array_equal(getattr(lab, key), getattr(full[i], key))
            np.testing.assert_allclose(lab.ego_motion, full[i].ego_motion, atol=1e-9)
        # Only the wanted frames' records are left in the trace.
        assert trace.frames() == scene.timestamps[1:3]


def _labels(n: int, dufo, ground=None) -> FrameLabels:
    z = np.zeros(n, np.int32)
    g = np.zeros(n, bool) if ground is None else np.asarray(ground)
    return FrameLabels(0, g, np.asarray(dufo, np.uint8), z, z, np.eye(4), "pose")


def test_confusion_of_psi_against_the_ground_truth_by_hand():
    # Five points: two move 1 m in 0.1 s (dynamic), three stay; the last is ground.
    flow = np.array([[1, 0, 0], [1, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]], np.float32)
    f0 = toy_frame(0, 5, flow=flow, category=np.ones(5, np.uint8))
    f1 = toy_frame(100_000_000, 5, seed=1)
    pair = FramePair.from_frames(f0, f1)
    lab = _labels(5, [1, 0, 1, 0, 1], ground=[0, 0, 0, 0, 1])
    st = frame_state(0, pair, lab, lab)
    assert st.confusion.tolist() == [TP, FN, FP, TN, UNSCORED]
    assert st.gt_dynamic.tolist() == [True, True, False, False, False]
    assert st.metrics["coarse/psi_precision"] == pytest.approx(0.5)
    assert st.metrics["coarse/psi_recall"] == pytest.approx(0.5)
    assert st.prediction is None and st.losses == {} and st.epe is None


def test_state_with_the_model_on_a_sample_frame():
    scene_path = Path(__file__).resolve().parents[2] / "sample_logs" / "scene_000.h5"
    setup = load_setup(CKPT)
    with open_scene(scene_path) as scene:
        (st,) = inspect_scene(scene, range(3, 4), CoarseConfig(), setup, context=1)
        pair = scene.pair(3)
    assert st.index == 3 and st.timestamp_ns == pair.frame0.timestamp_ns
    # Mean terms are the mean of their per-point values over the counted points; L_Rigid
    # is their sum over N·(C−1), N the points the network saw (L_DOM's sum is over pairs).
    for term in ("static", "cluster", "bf", "smc"):
        view = st.losses[term]
        assert view.value == pytest.approx(float(np.nanmean(view.per_point)), rel=1e-4)
    n, c = int(st.prediction.seen.sum()), setup.model.cfg.num_classes
    rigid = st.losses["rigid"]
    assert rigid.value == pytest.approx(float(np.nansum(rigid.per_point)) / (n * (c - 1)), rel=1e-4)
    # Every loss looks only at points the network saw.
    for view in st.losses.values():
        assert not np.isfinite(view.per_point[~st.prediction.seen]).any()
    assert st.metrics["flow/three_way"] == pytest.approx(
        score_pair(pair, st.prediction.flow)["three_way"], rel=1e-9
    )
    valid = pair.frame0.valid_flow_mask()
    np.testing.assert_allclose(
        st.epe[valid], np.linalg.norm(st.prediction.flow - pair.frame0.flow, axis=1)[valid]
    )
    ts = st.timestamp_ns
    assert {"coarse/dynamic", "coarse/clusters", "model/gru", "loss"} <= set(st.trace.stages(ts))
    np.testing.assert_array_equal(st.trace.get("model/output", "flow", ts), st.prediction.flow)


def test_trace_pop_frame_moves_records():
    t = Trace()
    t.put("a", "x", [1], 5)
    t.put("b", "y", [2], 6)
    own = t.pop_frame(5)
    assert own.get("a", "x", 5).tolist() == [1] and t.frames() == [6]
