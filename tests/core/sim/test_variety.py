"""Training-data variety: named sensors, a stacked sensor, intensity calibration,
accelerating actors, and per-scene configs drawn from a seed."""

import dataclasses

import h5py
import numpy as np
import pytest

from semanticflow_core.data import open_scene
from semanticflow_core.errors import InputError
from semanticflow_core.sim import SENSORS, LidarConfig, SimConfig, sensor, simulate_scenes, varied
from semanticflow_core.sim.mesh import box
from semanticflow_core.sim.simulate import simulate_scene
from semanticflow_core.sim.world import Actor


def _actor(**kw) -> Actor:
    return Actor(1, 1, box((1, 1, 1), (0, 0, 0.5)), np.ones(3), 0.0, 0.0, 0.0, **kw)


def test_accelerating_actor_by_hand():
    # s(t) = v t + a t² / 2 along the heading: v = 2, a = 1, t = 2 -> 4 + 2 = 6 m.
    x, y, yaw = _actor(speed=2.0, accel=1.0).planar(2.0)
    assert (x, y, yaw) == pytest.approx((6.0, 0.0, 0.0))
    # Braking at 1 m/s² from 2 m/s stops after 2 s and 2 m, and stays there.
    assert _actor(speed=2.0, accel=-1.0).planar(5.0)[0] == pytest.approx(2.0)
    # On a turn the curvature ω/v holds: a quarter circle of radius 4 (ω = 0.5, v = 2)
    # is 2π m of arc; with a = 1 that is covered when 2t + t²/2 = 2π.
    t = -2 + np.sqrt(4 + 4 * np.pi)
    x, y, yaw = _actor(speed=2.0, yaw_rate=0.5, accel=1.0).planar(t)
    assert (x, y, yaw) == pytest.approx((4.0, 4.0, np.pi / 2))
    # Without acceleration the constant-speed model is untouched.
    assert _actor(speed=2.0, yaw_rate=0.5).planar(np.pi)[2] == pytest.approx(np.pi / 2)


def test_stacked_sensor_and_intensity(tmp_path):
    one = dataclasses.replace(
        SENSORS["av2"], stacked_gap_m=0.0, azimuth_steps=360, dropout=0, range_noise_m=0
    )
    cfgs = {
        "one": SimConfig(frames=1, seed=3, lidar=one),
        "two": SimConfig(frames=1, seed=3, lidar=dataclasses.replace(one, stacked_gap_m=0.115)),
        "dim": SimConfig(frames=1, seed=3, lidar=dataclasses.replace(one, intensity_gain=0.5)),
    }
    frames = {}
    for name, cfg in cfgs.items():
        simulate_scene(cfg, tmp_path / f"{name}.h5")
        frames[name] = open_scene(tmp_path / f"{name}.h5").frame(0)
    # The upside-down sensor adds its own returns: the up sensor's are unchanged, first.
    n = frames["one"].num_points
    assert frames["two"].num_points > 1.3 * n
    np.testing.assert_array_equal(frames["two"].points[:n], frames["one"].points)
    # Its upward beams reach higher than the up sensor's (15° against 25° up).
    assert frames["two"].points[n:, 2].max() > frames["one"].points[:, 2].max()
    np.testing.assert_allclose(frames["dim"].intensity, frames["one"].intensity * 0.5, atol=1e-3)


def test_named_sensors():
    assert sensor("kitti").beams == 64 and sensor("av2").stacked_gap_m > 0
    with pytest.raises(InputError, match="unknown sensor 'hdl'; one of"):
        sensor("hdl")
    with pytest.raises(InputError, match="intensity_gain"):
        LidarConfig(intensity_gain=0.0)


def test_varied_scenes_are_reproducible_and_differ(tmp_path):
    a = [varied(SimConfig(frames=2), np.random.default_rng([s, 1])) for s in range(40)]
    b = [varied(SimConfig(frames=2), np.random.default_rng([s, 1])) for s in range(40)]
    assert [c.digest() for c in a] == [c.digest() for c in b]
    # Every sensor, stationary and moving ego, empty and crowded streets, accelerating cars.
    assert {c.lidar.beams for c in a} == {32, 64}
    assert any(c.lidar.stacked_gap_m > 0 for c in a)
    assert min(c.world.ego_speed_mps for c in a) == 0 < max(c.world.ego_speed_mps for c in a)
    cars = [c.world.straight_cars for c in a]
    assert min(cars) <= 2 and max(cars) >= 14
    assert all(0 <= c.world.accelerating <= 0.6 for c in a)
    base = SimConfig(frames=1, lidar=LidarConfig(azimuth_steps=90))
    paths = simulate_scenes(base, tmp_path, 2, vary=True)
    with h5py.File(paths[0]) as f0, h5py.File(paths[1]) as f1:
        assert f0.attrs["config_digest"] != f1.attrs["config_digest"]
    kept = []
    simulate_scenes(base, tmp_path, 2, vary=True, on_skip=kept.append)
    assert kept == paths  # resumable: the varied configs are drawn the same again
