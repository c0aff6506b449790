"""Simulate a sequence: build a street, drive the ego through it, cast the LiDAR, and
write the scene with exact ground truth.

Ground truth. A return that hits actor k at time t lies at ``q = inv(T_k(t)) p_world`` in
the actor's frame; at t+1 that surface point is at ``T_k(t+1) q``. In frame t+1's ego
coordinates that is ``inv(E(t+1)) T_k(t+1) inv(T_k(t)) p_world``, and the flow is that
minus the point. Static returns keep ``p_world``, so their flow is exactly the ego flow.
Ids and categories come from which mesh the ray hit.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..data.frame import Frame
from ..data.scene import SceneWriter
from ..errors import InputError
from ..geometry import inv_se3, make_se3
from .config import SimConfig
from .lidar import Hits, MeshScene, beam_directions
from .mesh import merge
from .street import PART_ACTOR, PART_FOLIAGE, PART_GROUND
from .variety import real_street, varied
from .world import World, build_world

# Reflectivity for intensity: ground, structures, then per actor category (by index).
_REFLECT_GROUND, _REFLECT_STATIC, _REFLECT_ACTOR = 0.25, 0.5, 0.8
#: Timestamp of frame 0 (ns); frames follow at the LiDAR rate.
T0_NS = 1_700_000_000_000_000_000


@dataclass(frozen=True)
class SimFrame:
    """A simulated frame before ground truth is attached, plus what flow needs."""

    frame: Frame
    world_points: np.ndarray  # (N, 3) float64
    actor: np.ndarray  # (N,) int index into world.actors, -1 for background
    actor_poses: list[np.ndarray]  # world <- actor at this frame's time, per actor
    part: np.ndarray | None = None  # (N,) uint8 what each return hit (world.PART_*)


@dataclass(frozen=True)
class Scenes:
    """The ray-casting scenes of one street, built once: the ground and structures, and
    the see-through foliage (None unless ``WorldConfig.foliage``) with its own generator."""

    static: MeshScene  # ground is geometry ids[0]
    foliage: MeshScene | None = None
    foliage_rng: np.random.Generator | None = None


def _foliage(
    hs: Hits, hf: Hits, gap: float, depth_m: float, rng: np.random.Generator
) -> tuple[Hits, np.ndarray]:
    """Merge the foliage hits into the static ones: a ray that reaches a crown before
    anything else passes through it with chance ``gap`` (drawn per sweep) and otherwise
    returns from a leaf up to ``depth_m`` inside it (never behind the structure beyond).
    The leaf is fixed in the world, so its flow is the ego flow; only which leaves a sweep
    sees changes. Returns the merged hits and the mask of leaf returns."""
    n = len(hs.t)
    passes = rng.random(n) < gap
    depth = rng.uniform(0.0, depth_m, n)
    leaf = np.isfinite(hf.t) & (hf.t < hs.t) & ~passes
    t = np.where(leaf, np.minimum(hf.t + depth, hs.t), hs.t).astype(np.float32)
    merged = Hits(
        t,
        np.where(leaf, MeshScene.INVALID, hs.geometry),
        np.where(leaf, hf.primitive, hs.primitive),
        np.where(leaf[:, None], hf.normal, hs.normal),
    )
    return merged, leaf


def _cast_frame(
    world: World,
    scenes: Scenes,
    dirs: np.ndarray,
    cfg: SimConfig,
    t: float,
    ts: int,
    rng: np.random.Generator,
) -> SimFrame:
    lc = cfg.lidar
    ego = world.ego_pose(t)
    sensor_pose = make_se3(np.eye(3), np.array([lc.mount_x_m, 0.0, lc.mount_height_m]))
    world_sensor = ego @ sensor_pose
    origin = world_sensor[:3, 3]
    d_world = (dirs @ world_sensor[:3, :3].T).astype(np.float32)
    if lc.stacked_gap_m > 0:  # the second sensor: upside down (elevations mirrored), below
        flipped = dirs * np.array([1.0, 1.0, -1.0], np.float32)
        d_world = np.concatenate([d_world, (flipped @ world_sensor[:3, :3].T).astype(np.float32)])
        low = origin - lc.stacked_gap_m * world_sensor[:3, 2]
        origin = np.concatenate(
            [np.broadcast_to(origin, dirs.shape), np.broadcast_to(low, dirs.shape)]
        )

    poses = [a.pose(world.terrain, t) for a in world.actors]
    meshes = [a.mesh.transformed(T) for a, T in zip(world.actors, poses, strict=True)]
    owner = (
        np.concatenate([np.full(len(m.triangles), k, np.int32) for k, m in enumerate(meshes)])
        if meshes
        else np.zeros(0, np.int32)
    )
    dyn = MeshScene([merge(meshes)])

    static = scenes.static
    hs = static.cast(origin, d_world)
    leaf = None
    if scenes.foliage is not None:
        wc = cfg.world
        hf = scenes.foliage.cast(origin, d_world)
        assert scenes.foliage_rng is not None  # foliage comes with its generator
        hs, leaf = _foliage(hs, hf, wc.foliage_gap, wc.foliage_depth_m, scenes.foliage_rng)
    hd = dyn.cast(origin, d_world)
    use_dyn = hd.t < hs.t
    t_hit = np.where(use_dyn, hd.t, hs.t).astype(np.float64)
    normal = np.where(use_dyn[:, None], hd.normal, hs.normal)
    keep = np.isfinite(t_hit) & (t_hit >= lc.min_range_m) & (t_hit <= lc.max_range_m)
    keep &= rng.random(len(t_hit)) >= lc.dropout
    noise = rng.normal(0.0, lc.range_noise_m, len(t_hit))
    idx = np.flatnonzero(keep)
    r = t_hit[idx] + noise[idx]
    o = origin[idx] if origin.ndim == 2 else origin
    p_world = o + d_world[idx].astype(np.float64) * r[:, None]

    actor = np.full(len(idx), -1, np.int32)
    from_dyn = use_dyn[idx]
    actor[from_dyn] = owner[hd.primitive[idx][from_dyn]]
    ground = (~from_dyn) & (hs.geometry[idx] == static.ids[0])
    part = None
    if world.static_part is not None:
        on_static = (~from_dyn) & (hs.geometry[idx] == static.ids[-1]) & ~ground
        part = np.full(len(idx), PART_ACTOR, np.uint8)
        part[ground] = PART_GROUND
        part[on_static] = world.static_part[hs.primitive[idx][on_static]]
        if leaf is not None:
            part[(~from_dyn) & leaf[idx]] = PART_FOLIAGE

    instance = np.zeros(len(idx), np.int32)
    category = np.zeros(len(idx), np.uint8)
    ids = np.array([a.instance_id for a in world.actors], np.int32)
    cats = np.array([a.category for a in world.actors], np.uint8)
    instance[from_dyn] = ids[actor[from_dyn]]
    category[from_dyn] = cats[actor[from_dyn]]

    refl = np.where(from_dyn, _REFLECT_ACTOR, np.where(ground, _REFLECT_GROUND, _REFLECT_STATIC))
    cos = np.abs(np.sum(normal[idx] * d_world[idx], axis=1))
    gain: float | np.ndarray = lc.intensity_gain
    if lc.intensity_noise > 0:  # drawn only when asked for (byte-identical scenes otherwise)
        gain = gain * np.exp(rng.normal(0.0, lc.intensity_noise, len(idx)))
    intensity = np.clip(255.0 * refl * np.clip(cos, 0.05, 1.0) * gain, 0, 255).astype(np.float32)

    points = (p_world - ego[:3, 3]) @ ego[:3, :3]
    frame = Frame(
        points=points.astype(np.float32),
        timestamp_ns=ts,
        pose=ego,
        ground_mask=ground,
        intensity=intensity,
        sensor_pose=sensor_pose,
        category=category,
        instance_id=instance,
    )
    return SimFrame(frame, p_world, actor, poses, part)


def _flow(sf: SimFrame, nxt: SimFrame) -> np.ndarray:
    """Exact flow of ``sf``'s points to the time of ``nxt``, in ``nxt``'s ego coordinates."""
    moved = sf.world_points.copy()
    order = np.argsort(sf.actor, kind="stable")
    bounds = np.searchsorted(sf.actor[order], np.arange(len(sf.actor_poses) + 1))
    for k in range(len(sf.actor_poses)):
        sel = order[bounds[k] : bounds[k + 1]]
        if len(sel):
            motion = nxt.actor_poses[k] @ inv_se3(sf.actor_poses[k])
            moved[sel] = moved[sel] @ motion[:3, :3].T + motion[:3, 3]
    ego1 = nxt.frame.pose
    assert ego1 is not None  # every simulated frame has its pose
    in1 = (moved - ego1[:3, 3]) @ ego1[:3, :3]
    return (in1 - sf.frame.points.astype(np.float64)).astype(np.float32)


def world_for(cfg: SimConfig) -> tuple[World, np.random.Generator]:
    """The street ``cfg`` describes, and the generator left for the sensor's noise."""
    rng = np.random.default_rng(cfg.seed)
    return build_world(cfg.world, cfg.frames / cfg.lidar.rate_hz, rng), rng


