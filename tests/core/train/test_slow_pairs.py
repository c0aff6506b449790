"""Training pairs with slow movers measured over several frames (losses/slow_targets.py):
the other frames land in t's coordinates, and discovery only adds to ψ."""

import dataclasses

import numpy as np
import torch
from scipy.spatial import cKDTree

from semanticflow_core.data.scene import Scene
from semanticflow_core.train.config import PRESETS
from semanticflow_core.train.data import TrainingPairs, pack, prepare_labels


def test_other_frames_land_on_frame_t_and_discovery_only_adds(sim_scene, tmp_path):
    loss = dataclasses.replace(
        PRESETS["tiny"].loss, cluster_target_frames=2, discover_slow_movers=True, smc=0.0
    )
    cfg = dataclasses.replace(PRESETS["tiny"], loss=loss)
    labels = prepare_labels([sim_scene], cfg.coarse, tmp_path / "labels")
    ds = TrainingPairs([sim_scene], labels, cfg)
    with Scene(sim_scene) as scene:
        assert len(scene) == 4
        f1 = scene.frame(1)
        ground = ds.labels[0].frame(1, f1.num_points).ground
        here = f1.points[ds._keep(f1.points, ground)]
        others = ds._other_frames(0, 1, 2)
        assert sorted(o.k for o in others) == [-1, 1, 2]  # frames 0, 2 and 3
        tree = cKDTree(here)
        for o in others:
            # the static world (most points) lies on frame t's own points, within the
            # sensor's spacing (0.4° at 10-20 m) ...
            landed = np.median(tree.query(o.points)[0])
            assert landed < 0.2
            # ... where the frame as the sensor saw it lies metres off (the ego moved)
            assert np.median(tree.query(scene.frame(1 + o.k).points[::5])[0]) > 5 * landed
        sample = ds.compute(ds.index.index((0, 1)))
        psi = ds.labels[0].frame(1, f1.num_points).dufo[ds._keep(f1.points, ground)] > 0
        assert (sample.dyn0 >= psi).all()  # ψ is kept; discovery can only add to it
        # walkers are measured clusters with targets, and reach the loss through pack
        assert sample.walker.shape == (len(sample.pc0),)
        assert (sample.cluster0[sample.walker] > 0).all()
        assert sample.cluster_has[sample.walker].all()
        _, (x,) = pack([sample])
        assert torch.equal(x.walker, torch.from_numpy(sample.walker))
    assert len(ds._other_frames(0, 0, 2)) == 2  # frame 0 has only later frames
