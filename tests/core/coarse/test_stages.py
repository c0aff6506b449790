"""Known answers for the coarse stage's pieces: ground, ratio test, vote, clusters,
consensus and ICP."""

import dataclasses
import warnings

import numpy as np
import pytest
from sklearn.cluster import DBSCAN

from semanticflow_core.coarse.cluster import (
    cluster_points,
    consensus,
    dbscan,
    relabel,
    voxel_dbscan,
)
from semanticflow_core.coarse.config import (
    ClusterConfig,
    CoarseConfig,
    DynamicConfig,
    EgoConfig,
    GroundConfig,
)
from semanticflow_core.coarse.dynamic import combine, ratio_values, vote
from semanticflow_core.coarse.ego import icp_ego_motion
from semanticflow_core.coarse.ground import grid_ground
from semanticflow_core.data import open_scene
from semanticflow_core.errors import InputError
from semanticflow_core.eval.ego import ego_motion_error
from semanticflow_core.geometry import make_se3, rot_zyx, transform_points


def test_grid_ground_on_a_sloped_plane_with_a_box():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-20, 20, (4000, 2))
    plane = np.c_[xy, 0.05 * xy[:, 0]]  # 5 % slope
    box = np.c_[rng.uniform(2, 4, (500, 2)), rng.uniform(0.5, 1.8, 500) + 0.1]
    pts = np.concatenate([plane, box])
    g = grid_ground(pts, GroundConfig(method="grid"))
    assert g[:4000].mean() > 0.99 and g[4000:].mean() < 0.01


def test_grid_ground_against_the_simulator(sim_scene):
    f = open_scene(sim_scene).frame(0)
    g = grid_ground(f.points, GroundConfig(method="grid"))
    iou = (g & f.ground_mask).sum() / (g | f.ground_mask).sum()
    assert iou > 0.9


def test_patchwork_ground_against_the_simulator(sim_scene, capfd):
    from semanticflow_core.coarse.ground import ground_mask

    f = open_scene(sim_scene).frame(0)
    g = ground_mask(f, GroundConfig(method="patchwork"))
    truth = f.ground_mask.astype(bool)
    iou = (g & truth).sum() / (g | truth).sum()
    assert iou > 0.9
    # The same points and sensor moved 10 m up: Patchwork++ sees them in the sensor's
    # frame, where nothing changed (in the ego frame the ground would be 8 m above it).
    up = make_se3(np.eye(3), np.array([0.0, 0.0, 10.0]))
    lifted = dataclasses.replace(
        f, points=transform_points(up, f.points), sensor_pose=up @ f.sensor_pose
    )
    assert (ground_mask(lifted, GroundConfig(method="patchwork")) == g).mean() > 0.99
    # A frame's ground does not depend on the frames labelled before it in the process.
    ground_mask(open_scene(sim_scene).frame(1), GroundConfig(method="patchwork"))
    assert np.array_equal(ground_mask(f, GroundConfig(method="patchwork")), g)
    assert capfd.readouterr().out == ""  # Patchwork++'s start-up line is kept off stdout


def test_ratio_values_by_hand():
    p0 = np.array([[10.0, 0, 0], [20.0, 0, 0]], np.float32)
    em = make_se3(np.eye(3), np.array([-1.0, 0, 0]))  # ego drove 1 m forward
    p1 = np.array([[9.0, 0, 0], [19.0, 2.0, 0]], np.float32)  # the second point moved 2 m
    r = ratio_values(p0, em, p1)
    np.testing.assert_allclose(r, [0.0, 2.0 / 20.0], atol=1e-6)


def test_combine_modes():
    d, r = np.array([1, 1, 0, 0], bool), np.array([1, 0, 1, 0], bool)
    assert combine(d, r, "or").tolist() == [1, 1, 1, 0]
    assert combine(d, r, "and").tolist() == [1, 0, 0, 0]
    assert combine(d, r, "dufomap").tolist() == d.tolist()
    assert combine(d, None, "ratio").tolist() == d.tolist()  # no t+1: DUFOMap alone