def sim_frames(cfg: SimConfig, world: World | None = None) -> Iterator[SimFrame]:
    """The frames of ``cfg``'s scene in order, before ground truth (what
    :func:`simulate_scene` writes, with each return's ``part`` for inspection). ``world``
    replaces the street ``cfg`` lays out (a hand-placed case; the sensor noise stays
    ``cfg.seed``'s)."""
    dt = 1.0 / cfg.lidar.rate_hz
    laid_out, rng = world_for(cfg)
    world = laid_out if world is None else world
    scenes = Scenes(MeshScene([world.ground, world.static]))
    if world.foliage is not None:  # its own generator: the sensor noise stays cfg.seed's
        scenes = Scenes(
            scenes.static, MeshScene([world.foliage]), np.random.default_rng([cfg.seed, 2])
        )
    dirs = beam_directions(cfg.lidar)
    for i in range(cfg.frames):
        ts = T0_NS + round(i * dt * 1e9)
        yield _cast_frame(world, scenes, dirs, cfg, i * dt, ts, rng)


def simulate_scene(
    cfg: SimConfig,
    out: str | Path,
    progress: Callable[[int, int], None] | None = None,
    world: World | None = None,
) -> int:
    """Simulate ``cfg.frames`` frames into the scene file ``out``; returns frames written.
    ``world``: a hand-placed street instead of ``cfg``'s (:func:`sim_frames`)."""
    import dataclasses

    attrs = {
        "source": "semanticflow-simulator",
        "config": cfg.to_dict(),
        "config_digest": cfg.digest(),
        "has_gt": True,
    }
    if world is not None:  # the config no longer describes the street
        attrs["world"] = "hand-placed"
    frames = sim_frames(cfg, world)
    with SceneWriter(out, attrs=attrs) as w:
        nxt = next(frames)
        for i in range(cfg.frames):
            cur = nxt
            frame, ego_motion = cur.frame, None
            if i + 1 < cfg.frames:
                nxt = next(frames)
                assert nxt.frame.pose is not None and frame.pose is not None
                ego_motion = inv_se3(nxt.frame.pose) @ frame.pose
                flow = _flow(cur, nxt)
                frame = dataclasses.replace(
                    frame, flow=flow, flow_valid=np.ones(frame.num_points, bool)
                )
            w.add(frame, ego_motion=ego_motion)
            if progress:
                progress(i + 1, cfg.frames)
        return w.count


