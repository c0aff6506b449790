"""Slow movers (issue 36, item 6): a walker at 0.13 m a sweep, 10 m away, passes the ratio
test of eq. 1 against t+1 (its nearest neighbour is under τ_r·r = 0.2 m away) and is lost;
the test against t ± 4 frames (ratio_span) finds it, and leaves the static world alone."""

import dataclasses

import numpy as np
import pytest

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.pipeline import label_scene
from semanticflow_core.data import Frame, SceneWriter, open_scene
from semanticflow_core.geometry import make_se3, rot_zyx


def _surface(rng, lo, hi, n):
    """n points on the faces of the box [lo, hi]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    u = rng.uniform(lo, hi, (n, 3))
    face = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    u[np.arange(n), face] = np.where(side, hi[face], lo[face])
    return u


@pytest.fixture(scope="module")
def walker_scene(tmp_path_factory):
    """9 frames at 10 Hz: the ego drives 0.5 m a sweep along x past a wall and a parked
    van; a walker 10 m ahead and 3 m to the side crosses at 0.13 m a sweep (1.3 m/s)."""
    rng = np.random.default_rng(0)
    path = tmp_path_factory.mktemp("walker") / "walker.h5"
    with SceneWriter(path) as w:
        for k in range(9):
            ground = np.c_[rng.uniform(-20, 40, (20000, 2)), np.zeros(20000)]
            wall = np.c_[rng.uniform(-20, 40, 8000), np.full(8000, 8.0), rng.uniform(0, 4, 8000)]
            van = _surface(rng, (14, -5, 0.2), (19, -3, 2.5), 3000)
            walker = _surface(rng, (10.5, 3 + 0.13 * k, 0), (11, 3.4 + 0.13 * k, 1.7), 400)
            world = np.concatenate([ground, wall, van, walker])
            pose = make_se3(rot_zyx(0, 0, 0), np.array([0.5 * k, 0.0, 0.0]))
            pts = (world - pose[:3, 3]).astype(np.float32)
            labels = np.r_[np.zeros(20000 + 8000 + 3000, np.int32), np.ones(400, np.int32)]
            w.add(Frame(points=pts, pose=pose, timestamp_ns=10**8 * (k + 1),
                        ground_mask=np.r_[np.ones(20000, bool), np.zeros(11400, bool)],
                        instance_id=labels))  # fmt: skip
    return path


def _psi(path, span):
    cfg = CoarseConfig()
    # the ratio tests alone: in this clean synthetic world DUFOMap would see the walker's
    # old places free (on the simulator's streets it finds no walker at all, docs/coarse.md)
    dyn = dataclasses.replace(cfg.dynamic, combine="ratio", ratio_span=span,
                              ratio_span_tau=0.012, ratio_span_vote=0.5)  # fmt: skip
    with open_scene(path) as s:
        labs = list(label_scene(s, dataclasses.replace(cfg, dynamic=dyn)))
        return [(lab.dufo.astype(bool), s.frame(i).instance_id) for i, lab in enumerate(labs)]


def test_the_span_test_finds_a_walker_the_one_frame_test_misses(walker_scene):
    one, four = _psi(walker_scene, 1), _psi(walker_scene, 4)
    ids = one[4][1]
    walker, static = ids == 1, ids == 0
    assert all(psi[walker].mean() == 0 for psi, _ in one)  # eq. 1 against t+1 loses it
    # frame 4 has 4 frames on either side: 0.52 m of walking, more than the walker's depth
    assert four[4][0][walker].mean() > 0.9
    assert all(psi[static].mean() < 0.002 for psi, _ in four)  # the wall and the van stay
    # frames 2 and 3 test against t ± 2 and t ± 3: 0.26 and 0.39 m, inside the walker's
    # 0.4 m, so its points still find neighbours (why 8-frame scenes gain less)
    assert four[2][0][walker].mean() < 0.5
    # frames with fewer than 2 frames on a side get no span test: the same ψ as span 1
    for k in (0, 8):
        np.testing.assert_array_equal(one[k][0], four[k][0])
