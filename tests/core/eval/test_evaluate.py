"""``evaluate`` end to end on a simulated scene: what the evaluation mask keeps out."""

import h5py
import numpy as np

from semanticflow_core.data import open_scene
from semanticflow_core.eval.evaluate import evaluate
from semanticflow_core.eval.flow import REGION_PRESETS
from semanticflow_core.eval.objects import dynamic_objects


def _write(path, scene, flow_of):
    with h5py.File(path, "w") as f:
        for i, pair in enumerate(scene.pairs()):
            g = f.create_group(str(pair.frame0.timestamp_ns))
            g.create_dataset("flow", data=flow_of(i, pair).astype(np.float32))
            g.create_dataset("label", data=dynamic_objects(pair))
    return path


def test_errors_on_ground_or_outside_the_box_change_no_score(sim_scene, tmp_path):
    """Every flow score, the bucketed ones included, is over the evaluation mask: 2 m of
    error on ground points and on points beyond 35 m changes none of them."""
    scene = open_scene(sim_scene)
    half = REGION_PRESETS["opensceneflow"].half_extent_m
    rng = np.random.default_rng(0)
    noise = {i: rng.normal(0, 0.03, (p.frame0.num_points, 3)) for i, p in enumerate(scene.pairs())}

    def good(i, pair):  # a plausible prediction: the truth plus a few cm
        return pair.frame0.flow + noise[i]

    def outside(pair):
        f = pair.frame0
        return f.ground_mask | np.any(np.abs(f.points[:, :2]) > half, axis=1)

    def bad(i, pair):
        return good(i, pair) + outside(pair)[:, None] * np.array([2.0, -2.0, 0.0])

    n_out = sum(int((outside(p) & p.frame0.valid_flow_mask()).sum()) for p in scene.pairs())
    far = sum(int(np.any(np.abs(p.frame0.points[:, :2]) > half, axis=1).sum())
              for p in scene.pairs())  # fmt: skip
    assert n_out > 5000 and far > 500  # both kinds of point are really there
    a = evaluate(_write(tmp_path / "a.h5", scene, good), scene)
    b = evaluate(_write(tmp_path / "b.h5", scene, bad), scene)
    np.testing.assert_array_equal(a.buckets.count, b.buckets.count)
    np.testing.assert_array_equal(a.buckets.epe_sum, b.buckets.epe_sum)
    assert a.summary()["flow"] == b.summary()["flow"]
    s = a.summary()["flow"]["bucketed"]
    assert 0.02 < s["MEAN"]["static"] < 0.08  # about E‖N(0, 0.03² I₃)‖ = 0.048 m
