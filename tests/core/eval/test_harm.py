"""Harm scores without flow labels: known answers worked out by hand."""

import math

import numpy as np
import pytest

from semanticflow_core.errors import InputError
from semanticflow_core.eval.flow import EvalRegionConfig
from semanticflow_core.eval.harm import (
    HarmConfig,
    ground_height,
    pair_harm,
    pool_harm,
)
from semanticflow_core.geometry import make_se3

YAW = np.deg2rad(2.0)
EGO = make_se3(
    np.array([[np.cos(YAW), -np.sin(YAW), 0], [np.sin(YAW), np.cos(YAW), 0], [0, 0, 1]]),
    np.array([0.8, 0.05, 0.01]),
)
UNIT = np.array([1.0, 2.0, 2.0]) / 3.0  # the direction of the added flow

# Ground at z = -0.3 within 20 m; far ground at z = 2 would make the median of all ground
# points 2.0 and move every height band.
GROUND = [(3, 0, -0.3), (0, 3, -0.3), (-3, 0, -0.2), (30, 0, 2), (0, 30, 2), (-30, 0, 2)]
GROUND += [(0, -30, 2)]
GZ = -0.3
# (x, y, height above ground, extra flow |d|): 10 non-ground points, 3 of them harmed.
STATIC = [
    (5, 0, 0.2, 0.0),  # range 0-10, height < 0.5
    (0, 5, 1.0, 0.15),  # 0-10, 0.5-1.5, harmed
    (15, 0, 2.0, 0.02),  # 10-20, 1.5-3
    (0, -15, 4.0, 0.15),  # 10-20, 3+, harmed
    (25, 0, 0.7, 0.02),  # 20-35, 0.5-1.5
    (-25, 0, 2.5, 0.04),  # 20-35, 1.5-3
    (30, 25, 0.3, 0.04),  # 35+ (r = 39.1 m, a corner of the box), < 0.5
    (-30, -25, 6.0, 0.15),  # 35+, 3+, harmed
    (-7, 0, 1.2, 0.0),  # 0-10, 0.5-1.5
    (0, 12, 0.1, 0.06),  # 10-20, < 0.5
]


def _ego_flow(points):
    return points @ EGO[:3, :3].T + EGO[:3, 3] - points


def _scene():
    """points, flow, ego flow, ground of the 10-point construction, plus a harmed ground
    point and a harmed point outside the 70 m box, neither of which may count."""
    ng = np.array([(x, y, h + GZ) for x, y, h, _ in STATIC], float)
    extra = np.array([d for *_, d in STATIC])
    pts = np.vstack([ng, np.array(GROUND, float), [[50.0, 0.0, 1.0]]])
    ego = _ego_flow(pts)
    add = np.zeros_like(pts)
    add[:10] = extra[:, None] * UNIT
    add[10] = 0.5 * UNIT  # a ground point, harmed
    add[-1] = 0.5 * UNIT  # outside the box, harmed
    ground = np.zeros(len(pts), bool)
    ground[10 : 10 + len(GROUND)] = True
    return pts, ego + add, ego, ground


def test_deviation_and_bands_of_ten_static_points():
    pts, flow, ego, ground = _scene()
    psi = np.zeros(len(pts), np.uint8)  # ψ calls everything static
    h = pair_harm(pts, flow, ego, ground, psi)
    assert h.points == 10
    # sorted d: 0, 0, .02, .02, .04, .04, .06, .15, .15, .15
    assert h.median_m == pytest.approx(0.04)
    assert h.high_m == pytest.approx(0.15)  # p90: between the 9th and 10th, both 0.15
    assert h.share_above(0.05) == pytest.approx(0.4)
    assert h.share_above(0.1) == pytest.approx(0.3)
    assert h.share_above(0.2) == 0.0
    assert h.ground_z_m == pytest.approx(GZ)
    assert (h.static.points, h.static.harmed) == (10, 3) and h.static_share == pytest.approx(0.3)
    assert [(b.label, b.points, b.harmed) for b in h.range_bands] == [
        ("0-10 m", 3, 1),
        ("10-20 m", 3, 1),
        ("20-35 m", 2, 0),
        ("35+ m", 2, 1),
    ]
    assert [(b.label, b.points, b.harmed) for b in h.height_bands] == [
        ("< 0.5 m", 3, 0),
        ("0.5-1.5 m", 3, 1),
        ("1.5-3 m", 2, 0),
        ("3+ m", 2, 2),
    ]
    assert h.instances is None  # no predicted instances given


