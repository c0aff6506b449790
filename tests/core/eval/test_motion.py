"""The motion score without flow labels (issue 36, item 1): on a simulated scene stripped
of its flow labels, a mover whose predicted flow is scaled by 0.5 is found, and the true
flow leaves nothing short."""

import h5py
import numpy as np
import pytest

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.pipeline import label_scene
from semanticflow_core.data import open_scene
from semanticflow_core.eval.evaluate import evaluate
from semanticflow_core.eval.harm import HarmConfig
from semanticflow_core.eval.motion import MotionConfig, pair_motion, pool_motion
from semanticflow_core.eval.objects import dynamic_objects
from tests.conftest import strip_flow_labels


@pytest.fixture(scope="module")
def labelled(sim_scene):
    with open_scene(sim_scene) as s:
        return list(label_scene(s, CoarseConfig()))


def _fastest(pair, min_points=40):
    """The id and motion (m) of the moving ground-truth object that moves most."""
    obj = dynamic_objects(pair)
    res = np.linalg.norm(pair.frame0.flow - pair.ego_flow(), axis=1)
    best = max(
        (k for k in np.unique(obj[obj > 0]) if (obj == k).sum() >= min_points),
        key=lambda k: res[obj == k].mean(),
    )
    return int(best), float(res[obj == best].mean())


def test_a_mover_given_half_its_motion_is_the_worst_and_the_truth_leaves_none_short(
    sim_scene, labelled
):
    scene = open_scene(sim_scene)
    pair = scene.pair(0)
    f0, f1 = pair.frame0, pair.frame1
    obj = dynamic_objects(pair)
    oid, motion = _fastest(pair)
    assert motion > 0.5  # half of it is well beyond the 0.2 m threshold
    ego = pair.ego_flow()
    lab0, lab1 = labelled[0], labelled[1]
    args = (f0.ground_mask, f1.ground_mask, lab0.cluster, lab1.dufo, obj)
    truth = pair_motion(f0.points, f1.points, f0.flow, ego, *args)
    assert len(truth.objects) >= 2 and truth.points > 500
    assert truth.share_short < 0.02 and truth.unverified < 0.1 * truth.points
    halved = f0.flow.copy()
    sel = obj == oid
    halved[sel] = ego[sel] + 0.5 * (f0.flow[sel] - ego[sel])
    m = pair_motion(f0.points, f1.points, halved, ego, *args)
    worst = m.worst(1)[0]
    scored = sel & ~f0.ground_mask
    # the worst object is the halved one, whichever stage found it
    worst_sel = (lab0.cluster == worst.object_id) if worst.source == "coarse" else (
        obj == worst.object_id)  # fmt: skip
    assert (worst_sel & scored).sum() > 0.8 * worst.points
    assert worst.short > 0.9 * worst.points
    assert worst.fitted_motion_m == pytest.approx(motion, abs=0.05)
    assert worst.predicted_motion_m == pytest.approx(motion / 2, abs=0.05)
    # nothing else is left short: the short points are the halved mover's
    assert m.short - worst.short < 0.02 * m.points
    assert m.share_short > truth.share_short


def test_eval_reports_the_score_without_flow_labels(sim_scene, labelled, tmp_path):
    scene = open_scene(sim_scene)
    bare = open_scene(strip_flow_labels(sim_scene, tmp_path / "bare.h5"))
    pred = tmp_path / "p.h5"
    with h5py.File(pred, "w") as f:
        for pair in scene.pairs():
            g = f.create_group(str(pair.frame0.timestamp_ns))
            g.create_dataset("flow", data=pair.ego_flow().astype(np.float32))  # no motion
            g.create_dataset("label", data=np.zeros(pair.frame0.num_points, np.int64))

    def inputs(i, pair):
        return labelled[i].cluster, labelled[i + 1].dufo, labelled[i + 1].ground

    rep = evaluate(pred, bare, harm=HarmConfig(), motion=MotionConfig(), motion_inputs=inputs)
    s = rep.summary()["motion"]
    assert [p["pair"] for p in s["pairs"]] == [0, 1, 2]
    pooled = s["pooled"]
    # the ego flow leaves every fitted mover (beyond 0.2 m a sweep) short
    movers = [o for o in rep.motion_pooled().objects if o.fitted and o.fitted_motion_m > 0.3]
    assert movers and all(o.short > 0.9 * o.points for o in movers)
    assert pooled["short"] == sum(p["short"] for p in s["pairs"]) > 0
    assert pooled["worst"][0]["pair"] in (0, 1, 2)
    with pytest.raises(ValueError, match="give harm"):
        evaluate(pred, bare, motion=MotionConfig())


def test_pooling_keeps_each_object_with_its_pair():
    from semanticflow_core.eval.motion import MotionScores, ObjectMotion

    a = ObjectMotion("coarse", 1, 100, 0.9, 1.0, 0.5, 0.5, 80, 1.0, 2.0)
    b = ObjectMotion("model", 2, 50, 0.9, 1.0, 1.0, 0.01, 0, 3.0, 4.0)
    c = ObjectMotion("model", 3, 30, float("nan"), float("nan"), 0.4, float("nan"), 0, 0, 0)
    p = pool_motion([MotionScores(1, 0.2, (b, c)), MotionScores(1, 0.2, (a,))], pair_ids=[4, 7])
    assert [(o.pair, o.object_id) for o in p.objects][:2] == [(7, 1), (4, 2)]
    assert (p.points, p.short, p.unverified) == (150, 80, 30)
    assert p.share_short == pytest.approx(80 / 150)
    assert [o.object_id for o in p.worst(5)] == [1]
    with pytest.raises(ValueError, match="short threshold"):
        pool_motion([MotionScores(1, 0.3, ())])
