"""The pair cache's key: a run that only reweighs the loss terms reuses another's cached
pairs, and anything the cached values depend on keys another folder."""

import dataclasses

import numpy as np

from semanticflow_core.train.config import PRESETS
from semanticflow_core.train.data import TrainingPairs, prepare_labels
from semanticflow_core.train.pair_cache import STEP_ONLY_LOSS_FIELDS, cache_folder

BASE = PRESETS["tiny"]
# a value for every step-only field that differs from the default
REWEIGHED = {
    "chamfer": 2.0, "dynamic_chamfer": 0.5, "static": 3.0, "bf": 0.0, "rigid": 2.0,
    "dom": 0.0, "truncate_m": 1.0, "focal_alpha": 2.0, "focal_gamma": 1.0,
    "focal_beta": 0.5, "dom_delta_m": 2.0, "dom_points": 64, "rigid_on_instances": True,
    "rigid_link_m": 1.0, "rigid_max_flow_diff_m": 0.1, "cluster_balance": True,
    "slow_cluster_weight": 10.0,
}  # fmt: skip


def _cfg(**loss):
    return dataclasses.replace(BASE, loss=dataclasses.replace(BASE.loss, **loss))


def test_every_step_only_field_is_listed_here():
    assert set(REWEIGHED) == STEP_ONLY_LOSS_FIELDS


def test_reweighing_shares_the_folder_and_the_values(sim_scene, tmp_path):
    """The key ignores the step-only fields, and so may it: the pair computed with all of
    them changed is the same, array for array."""
    scenes = [sim_scene]
    other = _cfg(**REWEIGHED)
    labels = prepare_labels(scenes, BASE.coarse, tmp_path)
    a, b = TrainingPairs(scenes, labels, BASE), TrainingPairs(scenes, labels, other)
    assert cache_folder(tmp_path, BASE, a.scenes) == cache_folder(tmp_path, other, b.scenes)
    x, y = a.compute(1), b.compute(1)
    assert x.smc is not None and x.cluster_has.any()  # there is something to compare
    for f in dataclasses.fields(x):
        u, v = getattr(x, f.name), getattr(y, f.name)
        if f.name == "smc":
            np.testing.assert_array_equal(u.cols, v.cols)
            np.testing.assert_array_equal(u.weights, v.weights)
        else:
            np.testing.assert_array_equal(u, v, err_msg=f.name)


def test_what_shapes_the_cached_values_keys_another_folder(sim_scene, tmp_path):
    scenes = [sim_scene]
    ds = TrainingPairs(scenes, prepare_labels(scenes, BASE.coarse, tmp_path), BASE)
    base = cache_folder(tmp_path, BASE, ds.scenes)
    assert cache_folder(tmp_path, _cfg(cluster=3.0), ds.scenes) == base  # still on
    for change in (
        {"cluster": 0.0},
        {"smc": 0.0},
        {"smc_k": 4},
        {"cluster_target": "seflow"},
        {"cluster_target_frames": 2},
    ):
        assert cache_folder(tmp_path, _cfg(**change), ds.scenes) != base, change
