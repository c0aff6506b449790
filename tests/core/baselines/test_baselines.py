import warnings

import numpy as np

from semanticflow_core.baselines.icp_flow import icp_flow
from semanticflow_core.baselines.nsfp import NSFPConfig, nsfp_flow
from semanticflow_core.baselines.segmentation import dbscan_instances, ward_instances
from semanticflow_core.geometry import make_se3


def _scene(seed=0):
    rng = np.random.default_rng(seed)
    wall = np.c_[rng.uniform(-10, 10, 600), np.full(600, 8.0), rng.uniform(0, 3, 600)]
    car = rng.uniform([0, -1, 0], [4, 1, 1.5], (400, 3))
    pc0 = np.concatenate([wall, car]).astype(np.float32)
    pc1 = pc0.copy()
    pc1[600:] += np.array([1.0, 0.0, 0.0], np.float32)  # the car drives 1 m
    return pc0, pc1


def test_icp_flow_recovers_a_moving_car():
    pc0, pc1 = _scene()
    g = np.zeros(len(pc0), bool)
    flow = icp_flow(pc0, pc1, np.eye(4), g, g)
    np.testing.assert_allclose(flow[600:].mean(0), [1.0, 0.0, 0.0], atol=0.05)
    np.testing.assert_allclose(flow[:600], 0.0, atol=0.05)


def test_icp_flow_adds_ego_motion_for_static_points():
    pc0, _ = _scene()
    ego = make_se3(np.eye(3), np.array([-0.8, 0.0, 0.0]))
    pc1 = (pc0 + np.array([-0.8, 0, 0])).astype(np.float32)
    g = np.zeros(len(pc0), bool)
    np.testing.assert_allclose(icp_flow(pc0, pc1, ego, g, g), [[-0.8, 0, 0]] * len(pc0), atol=0.05)


def test_nsfp_moves_points_onto_the_next_frame():
    pc0, pc1 = _scene(1)
    flow = nsfp_flow(pc0, pc1, np.eye(4), NSFPConfig(hidden=64, layers=4, iterations=200))
    err_car = np.linalg.norm(flow[600:] - [1.0, 0, 0], axis=1).mean()
    assert err_car < 0.5  # from 1.0 with zero flow
    assert np.linalg.norm(flow[:600], axis=1).mean() < 0.3


def test_segmentation_baselines_separate_the_wall_and_the_car():
    pc0, _ = _scene(2)
    g = np.zeros(len(pc0), bool)
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        ward = ward_instances(pc0, g)  # the wall and the car: two components of the graph
    assert not [w for w in said if "connected components" in str(w.message)]
    for labels in (dbscan_instances(pc0, g), ward):
        wall, car = labels[:600], labels[600:]
        assert len(set(car)) == 1 and car[0] > 0
        assert car[0] not in set(wall)
