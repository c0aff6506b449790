"""Loss weights and the terms' parameters (:class:`LossConfig`), and the presets: the rows
of the paper's Table 3. Free of torch, so the command line lists the presets quickly."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..config import Config, param

TERMS = ("chamfer", "dynamic_chamfer", "static", "cluster", "bf", "rigid", "smc", "dom")


@dataclass(frozen=True)
class LossConfig(Config):
    """Loss weights (0 switches a term off) and the terms' parameters."""

    chamfer: float = param(1.0, "weight of the truncated chamfer loss", lo=0.0, hi=100.0)
    dynamic_chamfer: float = param(1.0, "weight of the dynamic chamfer loss", lo=0.0, hi=100.0)
    static: float = param(1.0, "weight of the static flow loss", lo=0.0, hi=100.0)
    cluster: float = param(1.0, "weight of the cluster flow loss", lo=0.0, hi=100.0)
    cluster_balance: bool = param(
        False,
        "every cluster weighs the same in the cluster loss, not every point (beyond "
        "SeFlow): a walker's 60 points pull as hard as a close car's 1,000",
    )
    cluster_target: str = param(
        "seflow",
        "the cluster loss's targets: seflow (one translation per cluster, SeFlow eqs. 8-11) "
        "or rigid (each cluster's ICP fit to t+1, beyond the paper; losses/rigid_targets.py), "
        "or rigid_plane (the same fit polished point-to-plane, which a close car needs)",
        choices=("seflow", "rigid", "rigid_plane"),
    )
    cluster_target_frames: int = param(
        0,
        "slow clusters' targets measured over frames t-K ... t+K, K this (losses/"
        "slow_targets.py): a walker's 0.13 m a sweep is below a single fit's noise, its "
        "0.5 m over 4 frames is not; 0 = t+1 alone",
        lo=0,
        hi=16,
    )
    discover_slow_movers: bool = param(
        False,
        "with cluster_target_frames: person-sized clusters of the points ψ left static that "
        "move at walking speed along one line over those frames join ψ as moving clusters "
        "(losses/slow_targets.py); the coarse stage holds a third of the walkers' points",
    )
    slow_cluster_weight: float = param(
        1.0,
        "in the cluster loss, a walker's points (a cluster measured moving 0.06-0.5 m a "
        "sweep over t-K ... t+K, or discovered so; needs cluster_target_frames) weigh this "
        "many times another's: at 1 the pooled recipe does not learn them "
        "(docs/experiments/2026-12-24-walker-weight.md)",
        lo=0.0,
        hi=100.0,
    )
    bf: float = param(1.0, "weight of L_BF", lo=0.0, hi=100.0)
    rigid: float = param(1.0, "weight of L_Rigid", lo=0.0, hi=100.0)
    rigid_on_instances: bool = param(
        False,
        "L_Rigid fits the predicted instances (the mask head's foreground p_fg > 0.5 grouped "
        "by distance and flow, as inference decodes them) instead of the argmax slots, "
        "which put static walls and moving cars into one rigid body; off by default: no "
        "measured gain on test seeds at 1000 steps (docs/model.md)",
    )
    rigid_link_m: float = param(
        2.0, "L_Rigid instances: link distance (m)", lo=0.01, hi=20.0, lo_open=True
    )
    rigid_max_flow_diff_m: float = param(
        0.3,
        "L_Rigid instances: linked points' flows differ by less (m per frame)",
        lo=0.0,
        hi=10.0,
        lo_open=True,
    )
    smc: float = param(0.1, "weight of L_SMC", lo=0.0, hi=100.0)
    dom: float = param(0.1, "weight of L_DOM", lo=0.0, hi=100.0)
    truncate_m: float = param(
        2.0, "chamfer pairs farther than this are dropped (m)", lo=0.1, hi=20.0, lo_open=True
    )
    focal_alpha: float = param(1.0, "L_BF α (scale of both focal terms)", lo=0.0, hi=100.0)
    focal_gamma: float = param(2.0, "L_BF γ (focusing)", lo=0.0, hi=10.0)
    focal_beta: float = param(
        0.75, "L_BF β: foreground weight, 1 − β background (> 0.5: fg is rare)", lo=0.0, hi=1.0
    )
    smc_k: int = param(8, "L_SMC: k of the KNN neighbourhood N_k", lo=1, hi=256)
    smc_radius_m: float = param(
        0.5, "L_SMC: radius r of the ball query B_r (m)", lo=0.01, hi=10.0, lo_open=True
    )
    smc_ball_k: int = param(16, "L_SMC: at most this many points in B_r", lo=1, hi=256)
    smc_w_knn: float = param(1.0, "L_SMC: w_KNN", lo=0.0, hi=100.0)
    smc_w_ball: float = param(1.0, "L_SMC: w_BallQ", lo=0.0, hi=100.0)
    dom_delta_m: float = param(5.0, "L_DOM δ: pairs farther apart than this (m)", lo=0.0, hi=100.0)
    dom_points: int = param(
        1024,
        "L_DOM: every pair of up to this many foreground points counts; a frame with more "
        "uses a random subset of this size",
        lo=2,
        hi=10**5,
    )

    def active(self) -> tuple[str, ...]:
        return tuple(t for t in TERMS if getattr(self, t) > 0)


_SEFLOW: dict[str, Any] = {"bf": 0.0, "rigid": 0.0, "smc": 0.0, "dom": 0.0}
PRESETS: dict[str, LossConfig] = {
    "seflow": LossConfig(**_SEFLOW),
    "seflow+bf": LossConfig(**{**_SEFLOW, "bf": 1.0}),
    "seflow+bf+rigid": LossConfig(**{**_SEFLOW, "bf": 1.0, "rigid": 1.0}),
    "seflow+bf+rigid+smc": LossConfig(dom=0.0),
    "full": LossConfig(),
}
