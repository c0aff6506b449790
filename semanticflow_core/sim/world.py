"""A procedural street: terrain, static structures, and actors with rigid trajectories.

Layout: a straight street along +x with a crossing street at ``x_cross``. Buildings,
walls, poles and trees line both sides; parked cars and standing pedestrians are static
foreground; cars drive the lanes or turn at the crossing with constant yaw rate,
pedestrians walk the sidewalks or cross the road, cyclists ride the outer lanes. Every
actor moves rigidly: its pose at any time comes from its motion model, which is what
makes the ground-truth flow exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import categories as cat
from .config import WorldConfig
from .mesh import (
    Mesh,
    box,
    car_shape,
    cyclist_shape,
    cylinder,
    merge,
    pedestrian_shape,
    sphere,
)
from .street import (
    PART_BUILDING,
    PART_FOLIAGE,
    PART_POLE,
    PART_TRUNK,
    street_furniture,
)
from .terrain import CROSS_HALF_WIDTH_M, Terrain


@dataclass(frozen=True)
class Actor:
    """A foreground object: a mesh in its own frame, a speed and yaw rate at t = 0, and a
    constant acceleration along its path.

    With yaw rate ω = 0 it moves on a line; otherwise on a circle of radius v/ω. An
    accelerating actor keeps that curvature ω/v and covers s(t) = v t + ½ a t² of it,
    stopping rather than reversing when it brakes to a halt.
    """

    instance_id: int
    category: int
    mesh: Mesh
    size: np.ndarray
    x0: float
    y0: float
    yaw0: float
    speed: float = 0.0
    yaw_rate: float = 0.0
    accel: float = 0.0

    def planar(self, t: float) -> tuple[float, float, float]:
        v, w = self.speed, self.yaw_rate
        if self.accel != 0.0:
            return self._accelerated(t)
        if abs(w) < 1e-9:
            return (
                self.x0 + v * t * np.cos(self.yaw0),
                self.y0 + v * t * np.sin(self.yaw0),
                self.yaw0,
            )
        yaw = self.yaw0 + w * t
        x = self.x0 + v / w * (np.sin(yaw) - np.sin(self.yaw0))
        y = self.y0 - v / w * (np.cos(yaw) - np.cos(self.yaw0))
        return x, y, yaw

    def _accelerated(self, t: float) -> tuple[float, float, float]:
        v, a = self.speed, self.accel
        if a < 0 and v + a * t < 0:  # braked to a stop at t = -v/a
            t = -v / a
        s = v * t + 0.5 * a * t * t
        kappa = self.yaw_rate / v if v > 1e-9 else 0.0
        if abs(kappa) < 1e-9:
            return self.x0 + s * np.cos(self.yaw0), self.y0 + s * np.sin(self.yaw0), self.yaw0
        yaw = self.yaw0 + kappa * s
        x = self.x0 + (np.sin(yaw) - np.sin(self.yaw0)) / kappa
        y = self.y0 - (np.cos(yaw) - np.cos(self.yaw0)) / kappa
        return x, y, yaw

    def pose(self, terrain: Terrain, t: float) -> np.ndarray:
        return terrain.pose(*self.planar(t))


@dataclass(frozen=True)
class World:
    terrain: Terrain
    ground: Mesh
    static: Mesh  # buildings, walls, poles, vegetation (background, category 0)
    actors: tuple[Actor, ...]
    ego_lane_y: float
    ego_x0: float
    ego_speed: float
    ego_weave: float
    weave_period_s: float
    static_part: np.ndarray | None = None  # (F,) uint8 PART_* of each static triangle
    foliage: Mesh | None = None  # see-through vegetation (WorldConfig.foliage), else None

    def ego_planar(self, t: float) -> tuple[float, float, float]:
        w = 2 * np.pi / self.weave_period_s
        x = self.ego_x0 + self.ego_speed * t
        y = self.ego_lane_y + self.ego_weave * np.sin(w * t)
        dydt = self.ego_weave * w * np.cos(w * t)
        return x, y, float(np.arctan2(dydt, max(self.ego_speed, 1e-3)))

    def ego_pose(self, t: float) -> np.ndarray:
        return self.terrain.pose(*self.ego_planar(t))


def build_world(cfg: WorldConfig, duration_s: float, rng: np.random.Generator) -> World:
    """Lay out a street long enough for the ego to drive ``duration_s`` with margin."""
    travel = cfg.ego_speed_mps * duration_s
    x_lo, x_hi = -70.0, travel + 70.0
    x_cross = float(rng.uniform(10.0, max(travel, 10.0) + 20.0))
    k = 4
    terrain = Terrain(
        slope=cfg.slope,
        cross_slope=cfg.cross_slope,
        amps=cfg.roughness_m * rng.uniform(0.3, 1.0, k) / np.sqrt(k),
        wave=rng.uniform(-1, 1, (k, 2)) * 2 * np.pi / rng.uniform(6.0, 25.0, (k, 1)),
        phase=rng.uniform(0, 2 * np.pi, k),
        road_half_width=cfg.road_half_width_m,
        x_cross=x_cross,
        curb_m=cfg.curb_m,
    )
    rw, sw = cfg.road_half_width_m, cfg.sidewalk_m
    ground = terrain.mesh(x_lo - 40, x_hi + 40, -(rw + sw + 40), rw + sw + 40, sharp=cfg.sharp_curb)

    def on_cross(x: float, half: float) -> bool:
        return abs(x - x_cross) < CROSS_HALF_WIDTH_M + half

    static: list[Mesh] = []
    parts: list[int] = []  # PART_* of each mesh in ``static``
    foliage: list[Mesh] = []  # crowns, bushes and hedges when they are see-through

    def put(mesh: Mesh, part: int) -> None:
        if part == PART_FOLIAGE and cfg.foliage:
            foliage.append(mesh)
        else:
            static.append(mesh)
            parts.append(part)

    for side in (-1, 1):
        x = x_lo - 30
        while x < x_hi + 30:  # building frontage with gaps and walls
            length = rng.uniform(8, 26)
            if not on_cross(x + length / 2, length / 2 + 2):
                depth, height = rng.uniform(8, 16), rng.uniform(5, 22)
                y = side * (rw + sw + depth / 2 + rng.uniform(0, 2))
                z = float(terrain.height(x + length / 2, y)) - 1.0
                if rng.random() > cfg.building_gap:
                    put(
                        box((length, depth, height + 1), (x + length / 2, y, z + (height + 1) / 2)),
                        PART_BUILDING,
                    )
                elif rng.random() < 0.6:
                    wy = side * (rw + sw + 0.3)
                    wh = rng.uniform(1.0, 2.5)
                    put(
                        box((length, 0.3, wh + 1), (x + length / 2, wy, z + (wh + 1) / 2)),
                        PART_BUILDING,
                    )
            x += length + rng.uniform(0.5, 4)
        span = x_hi - x_lo + 60
        for _ in range(rng.poisson(cfg.poles_per_100m * span / 100)):
            px = rng.uniform(x_lo - 30, x_hi + 30)
            if on_cross(px, 0.5):
                continue
            py = side * (rw + 0.6)
            put(
                cylinder(
                    rng.uniform(0.08, 0.18),
                    rng.uniform(3.5, 9.0),
                    (px, py, float(terrain.height(px, py)) - 0.2),
                    8,
                ),
                PART_POLE,
            )
        for _ in range(rng.poisson(cfg.trees_per_100m * span / 100)):
            px = rng.uniform(x_lo - 30, x_hi + 30)
            if on_cross(px, 2.5):
                continue
            py = side * (rw + rng.uniform(1.5, sw - 0.5))
            gz = float(terrain.height(px, py))
            if rng.random() < 0.65:  # tree: trunk and crown
                trunk = rng.uniform(2.0, 3.5)
                r = rng.uniform(1.2, 2.6)
                put(
                    cylinder(rng.uniform(0.15, 0.3), trunk + 0.3, (px, py, gz - 0.2), 8),
                    PART_TRUNK,
                )
                put(sphere(r, (px, py, gz + trunk + r * 0.8), 6), PART_FOLIAGE)
            else:  # bush
                put(sphere(rng.uniform(0.5, 1.1), (px, py, gz + 0.3), 5), PART_FOLIAGE)

    actors: list[Actor] = []

    def add(kind: str, x: float, y: float, yaw: float, v: float = 0.0, w: float = 0.0) -> None:
        accel = 0.0
        # Drawn only when asked for, so worlds without acceleration stay byte-identical.
        if kind == "car" and v > 0 and cfg.accelerating > 0 and rng.random() < cfg.accelerating:
            accel = float(rng.choice((-1, 1)) * rng.uniform(*cfg.accel_mps2))
        shape = {"car": car_shape, "ped": pedestrian_shape, "bike": cyclist_shape}[kind]
        category = {
            "car": cat.INDEX["REGULAR_VEHICLE"],
            "ped": cat.INDEX["PEDESTRIAN"],
            "bike": cat.INDEX["BICYCLIST"],
        }[kind]
        mesh, size = shape(rng)
        actors.append(Actor(len(actors) + 1, category, mesh, size, x, y, yaw, v, w, accel))

    # Two lanes each way (+x on y < 0), a cycle lane, then parking along the curb.
    lanes = (-0.5 * rw, -0.2 * rw, 0.2 * rw, 0.5 * rw)
    # One speed per lane, so cars in a lane never drive through each other.
    lane_speed = [rng.uniform(*cfg.car_speed_mps) for _ in lanes]
    ego_lane = lanes[1]
    lane_speed[1] = cfg.ego_speed_mps  # traffic in the ego's lane keeps its pace
    ego_x0 = 0.0

    placed: list[tuple[float, float, float]] = []  # (x, y, radius) at t = 0

    def clear(x: float, y: float, half: float) -> bool:
        """No actor within reach of (x, y) at t = 0, and away from the ego's start."""
        if abs(x - ego_x0) < half + 6 and abs(y - ego_lane) < 1.0:
            return False
        return all(np.hypot(x - px, y - py) > half + pr + 1.0 for px, py, pr in placed)

    def free_x(half: float, y: float, avoid_cross: bool = True, tries: int = 40) -> float | None:
        """A clear position along the street at lateral offset ``y``, or None."""
        for _ in range(tries):
            x = rng.uniform(x_lo + 10, x_hi - 10)
            if (not avoid_cross or not on_cross(x, half)) and clear(x, y, half):
                return x
        return None

    def place(
        kind: str, x: float | None, y: float, yaw: float, v: float = 0.0, w: float = 0.0
    ) -> None:
        if x is None:  # no room left: fewer actors rather than overlapping ones
            return
        add(kind, x, y, yaw, v, w)
        placed.append((x, y, float(np.hypot(*actors[-1].size[:2]) / 2)))

    for _ in range(cfg.parked_cars):
        y = rng.choice((-1, 1)) * (rw - 1.1)
        place("car", free_x(2.6, y), y, 0.0 if y < 0 else np.pi)
    for _ in range(cfg.standing_pedestrians):
        y = rng.choice((-1, 1)) * (rw + rng.uniform(0.8, sw - 0.4))
        place("ped", free_x(0.4, y), y, rng.uniform(-np.pi, np.pi))
    for _ in range(cfg.straight_cars):
        li = int(rng.integers(0, 4))
        place(
            "car",
            free_x(2.6, lanes[li], avoid_cross=False),
            lanes[li],
            0.0 if lanes[li] < 0 else np.pi,
            lane_speed[li],
        )
    for _ in range(cfg.turning_cars):
        for _try in range(10):  # enter the turn a little before the crossing, left or right
            radius = rng.uniform(*cfg.turn_radius_m)
            v = rng.uniform(*cfg.car_speed_mps) * 0.7
            heading_pos = rng.random() < 0.5
            lane = lanes[rng.integers(0, 2)] if heading_pos else lanes[rng.integers(2, 4)]
            x = x_cross - (radius * 0.6 + rng.uniform(0, 6)) * (1 if heading_pos else -1)
            if clear(x, lane, 2.6):
                place(
                    "car",
                    x,
                    lane,
                    0.0 if heading_pos else np.pi,
                    v,
                    rng.choice((-1, 1)) * v / radius,
                )
                break
    for _ in range(cfg.walking_pedestrians):
        v = rng.uniform(*cfg.walk_speed_mps)
        side = rng.choice((-1, 1))
        if rng.random() < 0.35:  # crossing the road at the crossing
            x, y = x_cross + rng.uniform(-5, 5), side * (rw + 1.0)
            place("ped", x if clear(x, y, 0.4) else None, y, -side * np.pi / 2, v)
        else:
            y = side * (rw + rng.uniform(0.8, sw - 0.4))
            place("ped", free_x(0.4, y), y, rng.choice((0.0, np.pi)), v)
    bike_speed = {side: rng.uniform(*cfg.bike_speed_mps) for side in (-1, 1)}
    for _ in range(cfg.cyclists):
        side = int(rng.choice((-1, 1)))
        y = side * (rw - 2.55)  # one speed per cycle lane, so riders never meet
        place("bike", free_x(1.0, y), y, 0.0 if side < 0 else np.pi, bike_speed[side])

    weave_period_s = float(rng.uniform(6.0, 12.0))
    if cfg.hedges_per_100m or cfg.signs_per_100m or cfg.clutter_per_100m:
        # A generator of its own (spawning draws nothing), so that everything above comes
        # out the same with or without the furniture.
        street_furniture(cfg, terrain, (x_lo - 30, x_hi + 30), on_cross, put, rng.spawn(1)[0])
    return World(
        terrain=terrain,
        ground=ground,
        static=merge(static),
        actors=tuple(actors),
        ego_lane_y=ego_lane,
        ego_x0=ego_x0,
        ego_speed=cfg.ego_speed_mps,
        ego_weave=cfg.ego_weave_m,
        weave_period_s=weave_period_s,
        static_part=np.repeat(np.array(parts, np.uint8), [len(m.triangles) for m in static]).astype(
            np.uint8
        ),
        foliage=merge(foliage) if cfg.foliage else None,
    )