def test_without_psi_only_the_deviation_is_scored():
    pts, flow, ego, ground = _scene()
    h = pair_harm(pts, flow, ego, ground, None, np.ones(len(pts), int))
    assert h.share_above(0.1) == pytest.approx(0.3) and h.psi_pairs == 0
    assert h.static is None and h.range_bands is None and h.height_bands is None
    assert h.instances is None and math.isnan(h.static_share)
    # No ground mask: the ground points count too (3 of 17 near ground, one harmed).
    h = pair_harm(pts, flow, ego, None)
    assert h.points == 17 and h.share_above(0.1) == pytest.approx(4 / 17)


def test_psi_dynamic_points_and_instances_on_static_points():
    # (instance, ψ dynamic, |d|) per point, all 1 m up, spread along x inside the box.
    spec = [
        *[(7, 0, 0.08), (7, 0, 0.15), (7, 1, 0.22), (7, 0, 0.15)],  # 3/4 static, mean 0.15
        *[(3, 0, 0.3)] * 6,  # all static, mean 0.3
        *[(5, 0, 0.05), (5, 0, 0.05), (5, 1, 0.05), (5, 1, 0.05)],  # exactly half static
        *[(9, 1, 0.5)] * 2,  # all dynamic by ψ
        (0, 1, 1.0),  # ψ dynamic, no instance: not in the static counts
    ]
    n = len(spec)
    pts = np.column_stack([np.linspace(-20, 20, n), np.full(n, 2.0), np.full(n, 0.7)])
    pts = np.vstack([pts, [[-2, 0, -0.3], [2, 0, -0.3]], [[60, 0, 1.2]]])  # ground, out of box
    inst = np.array([s[0] for s in spec] + [0, 0, 11])
    psi = np.array([s[1] for s in spec] + [0, 0, 0], np.uint8)
    ego = _ego_flow(pts)
    flow = ego.copy()
    flow[:n] += np.array([s[2] for s in spec])[:, None] * UNIT
    flow[-1] += 0.3 * UNIT  # instance 11, static, outside the box: not scored
    ground = np.zeros(len(pts), bool)
    ground[n : n + 2] = True
    h = pair_harm(pts, flow, ego, ground, psi, inst)
    # static: 3 of instance 7 (0.08 is below 0.1), 6 of 3, 2 of 5 -> 11, harmed 2 + 6
    assert (h.static.points, h.static.harmed) == (11, 8)
    assert [(i.instance_id, i.points) for i in h.instances] == [(3, 6), (7, 4)]
    big, small = h.instances
    assert big.static_share == 1.0 and big.mean_deviation_m == pytest.approx(0.3)
    assert small.static_share == 0.75 and small.mean_deviation_m == pytest.approx(0.15)
    listed = h.to_dict()["instances"]  # what `eval --json` writes
    assert listed[0] == {"instance": 3, "points": 6, "static_share": 1.0,
                         "mean_deviation_m": pytest.approx(0.3)}  # fmt: skip
    assert sum(b.points for b in h.height_bands) == 11
    assert [b.points for b in h.height_bands] == [0, 11, 0, 0]  # 1 m above z = -0.3
    # A stricter share lists only instance 3.
    strict = pair_harm(pts, flow, ego, ground, psi, inst, HarmConfig(instance_static_share=0.8))
    assert [i.instance_id for i in strict.instances] == [3]


