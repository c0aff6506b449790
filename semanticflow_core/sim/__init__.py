"""LiDAR simulator: traffic scenes as meshes, a spinning multi-beam LiDAR cast through
open3d's RaycastingScene, and exact scene-flow ground truth.

The names are imported on first use, so reading :mod:`.config` or the named sensors
(the command line's help) does not import open3d.
"""

from ..lazy import lazy_exports

_WHERE = {
    "LidarConfig": ".config",
    "SimConfig": ".config",
    "WorldConfig": ".config",
    "simulate_scene": ".simulate",
    "simulate_scenes": ".simulate",
    "SENSORS": ".variety",
    "sensor": ".variety",
    "varied": ".variety",
    "real_street": ".variety",
    "STREETS": ".variety",
}

__all__, __getattr__ = lazy_exports(__name__, _WHERE)