def test_vote_spreads_and_needs_dufomap_support():
    rng = np.random.default_rng(1)
    a = rng.normal([0, 0, 1], 0.2, (100, 3))  # object A
    b = rng.normal([10, 0, 1], 0.2, (100, 3))  # object B
    pts = np.concatenate([a, b])
    psi = np.zeros(200, bool)
    psi[:30] = True  # 30 % of A flagged
    psi[100:130] = True  # 30 % of B flagged
    dufo = np.zeros(200, bool)
    dufo[:5] = True  # DUFOMap saw only A move
    cfg = DynamicConfig(vote_ratio=0.2, vote_ratio_alone=0.5, vote_min_dufomap=3)
    out, labels = vote(pts, psi, cfg, dufo)
    assert out[:100].all() and not out[100:].any()
    assert len(np.unique(labels[labels >= 0])) == 2
    out, _ = vote(pts, psi, dataclasses.replace(cfg, vote_ratio_alone=0.25), dufo)
    assert out.all()  # 30 % is enough on its own now
    off, _ = vote(pts, psi, dataclasses.replace(cfg, vote_ratio=0.0))
    assert (off == psi).all()


def test_voxel_dbscan_agrees_with_dbscan_on_separated_blobs():
    rng = np.random.default_rng(2)
    pts = np.concatenate([rng.normal(c, 0.3, (300, 3)) for c in ([0, 0, 0], [5, 0, 0], [0, 6, 0])])
    fast = voxel_dbscan(pts, 0.8, 5, 0.1)
    slow = DBSCAN(eps=0.8, min_samples=5).fit_predict(pts)
    assert len(set(fast) - {-1}) == len(set(slow) - {-1}) == 3
    # Same partition up to renaming.
    assert len(set(zip(fast, slow, strict=True))) == 3


@pytest.mark.parametrize("seed", range(6))
def test_dbscan_equals_scikit_learn_label_for_label(seed):
    # Weighted and unweighted, dense and sparse: the same labels, numbering included.
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 8 + seed, (1500, 3))
    w = rng.integers(1, 5, len(pts))
    for weight in (None, w):
        ours = dbscan(pts, 0.8, 5, weight)
        theirs = DBSCAN(eps=0.8, min_samples=5).fit_predict(pts, sample_weight=weight)
        assert np.array_equal(ours, theirs)
        assert 0 < (ours >= 0).sum() < len(pts)  # neither all noise nor all clustered


def test_dbscan_border_point_takes_the_lower_cluster():
    # Two chains of points 0.25 m apart on x, 1 m between them; the point at x = 2.5 is
    # within eps = 0.6 of the end of each chain but has 3 neighbours (itself included),
    # under min_samples = 4, so it is a border point of both. scikit-learn's search
    # finishes cluster 0 (the chain holding the lowest-index core point) first.
    a = [[x, 0.0, 0.0] for x in np.arange(0.0, 2.01, 0.25)]
    b = [[x, 0.0, 0.0] for x in np.arange(3.0, 5.01, 0.25)]
    mid, far = [[2.5, 0.0, 0.0]], [[20.0, 0.0, 0.0]]
    n = len(a)
    for pts, expect in (
        (a + b + mid + far, [0] * n + [1] * n + [0, -1]),
        (b + a + mid + far, [0] * n + [1] * n + [0, -1]),  # b is now cluster 0
        (mid + b + a + far, [0] + [0] * n + [1] * n + [-1]),
    ):
        pts = np.array(pts)
        assert dbscan(pts, 0.6, 4).tolist() == expect
        assert DBSCAN(eps=0.6, min_samples=4).fit_predict(pts).tolist() == expect
    assert dbscan(np.array(far), 0.6, 3).tolist() == [-1]  # no core point at all


def test_cluster_points_drops_small_and_numbers_from_one():
    rng = np.random.default_rng(3)
    pts = np.concatenate([rng.normal([0, 0, 0], 0.2, (50, 3)), rng.normal([9, 9, 0], 0.1, (6, 3))])
    ids = cluster_points(pts, ClusterConfig(min_cluster_points=10))
    assert set(ids[:50]) == {1} and set(ids[50:]) == {0}
    assert relabel(np.array([0, 7, 7, 3, 3, 3]), 2).tolist() == [0, 1, 1, 2, 2, 2]


