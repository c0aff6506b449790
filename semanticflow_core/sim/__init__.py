"""LiDAR simulator: traffic scenes as meshes, a spinning multi-beam LiDAR cast through
open3d's RaycastingScene, and exact scene-flow ground truth."""

from .config import LidarConfig, SimConfig, WorldConfig
from .simulate import simulate_scene, simulate_scenes
from .variety import SENSORS, sensor, varied

__all__ = [
    "SENSORS",
    "LidarConfig",
    "SimConfig",
    "WorldConfig",
    "sensor",
    "simulate_scene",
    "simulate_scenes",
    "varied",
]
