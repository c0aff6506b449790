"""Configuration of the coarse stage (Algorithm 1, step 1 of the paper).

Every threshold declares its bounds and slider step once, here; the Viser and Streamlit
controls are built from these declarations.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..config import Config, param
from ..errors import InputError


@dataclass(frozen=True)
class GroundConfig(Config):
    """Ground segmentation. Ground never enters clustering."""

    method: str = param(
        "auto",
        "'scene': the scene's ground_mask (AV2 map raster, simulator); 'grid': the local "
        "lowest-surface fallback; 'patchwork': Patchwork++ (pypatchworkpp, its defaults, "
        "the sensor's height from the frame's sensor pose); 'auto': the scene's mask when "
        "it has one, else 'grid' (measured better than Patchwork++, docs/coarse.md)",
        choices=("auto", "scene", "grid", "patchwork"),
    )
    cell_m: float = param(1.0, "grid fallback: BEV cell size (m)", lo=0.2, hi=5.0, step=0.1)
    window_cells: int = param(
        5, "grid fallback: cells over which the local ground is the lowest return", lo=1, hi=31
    )
    height_m: float = param(
        0.25,
        "grid fallback: points this close above the local ground are ground (m)",
        lo=0.02,
        hi=1.0,
        step=0.01,
    )


@dataclass(frozen=True)
class DynamicConfig(Config):
    """Coarse dynamic ψ: DUFOMap ray casting, the ratio test of eq. 1, and a cluster vote."""

    resolution_m: float = param(0.2, "DUFOMap voxel size (m)", lo=0.05, hi=1.0, step=0.05)
    d_s: float = param(0.2, "DUFOMap d_s: how far hits are inflated (m)", lo=0.0, hi=2.0, step=0.05)
    d_p: int = param(1, "DUFOMap d_p: how many voxels unknown space is inflated", lo=0, hi=5)
    ratio_tau: float = param(
        0.02,
        "τ_r of eq. 1: a point is dynamic when its distance to the nearest point of t+1, "
        "after ego-motion compensation, exceeds τ_r times its range",
        lo=0.001,
        hi=0.5,
        step=0.001,
    )
    ratio_span: int = param(
        1,
        "1: the ratio test against t+1 only (eq. 1); k > 1: also against frames t ± k, "
        "where a walker has moved k times as far (0.13 m a sweep is below τ_r at 10 m in "
        "one frame, not in four), voting whole clusters (ratio_span_vote; docs/coarse.md)",
        lo=1,
        hi=10,
    )
    ratio_span_tau: float = param(
        0.02,
        "τ_r of the test against frames t ± ratio_span (the smaller ratio where both exist)",
        lo=0.001,
        hi=0.5,
        step=0.001,
    )
    ratio_span_vote: float = param(
        0.6,
        "a vote cluster with at least this share of its points failing the test against "
        "t ± ratio_span becomes dynamic whole (ratio_span > 1)",
        lo=0.0,
        hi=1.0,
        step=0.05,
        lo_open=True,
    )
    combine: str = param(
        "or",
        "how DUFOMap and the ratio test combine: or, and, dufomap, ratio",
        choices=("or", "and", "dufomap", "ratio"),
    )
    vote_ratio: float = param(
        0.2,
        "a non-ground cluster becomes dynamic when at least this share of its points is; "
        "0 turns the vote off",
        lo=0.0,
        hi=1.0,
        step=0.05,
    )
    vote_eps_m: float = param(
        0.8, "DBSCAN eps of the vote's clusters (m)", lo=0.05, hi=5.0, step=0.05, lo_open=True
    )
    vote_min_dufomap: int = param(
        3,
        "below vote_ratio_alone, the vote only spreads over a cluster holding at least this "
        "many DUFOMap points: the ratio test alone flags occlusion edges of static walls",
        lo=0,
        hi=1000,
    )
    vote_ratio_alone: float = param(
        0.4,
        "a cluster with at least this share in ψ becomes dynamic even without DUFOMap "
        "points (slow or turning objects, which DUFOMap rarely sees leave their space)",
        lo=0.0,
        hi=1.0,
        step=0.05,
    )
    vote_voxel_m: float = param(
        0.2,
        "the vote clusters voxel centres of this size (m); 0 clusters every point",
        lo=0.0,
        hi=1.0,
        step=0.05,
    )
    min_range_m: float = param(
        1.0, "points nearer than this are never dynamic (m)", lo=0.0, hi=50.0, step=0.5
    )
    max_range_m: float = param(
        100.0, "points farther than this are never dynamic (m)", lo=1.0, hi=500.0, step=1.0
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.min_range_m >= self.max_range_m:
            raise InputError("DynamicConfig", "min_range_m must be below max_range_m")


@dataclass(frozen=True)
class ClusterConfig(Config):
    """Instance clusters of the dynamic points, refined by temporal consensus (eq. 3)."""

    method: str = param("dbscan", "dbscan or hdbscan (scikit-learn)", choices=("dbscan", "hdbscan"))
    eps_m: float = param(0.8, "DBSCAN eps (m)", lo=0.0, hi=5.0, step=0.05, lo_open=True)
    min_samples: int = param(5, "DBSCAN/HDBSCAN min_samples", lo=1, hi=200)
    min_cluster_points: int = param(10, "clusters smaller than this are dropped", lo=1, hi=10000)
    z_scale: float = param(
        0.5,
        "heights are multiplied by this before clustering: far objects are sampled by "
        "beams far apart vertically, so a full-weight z splits them (1 = isotropic, 0 = BEV)",
        lo=0.0,
        hi=1.0,
        step=0.05,
    )
    voxel_m: float = param(
        0.1,
        "DBSCAN runs on voxel centres of this size, weighted by their point counts "
        "(the same core-point rule, far fewer neighbours); 0 clusters every point",
        lo=0.0,
        hi=1.0,
        step=0.05,
    )
    consensus: bool = param(True, "apply the temporal consensus of eq. 3")
    match_shift_m: float = param(
        3.0,
        "consensus: the largest centroid shift between frames for a match (m)",
        lo=0.1,
        hi=20.0,
        step=0.1,
    )
    support_m: float = param(
        0.6,
        "consensus: a point is supported when a point of the matched cluster, moved by "
        "the centroid shift, lies this close (m)",
        lo=0.05,
        hi=5.0,
        step=0.05,
    )


@dataclass(frozen=True)
class EgoConfig(Config):
    """Ego motion F_ego: coarse-to-fine point-to-plane ICP (open3d) between the static
    points (ground included: it pins pitch, roll and height) of t and t+1.

    Level l of ``levels`` (0 = coarsest) uses voxel ``voxel_m · 2.2^(L−1−l)``,
    correspondence distance ``max_corr_m / 2.2^l`` and Tukey width
    ``kernel_m · 3^(L−1−l)``: with the defaults 0.73/0.33/0.15 m voxels, 1.5/0.68/0.31 m
    correspondences and 0.45/0.15/0.05 m kernels.
    """

    voxel_m: float = param(0.15, "finest ICP voxel (m)", lo=0.02, hi=2.0, step=0.01)
    max_range_m: float = param(
        40.0,
        "ICP uses the points within this range of the ego (m): beyond it a 32-beam sensor's "
        "rings are too far apart for a surface normal, and ICP aligns the rings instead "
        "(it then halves a 0.27° pitch change, docs/coarse.md)",
        lo=5.0,
        hi=1000.0,
        step=5.0,
    )
    min_planarity: float = param(
        0.15,
        "ICP's targets are the points whose neighbourhood spreads in two directions: the "
        "middle eigenvalue of its covariance at least this share of the largest. A stretch "
        "of one ring is a line, whose 'normal' holds the rings in place; 0 keeps every point",
        lo=0.0,
        hi=1.0,
        step=0.05,
    )
    max_corr_m: float = param(
        1.5, "coarsest correspondence distance (m)", lo=0.1, hi=10.0, step=0.1
    )
    kernel_m: float = param(
        0.05, "finest Tukey robust kernel width (m)", lo=0.005, hi=2.0, step=0.005
    )
    levels: int = param(3, "coarse-to-fine levels", lo=1, hi=6)
    iterations: int = param(20, "ICP iterations per level, at most", lo=1, hi=500)
    converged: float = param(
        1e-6,
        "a level ends when ICP's fitness and inlier RMSE each change by less than this in "
        "one iteration (absolute, as open3d's criteria; open3d's default). 1e-4 saves a "
        "quarter of ICP's time but, started from identity, stopped a coarse level early, "
        "83 cm off (docs/coarse.md)",
        lo=0.0,
        hi=0.1,
        step=1e-5,
    )
    source_every: int = param(
        3,
        "ICP's finest level moves every k-th point of t onto all of t+1: a third of the "
        "source measured as accurate, at three quarters of the time (docs/coarse.md)",
        lo=1,
        hi=100,
    )
    engine: str = param(
        "small_gicp",
        "'small_gicp': the coarse levels by small_gicp's GICP, the finest by our "
        "point-to-plane ICP with its Tukey kernel (as accurate as 'own', ICP 1.6-1.8x "
        "faster on real sweeps, docs/coarse.md); 'own': every level ours (coarse/icp.py)",
        choices=("small_gicp", "own"),
    )
    gicp_voxel_m: float = param(
        0.5,
        "engine 'small_gicp': the voxel of its GICP step, before our finest level (m)",
        lo=0.05,
        hi=5.0,
        step=0.05,
    )
    threads: int = param(
        1,
        "threads for small_gicp and for the finest level's KD-tree queries. The labels are "
        "bit-identical from run to run with 1; with more, small_gicp's sums come in thread "
        "order and the ego motion can differ in its last bits (docs/coarse.md)",
        lo=1,
        hi=64,
    )
    step_converged: float = param(
        1e-4,
        "our ICP's levels also end when a step turns by less than this (rad) and moves by "
        "less than this (m): the Tukey-weighted steps shrink by about a third an "
        "iteration, and the last ones below 0.1 mm change nothing measurable (a sixth of "
        "ICP's time, docs/coarse.md); 0 = only the fitness/RMSE rule of 'converged'",
        lo=0.0,
        hi=0.01,
        step=1e-6,
    )
    min_fitness: float = param(
        0.3,
        "below this inlier share ICP is rejected and the fallback used",
        lo=0.0,
        hi=1.0,
        step=0.05,
    )
    max_pose_deviation_m: float = param(
        1.0,
        "ICP is rejected when it moves this far from the pose's answer (m)",
        lo=0.01,
        hi=10.0,
        step=0.05,
    )


@dataclass(frozen=True)
class CoarseConfig(Config):
    """All of the coarse stage."""

    ground: GroundConfig = dataclasses.field(
        default_factory=GroundConfig, metadata={"doc": "ground segmentation"}
    )
    dynamic: DynamicConfig = dataclasses.field(
        default_factory=DynamicConfig, metadata={"doc": "coarse dynamic ψ"}
    )
    cluster: ClusterConfig = dataclasses.field(
        default_factory=ClusterConfig, metadata={"doc": "instance clusters"}
    )
    ego: EgoConfig = dataclasses.field(
        default_factory=EgoConfig, metadata={"doc": "ego motion by ICP"}
    )


PRESETS: dict[str, CoarseConfig] = {
    "default": CoarseConfig(),
    # SeFlow's labeller: DUFOMap alone, HDBSCAN, no vote and no consensus.
    "seflow": CoarseConfig(
        dynamic=DynamicConfig(combine="dufomap", vote_ratio=0.0),
        cluster=ClusterConfig(method="hdbscan", consensus=False),
    ),
}