def simulate_scenes(
    cfg: SimConfig,
    out_dir: str | Path,
    scenes: int,
    progress: Callable[[int, int], None] | None = None,
    on_skip: Callable[[Path], None] | None = None,
    vary: bool = False,
    street: str = "plain",
) -> list[Path]:
    """``scenes`` scenes into ``out_dir`` as ``scene_000.h5`` ...; scene k uses a seed
    derived from ``cfg.seed`` and k, so scenes differ but every run reproduces them.
    ``vary`` draws each scene's sensor and street from that seed (:func:`.variety.varied`);
    the scene file records the config it was drawn. ``street="real"`` adds the real
    street's elements to each scene, drawn from a generator of their own
    (:func:`.variety.real_street`), so the ``vary`` draws stay what they were.

    Resumable: a scene file that already holds the same config (by digest) is kept and
    ``on_skip`` is called, so an interrupted run picks up where it stopped.
    """
    import dataclasses

    out_dir = Path(out_dir)
    paths = []
    seeds = np.random.SeedSequence(cfg.seed).generate_state(scenes)
    for k in range(scenes):
        path = out_dir / f"scene_{k:03d}.h5"
        scene_cfg = dataclasses.replace(cfg, seed=int(seeds[k]))
        if vary:  # a generator of its own, so the scene's noise stream stays cfg.seed's
            scene_cfg = varied(scene_cfg, np.random.default_rng([int(seeds[k]), 1]))
        if street == "real":
            scene_cfg = real_street(scene_cfg, np.random.default_rng([int(seeds[k]), 3]))
        elif street != "plain":
            raise InputError("--street", f"unknown street {street!r}; one of plain, real")
        if _holds(path, scene_cfg):
            if on_skip:
                on_skip(path)
        else:
            simulate_scene(scene_cfg, path, progress)
        paths.append(path)
    return paths


def _holds(path: Path, cfg: SimConfig) -> bool:
    """True when ``path`` is a complete scene simulated with ``cfg``."""
    import h5py

    if not path.is_file():
        return False
    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("config_digest") == cfg.digest() and len(f) == cfg.frames
    except OSError:
        return False
