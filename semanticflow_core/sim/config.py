"""Simulator configuration: the LiDAR, the world's contents, and the sequence."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..config import Config, param
from ..errors import InputError


@dataclass(frozen=True)
class LidarConfig(Config):
    """A spinning multi-beam LiDAR. Defaults: a 32-beam sensor over -25°..+15° at 10 Hz."""

    beams: int = param(32, "number of laser beams (rows)", lo=1, hi=256)
    fov_down_deg: float = param(-25.0, "elevation of the lowest beam (deg)", lo=-89.0, hi=0.0)
    fov_up_deg: float = param(15.0, "elevation of the highest beam (deg)", lo=-45.0, hi=89.0)
    azimuth_steps: int = param(1800, "firings per revolution (1800 = 0.2° steps)", lo=8, hi=8192)
    rate_hz: float = param(10.0, "revolutions per second (frame rate)", lo=0.5, hi=50.0)
    max_range_m: float = param(100.0, "returns beyond this range are dropped", lo=1.0, hi=500.0)
    min_range_m: float = param(1.5, "returns nearer than this are dropped", lo=0.0, hi=20.0)
    range_noise_m: float = param(0.02, "std of Gaussian range noise (m)", lo=0.0, hi=1.0)
    dropout: float = param(0.05, "probability that a return is lost", lo=0.0, hi=0.99)
    mount_x_m: float = param(1.2, "sensor position ahead of the ego origin (m)", lo=-5.0, hi=5.0)
    mount_height_m: float = param(
        1.8,
        "sensor height above the ground (m); the ego origin is on the ground under the rear axle",
        lo=0.2,
        hi=5.0,
    )

    stacked_gap_m: float = param(
        0.0,
        "a second, identical sensor mounted upside down this far below the first "
        "(Argoverse 2's up_lidar/down_lidar); 0 = one sensor",
        lo=0.0,
        hi=2.0,
    )
    intensity_gain: float = param(
        1.0, "scale of the returned intensity (sensors calibrate differently)", lo=0.01, hi=10.0
    )
    intensity_noise: float = param(
        0.0, "relative std of multiplicative intensity noise per return", lo=0.0, hi=2.0
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.fov_up_deg <= self.fov_down_deg:
            raise InputError("LidarConfig", "fov_up_deg must be above fov_down_deg")
        if self.min_range_m >= self.max_range_m:
            raise InputError("LidarConfig", "min_range_m must be below max_range_m")


@dataclass(frozen=True)
class WorldConfig(Config):
    """What a simulated street contains. Counts are per scene; speeds in m/s."""

    ego_speed_mps: float = param(8.0, "ego vehicle speed", lo=0.0, hi=40.0)
    ego_weave_m: float = param(
        0.6, "amplitude of the ego's slow lane weave (gives yaw)", lo=0.0, hi=3.0
    )
    slope: float = param(0.03, "road gradient along the street (rise per metre)", lo=-0.2, hi=0.2)
    cross_slope: float = param(0.01, "gradient across the street", lo=-0.2, hi=0.2)
    roughness_m: float = param(0.04, "amplitude of ground undulation (m)", lo=0.0, hi=0.5)
    road_half_width_m: float = param(8.5, "half width of the carriageway (m)", lo=3.0, hi=20.0)
    sidewalk_m: float = param(4.0, "sidewalk width between road and buildings (m)", lo=1.0, hi=20.0)
    building_gap: float = param(0.25, "fraction of the frontage without buildings", lo=0.0, hi=1.0)
    poles_per_100m: float = param(
        8.0, "poles (street lights, signs) per 100 m, per side", lo=0.0, hi=50.0
    )
    trees_per_100m: float = param(5.0, "trees and bushes per 100 m, per side", lo=0.0, hi=50.0)
    parked_cars: int = param(8, "parked cars (static foreground)", lo=0, hi=100)
    standing_pedestrians: int = param(5, "standing pedestrians (static foreground)", lo=0, hi=100)
    straight_cars: int = param(8, "cars driving straight along the lanes", lo=0, hi=100)
    turning_cars: int = param(3, "cars turning at the intersection", lo=0, hi=50)
    walking_pedestrians: int = param(6, "pedestrians walking or crossing", lo=0, hi=100)
    cyclists: int = param(3, "cyclists in the outer lanes", lo=0, hi=50)
    car_speed_mps: tuple[float, float] = dataclasses.field(
        default=(4.0, 13.0), metadata={"doc": "range of car speeds"}
    )
    walk_speed_mps: tuple[float, float] = dataclasses.field(
        default=(0.8, 1.8), metadata={"doc": "range of pedestrian speeds"}
    )
    bike_speed_mps: tuple[float, float] = dataclasses.field(
        default=(3.0, 6.5), metadata={"doc": "range of cyclist speeds"}
    )
    turn_radius_m: tuple[float, float] = dataclasses.field(
        default=(9.0, 16.0), metadata={"doc": "range of turning radii at the intersection"}
    )
    accelerating: float = param(
        0.0, "fraction of driving cars that accelerate or brake", lo=0.0, hi=1.0
    )
    accel_mps2: tuple[float, float] = dataclasses.field(
        default=(0.5, 3.0), metadata={"doc": "range of |acceleration| of those cars (m/s²)"}
    )

    # -- a street closer to real ones (``simulate --street real``). A model trained without
    # these moves static clutter, foliage and curbs on real sweeps; all are off by default,
    # and :meth:`to_dict` leaves them out while they are, so earlier configs keep their
    # digest and their scenes stay byte-identical.
    curb_m: float = param(
        0.15,
        "height of the curb between the road and the raised sidewalks (m); real curbs are "
        "10-20 cm, and a model must learn that the step is static",
        lo=0.0,
        hi=0.4,
    )
    sharp_curb: bool = param(
        False,
        "make the curb a vertical step (the ground mesh is refined at the curb line) instead "
        "of a ramp over the 1 m ground grid, as a real curb face returns",
    )
    foliage_gap: float = param(
        0.0,
        "chance, drawn per ray and sweep, that a ray passes through a tree crown, bush or "
        "hedge; > 0 makes vegetation see-through like real foliage, whose returns are sparse "
        "and change from sweep to sweep although it does not move",
        lo=0.0,
        hi=0.95,
    )
    foliage_depth_m: float = param(
        0.0,
        "a leaf return lies up to this far behind the crown's surface, drawn anew per sweep "
        "(leaves fill the crown's volume, they are not a shell)",
        lo=0.0,
        hi=2.0,
    )
    hedges_per_100m: float = param(
        0.0,
        "hedges (foliage boxes 0.6-1.6 m high) along the back of the sidewalk, per 100 m "
        "and side; foliage like the crowns",
        lo=0.0,
        hi=30.0,
    )
    signs_per_100m: float = param(
        0.0,
        "sign posts (a 5 cm pole with a plate 2-3 m up) at the curb, per 100 m and side; "
        "thin structures a model must not move",
        lo=0.0,
        hi=50.0,
    )
    clutter_per_100m: float = param(
        0.0,
        "street furniture (bins, bollards, benches) on the sidewalk, per 100 m and side; "
        "small static boxes the size of the foreground a model learns to move",
        lo=0.0,
        hi=100.0,
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in (
            "car_speed_mps",
            "walk_speed_mps",
            "bike_speed_mps",
            "turn_radius_m",
            "accel_mps2",
        ):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise InputError(f"WorldConfig.{name}", f"must be 0 <= lo <= hi, got {(lo, hi)}")

    @property
    def foliage(self) -> bool:
        """Vegetation is its own see-through geometry (sparse returns that change per sweep)."""
        return self.foliage_gap > 0 or self.foliage_depth_m > 0

    def to_dict(self) -> dict:
        """As :meth:`Config.to_dict`, less the real-street fields while they hold their
        defaults: a config written before they existed keeps its digest (and its scene
        file its bytes), and :meth:`from_dict` fills them back in."""
        d = super().to_dict()
        for name in STREET_FIELDS:
            if d[name] == _WORLD_DEFAULTS[name]:
                del d[name]
        return d


#: WorldConfig fields added for ``--street real``, written only when they are set.
STREET_FIELDS = (
    "curb_m",
    "sharp_curb",
    "foliage_gap",
    "foliage_depth_m",
    "hedges_per_100m",
    "signs_per_100m",
    "clutter_per_100m",
)
_WORLD_DEFAULTS = {f.name: f.default for f in dataclasses.fields(WorldConfig)}


@dataclass(frozen=True)
class SimConfig(Config):
    """One simulated sequence: its length, seed, world and sensor."""

    frames: int = param(20, "frames per scene", lo=1, hi=100000)
    seed: int = param(
        0, "random seed; the same seed gives a byte-identical file", lo=0, hi=2**32 - 1
    )
    lidar: LidarConfig = dataclasses.field(
        default_factory=LidarConfig, metadata={"doc": "the LiDAR"}
    )
    world: WorldConfig = dataclasses.field(
        default_factory=WorldConfig, metadata={"doc": "the street"}
    )

    def to_dict(self) -> dict:
        d = super().to_dict()
        d["world"] = self.world.to_dict()  # without its unset real-street fields
        return d