def test_pooling_counts_points_not_pairs():
    pts, flow, ego, ground = _scene()
    a = pair_harm(pts, flow, ego, ground, np.zeros(len(pts)), np.zeros(len(pts), int))
    # Pair b: 30 static points 5 m out, each off by 0.01 m; ψ all static.
    pb = np.column_stack([np.full(30, 5.0), np.linspace(-3, 3, 30), np.full(30, 1.0)])
    eb = _ego_flow(pb)
    inst = np.r_[np.full(5, 4), np.zeros(25, int)]
    fb = eb + 0.01 * UNIT
    fb[:5] += 0.2 * UNIT
    b = pair_harm(pb, fb, eb, None, np.zeros(30), inst)
    pooled = pool_harm([a, b], pair_ids=[12, 13])
    assert pooled.pairs == 2 and pooled.points == 40 and pooled.psi_pairs == 2
    # 3 harmed of 10 and 5 of 30: 8 / 40 = 0.2, not the mean of 0.3 and 1/6.
    assert pooled.share_above(0.1) == pytest.approx(8 / 40)
    assert (pooled.static.points, pooled.static.harmed) == (40, 8)
    # pooled d: 0, 0, .01 x 25, ... -> the 20th and 21st are both 0.01
    assert pooled.median_m == pytest.approx(0.01, abs=1e-6)
    assert [b.points for b in pooled.range_bands] == [33, 3, 2, 2]
    assert [(i.pair, i.instance_id, i.points) for i in pooled.instances] == [(13, 4, 5)]
    assert pooled.instances[0].mean_deviation_m == pytest.approx(0.21)
    d = pooled.to_dict()
    assert d["above"]["0.1"] == {"points": 8, "share": pytest.approx(0.2)}
    assert d["instances"][0]["pair"] == 13 and d["ground_z_m"] is None


def test_ground_height_falls_back_as_the_coarse_stage_does():
    from semanticflow_core.geometry import ground_height as coarse_height

    pts = np.array([[30.0, 0, 1.0], [0, 30, 3.0], [0, 1, 5.0], [1, 0, 7.0]])
    far = np.array([True, True, False, False])  # no ground within 20 m: all ground
    none = np.zeros(4, bool)  # no ground: the 5th percentile of z
    assert ground_height(pts, far) == pytest.approx(2.0) == coarse_height(pts, far)
    assert ground_height(pts, none) == pytest.approx(np.percentile(pts[:, 2], 5))
    assert ground_height(pts, none) == pytest.approx(coarse_height(pts, none))
    assert ground_height(pts, none, HarmConfig(ground_fallback_percentile=0.0)) == 1.0


def test_config_and_shapes_are_checked():
    with pytest.raises(InputError, match="increasing"):
        HarmConfig(range_edges_m=(20.0, 10.0))
    with pytest.raises(InputError, match="positive"):
        HarmConfig(deviation_thresholds_m=(0.0, 0.1))
    with pytest.raises(InputError, match="harm_threshold_m"):
        HarmConfig(harm_threshold_m=0.0)
    cfg = HarmConfig(region=EvalRegionConfig(half_extent_m=10.0))
    assert HarmConfig.from_dict(cfg.to_dict()) == cfg
    pts, flow, ego, ground = _scene()
    assert pair_harm(pts, flow, ego, ground, cfg=cfg).points == 3  # |x|, |y| <= 10
    with pytest.raises(InputError, match="psi"):
        pair_harm(pts, flow, ego, ground, np.zeros(3))
    with pytest.raises(InputError, match="flow"):
        pair_harm(pts, flow[:5], ego, ground)


def test_a_pair_with_no_point_in_the_box_has_shares_of_nan_and_named_fields():
    from semanticflow_core.eval.harm import HarmConfig, pair_harm

    pts = np.array([[500.0, 0, 1.0], [0, 600.0, 1.0]])  # both far outside the box
    h = pair_harm(pts, np.zeros((2, 3)), np.zeros((2, 3)), None, psi=np.zeros(2, bool))
    assert h.points == 0 and np.isnan(h.share_above(0.1))
    d = h.to_dict()
    assert set(d) == {"pairs", "points", "median_m", "high_m", "above", "psi_pairs", "static",
                      "range_bands", "height_bands", "instances", "ground_z_m"}  # fmt: skip
    assert d["above"]["0.1"] == {"points": 0, "share": None}
    assert len(d["range_bands"]) == len(HarmConfig().range_edges_m) + 1


def test_pooling_nothing_gives_an_empty_float32_record():
    from semanticflow_core.eval.harm import pool_harm

    p = pool_harm([])
    assert p.pairs == 0 and p.points == 0 and p.deviation_m.dtype == np.float32
    assert math.isnan(p.median_m)