def test_consensus_keeps_supported_points_and_drops_unmatched_clusters():
    rng = np.random.default_rng(4)
    car = rng.uniform([-2, -1, 0], [2, 1, 1.5], (200, 3))
    ghost = rng.normal([20, 20, 1], 0.2, (30, 3))  # seen at t only
    stray = np.array([[5.0, 0, 0.5]])  # part of the car's cluster at t, far from its body
    pts = np.concatenate([car, stray, ghost])
    labels = np.array([1] * 201 + [2] * 30, np.int32)
    nxt = car + [1.0, 0.0, 0.0]  # the car moved 1 m forward by t+1
    cfg = ClusterConfig(support_m=0.5, match_shift_m=3.0)
    out = consensus(pts, labels, [(nxt, np.ones(200, np.int32))], cfg)
    assert (out[:200] == 1).all()  # the car's points are supported
    assert out[200] == 0 and (out[201:] == 0).all()  # the stray point and the ghost go
    assert (consensus(pts, labels, [], cfg) == labels).all()  # no neighbour: unchanged


def test_icp_recovers_a_known_motion(sim_scene):
    f = open_scene(sim_scene).frame(0)
    static = f.points[f.instance_id == 0]
    truth = make_se3(rot_zyx(0.02, 0.004, -0.003), np.array([0.8, 0.05, 0.02]))
    moved = transform_points(truth, static)
    est = icp_ego_motion(static, moved, EgoConfig(), init=np.eye(4))
    t, r = ego_motion_error(est.transform, truth)
    # Fitness counts points of t with a target: line-like targets are left out.
    assert est.source == "icp" and est.fitness > 0.5
    assert t < 0.01 and r < 0.05


# ICP on surfaces, not the rings, for both engines: test_ego_engine.py


def test_icp_matches_open3d_and_repeats_bit_for_bit(sim_scene):
    import open3d as o3d

    from semanticflow_core.coarse.icp import point_to_plane_icp

    f = open_scene(sim_scene).frame(0)
    static = f.points[f.instance_id == 0].astype(np.float64)
    truth = make_se3(rot_zyx(0.02, 0.004, -0.003), np.array([0.8, 0.05, 0.02]))
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(static)).voxel_down_sample(0.3)
    dst = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(transform_points(truth, static)))
    dst = dst.voxel_down_sample(0.3)
    dst.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.9, max_nn=30))
    reg = o3d.pipelines.registration
    theirs = reg.registration_icp(
        src,
        dst,
        1.0,
        np.eye(4),
        reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=0.3)),
        reg.ICPConvergenceCriteria(1e-6, 1e-6, 20),
    )
    args = (np.asarray(src.points), np.asarray(dst.points), np.asarray(dst.normals))
    ours = point_to_plane_icp(*args, np.eye(4), 1.0, 0.3, 20, 1e-6)
    # open3d's algorithm step for step: the same transform but for its summation order.
    np.testing.assert_allclose(ours.transform, theirs.transformation, atol=1e-9)
    assert ours.fitness == pytest.approx(theirs.fitness, abs=1e-9)
    assert len(ours.pairs) == len(np.asarray(theirs.correspondence_set))
    again = point_to_plane_icp(*args, np.eye(4), 1.0, 0.3, 20, 1e-6)
    assert again.transform.tobytes() == ours.transform.tobytes()


def test_icp_on_noise_falls_back_with_a_warning():
    rng = np.random.default_rng(5)
    a, b = rng.uniform(-30, 30, (3000, 3)), rng.uniform(-30, 30, (3000, 3))
    pose = make_se3(np.eye(3), np.array([0.8, 0, 0]))
    with pytest.warns(UserWarning, match="ICP rejected"):
        est = icp_ego_motion(a, b, EgoConfig(), pose_motion=pose)
    assert est.source == "pose" and np.array_equal(est.transform, pose)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        est = icp_ego_motion(a[:10], b[:10], EgoConfig())
    assert est.source == "identity" and "too few static points" in str(w[0].message)


def test_nonsense_thresholds_are_refused():
    with pytest.raises(InputError, match="ClusterConfig.eps_m: must be > 0.0"):
        ClusterConfig(eps_m=0.0)
    with pytest.raises(InputError, match="ClusterConfig.min_samples: must be >= 1"):
        ClusterConfig(min_samples=0)
    with pytest.raises(InputError, match="must be one of dbscan, hdbscan"):
        ClusterConfig(method="kmeans")
    with pytest.raises(InputError, match="min_range_m must be below max_range_m"):
        DynamicConfig(min_range_m=50, max_range_m=20)
    with pytest.raises(InputError, match="unknown ClusterConfig keys: epsilon"):
        CoarseConfig.from_dict({"cluster": {"epsilon": 1}})
