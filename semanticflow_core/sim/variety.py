"""Named sensors close to the real datasets', and per-scene variety for training data.

``SENSORS`` holds a LiDAR close to each dataset the model meets (the calibration of the
Argoverse 2 log in ``../shared/data`` and the HDL-64E's data sheet for KITTI).
:func:`varied` draws one scene's sensor and street from a seed: the sensor, its noise,
dropout and intensity calibration, how crowded the street is, how fast its actors drive,
how many turn, accelerate or brake, and whether the ego drives or waits. The variety is
what a network trained on simulated scenes needs to meet unseen ones (docs/model.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .config import LidarConfig, SimConfig, WorldConfig

SENSORS: dict[str, LidarConfig] = {
    # The simulator's default: one 32-beam sensor, 100 m.
    "vlp32": LidarConfig(),
    # Argoverse 2: two VLP-32C stacked on the roof, the lower one upside down
    # (up_lidar 1.64 m, down_lidar 1.53 m above the ground, 1.35 m ahead of the rear axle).
    "av2": LidarConfig(
        beams=32,
        fov_down_deg=-25.0,
        fov_up_deg=15.0,
        azimuth_steps=1800,
        max_range_m=200.0,
        mount_x_m=1.35,
        mount_height_m=1.64,
        stacked_gap_m=0.115,
        range_noise_m=0.02,
    ),
    # KITTI: one Velodyne HDL-64E, 64 beams over -24.9°..+2°, 0.17° steps, 120 m.
    "kitti": LidarConfig(
        beams=64,
        fov_down_deg=-24.9,
        fov_up_deg=2.0,
        azimuth_steps=2083,
        max_range_m=120.0,
        mount_x_m=0.27,
        mount_height_m=1.73,
        range_noise_m=0.02,
    ),
}


def sensor(name: str) -> LidarConfig:
    from ..errors import InputError

    if name not in SENSORS:
        raise InputError("--sensor", f"unknown sensor {name!r}; one of {', '.join(SENSORS)}")
    return SENSORS[name]


def _count(rng: np.random.Generator, mean: float) -> int:
    return int(rng.poisson(max(mean, 0.0)))


def varied(base: SimConfig, rng: np.random.Generator) -> SimConfig:
    """One scene's config: ``base``'s frames and seed, with the sensor and the street drawn
    from ``rng``. The same generator state gives the same config."""
    name = str(rng.choice(sorted(SENSORS)))
    lidar = dataclasses.replace(
        SENSORS[name],
        range_noise_m=float(rng.uniform(0.005, 0.04)),
        dropout=float(rng.uniform(0.0, 0.2)),
        intensity_gain=float(np.exp(rng.uniform(np.log(0.5), np.log(2.0)))),
        intensity_noise=float(rng.uniform(0.0, 0.3)),
        mount_height_m=float(SENSORS[name].mount_height_m + rng.uniform(-0.1, 0.1)),
    )
    d = WorldConfig()
    # Crowded, normal or nearly empty streets.
    density = float(rng.choice((0.15, 0.6, 1.0, 1.6, 2.4)))
    car_lo = float(rng.uniform(1.0, 7.0))
    car_hi = float(min(22.0, car_lo + rng.uniform(3.0, 13.0)))
    ego_speed = 0.0 if rng.random() < 0.15 else float(rng.uniform(2.0, 16.0))
    world = dataclasses.replace(
        d,
        ego_speed_mps=ego_speed,
        ego_weave_m=float(rng.uniform(0.0, 1.2)),
        slope=float(rng.uniform(-0.06, 0.06)),
        cross_slope=float(rng.uniform(-0.02, 0.02)),
        roughness_m=float(rng.uniform(0.0, 0.08)),
        road_half_width_m=float(rng.uniform(6.0, 11.0)),
        sidewalk_m=float(rng.uniform(2.5, 6.0)),
        building_gap=float(rng.uniform(0.05, 0.6)),
        parked_cars=_count(rng, d.parked_cars * density),
        standing_pedestrians=_count(rng, d.standing_pedestrians * density),
        straight_cars=_count(rng, d.straight_cars * density),
        turning_cars=_count(rng, d.turning_cars * density),
        walking_pedestrians=_count(rng, d.walking_pedestrians * density),
        cyclists=_count(rng, d.cyclists * density),
        car_speed_mps=(car_lo, car_hi),
        walk_speed_mps=(0.5, float(rng.uniform(1.4, 2.4))),
        bike_speed_mps=(2.0, float(rng.uniform(4.0, 9.0))),
        accelerating=float(rng.uniform(0.0, 0.6)),
    )
    return dataclasses.replace(base, lidar=lidar, world=world)


#: The kinds of street ``simulate --street`` offers.
STREETS = ("plain", "real")


def real_street(base: SimConfig, rng: np.random.Generator) -> SimConfig:
    """``base`` with a street closer to real ones, drawn per scene from ``rng``: curbs of
    10-20 cm as vertical steps, see-through foliage (crowns, bushes and hedges whose returns
    are sparse and change per sweep), sign posts, street furniture, more trees, and the
    sensor mounted 1.6-2.0 m up. Everything it adds is static background; without it a
    model trained here moves vegetation, curbs, signs and clutter on real sweeps."""
    world = dataclasses.replace(
        base.world,
        curb_m=float(rng.uniform(0.10, 0.20)),
        sharp_curb=True,
        foliage_gap=float(rng.uniform(0.3, 0.6)),
        foliage_depth_m=float(rng.uniform(0.2, 0.8)),
        trees_per_100m=float(rng.uniform(4.0, 12.0)),
        hedges_per_100m=float(rng.uniform(2.0, 8.0)),
        signs_per_100m=float(rng.uniform(3.0, 10.0)),
        clutter_per_100m=float(rng.uniform(5.0, 20.0)),
    )
    lidar = dataclasses.replace(base.lidar, mount_height_m=float(rng.uniform(1.6, 2.0)))
    return dataclasses.replace(base, lidar=lidar, world=world)
