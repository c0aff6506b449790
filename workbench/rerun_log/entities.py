"""The Rerun entity tree of DESIGN.md, and the timelines: the one place paths are spelled.

Everything of frame t is logged under ``world/ego``, whose Transform3D is frame t's pose
(world ← ego), so points, arrows and heatmaps are in frame t's coordinates and the viewer
places them in the world. Frame t+1's points are moved into t's coordinates by the ego
motion, so static structure overlaps and moving objects show up as doubled shapes.
"""

from __future__ import annotations

# -- timelines ----------------------------------------------------------------------------
FRAME = "frame"  # sequence: the frame index in the scene
SENSOR_TIME = "sensor_time"  # timestamp: the sweep's time
GRU_ITER = "gru_iter"  # sequence: GRU_ITER_STRIDE · frame + k (k = 0 for the frame's data)
# Each frame owns a block of the gru_iter timeline, so scrubbing it inside the block
# [STRIDE·t, STRIDE·t + K] replays frame t's refinement with the frame's points around it;
# a plain 1..K timeline would mix the iterations of every frame.
GRU_ITER_STRIDE = 100

# -- entities ---------------------------------------------------------------------------------
WORLD = "world"
EGO = "world/ego"
TRAJECTORY = "world/trajectory"
PC0 = "world/ego/lidar/pc0"
PC1 = "world/ego/lidar/pc1"
GROUND = "world/ego/lidar/ground"
COARSE = "world/ego/coarse"
DYNAMIC = "world/ego/coarse/dynamic"
CLUSTERS_RAW = "world/ego/coarse/clusters_raw"
CLUSTERS = "world/ego/coarse/clusters"
ICP_RESIDUALS = "world/ego/coarse/icp/residuals"
GRU = "world/ego/model/gru"
GRU_FLOW = "world/ego/model/gru/flow"
GRU_LABELS = "world/ego/model/gru/labels"
FLOW_PRED = "world/ego/flow/pred"
FLOW_GT = "world/ego/flow/gt"
FLOW_EPE = "world/ego/flow/epe"
FLOW_RESIDUAL = "world/ego/flow/residual"  # ‖F − F_ego‖ per point of t (needs an ego motion)
FLOW_CONFUSION = "world/ego/flow/confusion"
INSTANCES = "world/ego/instances"
INSTANCES_PRED = "world/ego/instances/pred"  # the instances bench scores
INSTANCES_SLOTS = "world/ego/instances/slots"  # the mask argmax (the paper's l̂)
INSTANCES_GT = "world/ego/instances/gt"
LOSS = "world/ego/loss"
COMPARE = "world/ego/compare"  # model B's layers, in an A/B recording (log --compare)
EPE_DELTA = "world/ego/compare/epe_delta"  # B's EPE minus A's (or ‖F_B − F_A‖)
DOC = "docs/frame"
CONFIG_DOC = "docs/config"
METRICS = "metrics"
HARM = "metrics/harm"  # without flow labels: metrics/harm/median, .../share/above_0.1, ...
MOTION = "metrics/motion"  # without flow labels: .../share_short, .../short_points, ...
TRAIN = "train"  # the live training view: train/loss/<term>, train/val/...

SEG_METRICS = ("ap", "pq", "f1", "precision", "recall", "miou", "ri")
FLOW_METRICS = ("bs", "fs", "fd", "three_way")


def loss_points(term: str) -> str:
    """Points3D heatmap of a loss term's per-point values."""
    return f"{LOSS}/{term}"


def compared(path: str) -> str:
    """Model B's copy of one of A's layers: ``world/ego/flow/pred`` →
    ``world/ego/compare/flow/pred``."""
    return path.replace(f"{EGO}/", f"{COMPARE}/", 1)


def metric(name: str) -> str:
    """A FrameState metric key (``loss/chamfer``, ``flow/bucket/CAR/dynamic``) as a path."""
    return f"{METRICS}/{name}"


def gru_time(frame: int, k: int = 0) -> int:
    return GRU_ITER_STRIDE * frame + k
