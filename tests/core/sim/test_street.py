"""The real street (``simulate --street real``): its curbs, foliage, signs and clutter are
static in the ground truth, foliage returns change per sweep, and the default street is
byte for byte what it was."""

import dataclasses
import hashlib

import numpy as np
import pytest

from semanticflow_core.data import open_scene
from semanticflow_core.errors import InputError
from semanticflow_core.sim import LidarConfig, SimConfig, real_street, simulate_scenes
from semanticflow_core.sim.simulate import sim_frames, simulate_scene, world_for
from semanticflow_core.sim.street import (
    PART_ACTOR,
    PART_BUILDING,
    PART_CLUTTER,
    PART_FOLIAGE,
    PART_SIGN,
    PART_TRUNK,
)
from semanticflow_core.sim.world import CROSS_HALF_WIDTH_M

NEW_PARTS = (PART_FOLIAGE, PART_TRUNK, PART_SIGN, PART_CLUTTER)


def _real(seed: int, **world) -> SimConfig:
    base = SimConfig(frames=3, seed=seed, lidar=LidarConfig(azimuth_steps=1200, dropout=0.0))
    cfg = real_street(base, np.random.default_rng([seed, 3]))
    return dataclasses.replace(cfg, world=dataclasses.replace(cfg.world, **world))


def test_default_scenes_are_byte_identical(tmp_path):
    # Pinned from the simulator before the real street existed (h5py 3 / HDF5 1.14): the
    # new fields are off by default, draw nothing and are left out of the written config.
    cfg = SimConfig(frames=2, seed=5, lidar=LidarConfig(azimuth_steps=360))
    simulate_scene(cfg, tmp_path / "d.h5")
    digest = hashlib.sha256((tmp_path / "d.h5").read_bytes()).hexdigest()
    assert digest == "919dce6b939a2808745335ab1860f2f14caf2b0dd55d7103b06b6debc5ba7f5c"
    assert SimConfig().digest() == "085d1f5b7c957150"
    assert "foliage_gap" not in SimConfig().to_dict()["world"]


def test_real_street_elements_are_static(tmp_path):
    cfg = _real(4, clutter_per_100m=30.0, signs_per_100m=20.0)
    simulate_scene(cfg, tmp_path / "r.h5")
    scene, frames = open_scene(tmp_path / "r.h5"), list(sim_frames(cfg))
    world, _ = world_for(cfg)
    seen = dict.fromkeys((*NEW_PARTS, "curb"), 0)
    for i in range(scene.num_pairs):
        pair, part = scene.pair(i), frames[i].part
        f = pair.frame0
        np.testing.assert_array_equal(f.points, frames[i].frame.points)
        # Curb faces: ground returns on the curb line, between road and sidewalk height.
        w = f.points.astype(float) @ f.pose[:3, :3].T + f.pose[:3, 3]
        road = world.terrain.height(w[:, 0], np.sign(w[:, 1]) * (cfg.world.road_half_width_m - 0.1))
        dz = w[:, 2] - road
        curb = (
            f.ground_mask
            & (np.abs(np.abs(w[:, 1]) - cfg.world.road_half_width_m) < 0.05)
            & (np.abs(w[:, 0] - world.terrain.x_cross) > CROSS_HALF_WIDTH_M + 0.5)
            & (dz > 0.03)
            & (dz < cfg.world.curb_m - 0.03)
        )
        new = np.isin(part, NEW_PARTS) | curb
        for k in NEW_PARTS:
            seen[k] += int((part == k).sum())
        seen["curb"] += int(curb.sum())
        assert (f.instance_id[new] == 0).all() and (f.category[new] == 0).all()
        assert f.flow_valid[new].all()
        np.testing.assert_allclose(f.flow[new], pair.ego_flow()[new], atol=1e-5)
        assert not pair.dynamic_mask()[new].any()
    assert min(seen.values()) >= 20, seen


def test_foliage_returns_change_from_sweep_to_sweep():
    # A waiting ego: both sweeps from the same pose, without range noise or dropout.
    cfg = _real(6, ego_speed_mps=0.0, ego_weave_m=0.0)
    cfg = dataclasses.replace(cfg, frames=2, lidar=dataclasses.replace(cfg.lidar, range_noise_m=0))
    a, b = sim_frames(cfg)
    np.testing.assert_array_equal(a.frame.pose, b.frame.pose)

    def matched(part: int) -> float:
        """Share of sweep a's returns on ``part`` that sweep b repeats within 1 mm."""
        pa, pb = a.frame.points[a.part == part], b.frame.points[b.part == part]
        d = np.linalg.norm(pa[:, None] - pb[None], axis=2).min(1) if len(pb) else np.inf
        return float(np.mean(d < 1e-3))

    assert (a.part == PART_FOLIAGE).sum() > 300
    assert matched(PART_FOLIAGE) < 0.5  # sparse leaves, drawn anew each sweep
    assert matched(PART_BUILDING) > 0.95  # the walls return the same points
    assert not np.isin(a.part, (PART_ACTOR,)).all()


def test_real_street_config_is_drawn_per_scene(tmp_path):
    cfgs = [real_street(SimConfig(), np.random.default_rng([s, 3])) for s in range(20)]
    assert all(1.6 <= c.lidar.mount_height_m <= 2.0 for c in cfgs)
    assert all(0.1 <= c.world.curb_m <= 0.2 and c.world.foliage for c in cfgs)
    assert len({c.lidar.mount_height_m for c in cfgs}) == 20
    c = cfgs[0]
    assert SimConfig.from_dict(c.to_dict()) == c and c.digest() != SimConfig().digest()
    base = SimConfig(frames=1, lidar=LidarConfig(azimuth_steps=90))
    paths = simulate_scenes(base, tmp_path, 2, vary=True, street="real")
    kept = []
    simulate_scenes(base, tmp_path, 2, vary=True, street="real", on_skip=kept.append)
    assert kept == paths  # resumable: the same real streets are drawn again
    with pytest.raises(InputError, match="unknown street"):
        simulate_scenes(base, tmp_path / "x", 1, street="narrow")
