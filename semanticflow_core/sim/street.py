"""Street furniture for the real street (``simulate --street real``), and the debug
labels of what each return hit.

Hedges line the back of the sidewalks; sign posts and clutter (bins, bollards) stand in
the 0.6 m next to the curb, where walking pedestrians (0.8 m and more from it) do not
pass; benches stand by the buildings. All of it is static background.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from .config import WorldConfig
from .mesh import Mesh, box, cylinder, merge

if TYPE_CHECKING:
    from .terrain import Terrain

# What a return hit, per point (a debug label, not written to the scene file): the tests
# find each kind of street element by it.
PART_GROUND, PART_BUILDING, PART_POLE, PART_TRUNK, PART_FOLIAGE = 0, 1, 2, 3, 4
PART_SIGN, PART_CLUTTER, PART_ACTOR = 5, 6, 255


def street_furniture(
    cfg: WorldConfig,
    terrain: Terrain,
    span: tuple[float, float],
    on_cross: Callable[[float, float], bool],
    put: Callable[[Mesh, int], None],
    rng: np.random.Generator,
) -> None:
    """Hedges, sign posts and clutter along both sides over ``span`` (x), skipping the
    crossing, each handed to ``put`` with its ``PART_*``."""
    rw, sw = cfg.road_half_width_m, cfg.sidewalk_m
    x0, x1 = span
    n = {
        k: (x1 - x0) / 100 * v
        for k, v in (
            ("hedge", cfg.hedges_per_100m),
            ("sign", cfg.signs_per_100m),
            ("clutter", cfg.clutter_per_100m),
        )
    }
    for side in (-1, 1):
        for _ in range(rng.poisson(n["hedge"])):
            length, depth, h = rng.uniform(3, 12), rng.uniform(0.6, 1.2), rng.uniform(0.6, 1.6)
            x = rng.uniform(x0, x1)
            if on_cross(x, length / 2 + 1):
                continue
            y = side * (rw + sw + depth / 2 - 0.1)
            z = float(terrain.height(x, y)) - 0.2
            put(box((length, depth, h + 0.2), (x, y, z + (h + 0.2) / 2)), PART_FOLIAGE)
        for _ in range(rng.poisson(n["sign"])):
            x = rng.uniform(x0, x1)
            if on_cross(x, 0.5):
                continue
            y = side * (rw + rng.uniform(0.25, 0.5))
            gz = float(terrain.height(x, y))
            plate_z = rng.uniform(2.0, 3.0)  # the plate's centre
            w, h = rng.uniform(0.4, 0.9), rng.uniform(0.4, 0.9)
            put(cylinder(rng.uniform(0.03, 0.05), plate_z + 0.2, (x, y, gz - 0.2), 6), PART_SIGN)
            # The plate faces the traffic (normal along the street), 5 cm in front of the post.
            put(box((0.03, w, h), (x - side * 0.08, y, gz + plate_z)), PART_SIGN)
        for _ in range(rng.poisson(n["clutter"])):
            x = rng.uniform(x0, x1)
            if on_cross(x, 1.5):
                continue
            kind = rng.choice(("bin", "bollard", "bench"))
            if kind == "bench":  # seat and back, by the buildings, facing the road
                y = side * (rw + sw - 0.25)
                gz = float(terrain.height(x, y))
                seat = box((1.8, 0.45, 0.45 + 0.2), (x, y, gz - 0.2 + 0.325))
                back = box((1.8, 0.06, 0.45), (x, y + side * 0.2, gz + 0.675))
                put(merge([seat, back]), PART_CLUTTER)
            elif kind == "bin":
                s = rng.uniform(0.4, 0.55)
                y = side * (rw + 0.3)
                gz = float(terrain.height(x, y))
                h = rng.uniform(0.8, 1.2)
                put(box((s, s, h + 0.2), (x, y, gz - 0.2 + (h + 0.2) / 2)), PART_CLUTTER)
            else:
                y = side * (rw + 0.3)
                gz = float(terrain.height(x, y))
                h = rng.uniform(0.7, 1.0)
                put(cylinder(rng.uniform(0.08, 0.12), h + 0.2, (x, y, gz - 0.2), 8), PART_CLUTTER)
