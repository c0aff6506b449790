"""Edges of the losses that mutation testing found unchecked (docs/testing.md): empty
frames, ties at the truncation and the minimum count, duplicate points, the search and
product that run off the CPU, and how ``loss_terms`` passes its settings on."""

import dataclasses

import numpy as np
import pytest
import torch

from semanticflow_core.losses import PRESETS, LossConfig, LossInputs, loss_terms
from semanticflow_core.losses.common import nearest, nearest_index_cdist
from semanticflow_core.losses.neighbourhoods import smc_graph, smc_neighbourhoods
from semanticflow_core.losses.seflow import chamfer_loss, cluster_targets, dynamic_chamfer_loss
from semanticflow_core.losses.semantic import balanced_focal_loss
from semanticflow_core.losses.terms import total, trace_terms, with_weights
from semanticflow_core.trace import Trace

T = torch.tensor


def test_nearest_in_an_empty_frame_is_infinitely_far():
    d, i = nearest(torch.zeros(3, 3), torch.zeros(0, 3))
    assert d.shape == (3,) and torch.isinf(d).all() and i.tolist() == [0, 0, 0]


def test_the_search_off_the_cpu_finds_the_same_neighbours():
    rng = np.random.default_rng(0)
    q, r = (torch.from_numpy(rng.normal(size=(n, 3)).astype(np.float32)) for n in (500, 300))
    _, kd = nearest(q, r)
    assert torch.equal(nearest_index_cdist(q, r, chunk=64), kd)


def test_neighbourhoods_of_an_empty_frame_have_the_right_shapes():
    nb = smc_neighbourhoods(np.zeros((0, 3)), k=4, radius=1.0, ball_k=6)
    assert nb.knn.shape == (0, 4) and nb.knn.dtype == np.int64
    assert nb.ball.shape == (0, 6) and nb.ball.dtype == np.int64
    assert nb.ball_ok.shape == (0, 6) and nb.ball_ok.dtype == bool


def test_a_duplicate_point_is_a_neighbour_and_no_point_its_own():
    """Three copies of one point: the KD-tree returns the copies in any order, the point
    itself not first. Each copy's neighbours are the two other copies, then x = 1."""
    pts = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    nb = smc_neighbourhoods(pts, k=2, radius=1.5, ball_k=3)
    for i in range(3):
        assert sorted(nb.knn[i]) == sorted({0, 1, 2} - {i})
        assert sorted(nb.ball[i]) == sorted({0, 1, 2, 3} - {i}) and nb.ball_ok[i].all()
    own = np.arange(len(pts))[:, None]
    assert not (nb.ball_ok & (nb.ball == own)).any()
    # x = 2 has one neighbour within 1.5 m; its two missing ball slots hold itself
    assert nb.ball[4].tolist() == [3, 4, 4] and nb.ball_ok[4].tolist() == [True, False, False]
    assert nb.ball.dtype == np.int64 and nb.knn.dtype == np.int64


def test_a_ball_larger_than_the_frame_is_padded_with_the_point_itself():
    pts = np.array([[0.0, 0, 0], [0.5, 0, 0]])
    nb = smc_neighbourhoods(pts, k=1, radius=1.0, ball_k=4)
    assert nb.ball.tolist() == [[1, 0, 0, 0], [0, 1, 1, 1]]
    assert nb.ball_ok.tolist() == [[True, False, False, False], [True, False, False, False]]


def test_the_graph_product_off_the_cpu_is_the_scipy_one():
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 3, (60, 3))
    g = smc_graph(smc_neighbourhoods(pts, k=4, radius=0.8, ball_k=5), 1.0, 0.5)
    x = torch.from_numpy(rng.normal(size=(60, 2)).astype(np.float32))
    torch.testing.assert_close(g.torch_matmul(x), g.matmul(x))
    torch.testing.assert_close(g.matmul(x), torch.from_numpy((g.W @ x.numpy()).astype(np.float32)))


def test_chamfer_counts_a_pair_exactly_at_the_truncation():
    term = chamfer_loss(T([[0.0, 0, 0]]), T([[2.0, 0, 0]]), truncate_m=2.0)  # d² = 4 = 2²
    assert term.counted.tolist() == [True] and term.counted1.tolist() == [True]
    assert term.value.item() == pytest.approx(8.0)


def test_dynamic_chamfer_needs_min_points_on_both_sides():
    pc = torch.zeros(10, 3)
    pc[:, 0] = torch.arange(10.0)
    moved = pc + T([0.5, 0.0, 0.0])
    dyn = torch.zeros(10, dtype=torch.bool)
    dyn[:8] = True  # exactly min_points
    enough = dynamic_chamfer_loss(moved, pc, dyn, dyn, min_points=8)
    assert enough.counted.sum() == 8 and enough.value.item() == pytest.approx(0.5)
    few = dyn.clone()
    few[7] = False
    for d0, d1 in ((few, dyn), (dyn, few)):
        none = dynamic_chamfer_loss(moved, pc, d0, d1, min_points=8)
        assert not none.counted.any() and not none.counted1.any() and none.value.item() == 0


def test_cluster_targets_go_on_past_a_cluster_without_a_dynamic_neighbour():
    """Cluster 1 has no dynamic point of t+1 near it; cluster 2 has, and its target
    comes from its point farthest from t+1 (x = 10, 0.56 m from its nearest, x = 10.55)."""
    pc0 = T([[0.0, 0, 0], [10.0, 0, 0], [10.5, 0, 0]])
    pc1 = T([[0.1, 0, 0], [10.6, 0, 0], [10.55, 0.1, 0]])
    dyn1 = T([False, True, True])
    cluster0 = T([1, 2, 2])
    target, has = cluster_targets(pc0, torch.zeros(3, 3), pc1, cluster0, dyn1)
    assert has.tolist() == [False, True, True]
    torch.testing.assert_close(target[1:], T([[0.55, 0.1, 0], [0.55, 0.1, 0]]))  # one motion


def test_focal_alpha_scales_the_term_and_defaults_to_one():
    logits = T([[0.3, -0.2], [-1.0, 0.4], [2.0, 0.0]])
    fg = T([True, False, True])
    one = balanced_focal_loss(logits, fg)
    assert one.value.item() == pytest.approx(balanced_focal_loss(logits, fg, 1.0).value.item())
    three = balanced_focal_loss(logits, fg, alpha=3.0)
    assert three.value.item() == pytest.approx(3 * one.value.item())


def _inputs():
    rng = np.random.default_rng(2)
    pc0 = torch.from_numpy(rng.uniform(-3, 3, (40, 3)).astype(np.float32))
    pc1 = pc0 + T([1.2, 0.0, 0.0])
    dyn = torch.zeros(40, dtype=torch.bool)
    dyn[:12] = True
    cluster = torch.where(dyn, 1, 0)
    return LossInputs(pc0, pc1, torch.zeros_like(pc0), dyn, dyn, cluster), rng


def test_loss_terms_pass_their_truncation_and_focal_settings_on():
    x, rng = _inputs()
    flow = torch.zeros(40, 3)
    logits = torch.from_numpy(rng.normal(size=(40, 3)).astype(np.float32))
    cfg = dataclasses.replace(PRESETS["full"], truncate_m=0.5, focal_alpha=2.5, focal_gamma=1.0)
    got = loss_terms(x, flow, logits, cfg)
    want = chamfer_loss(x.pc0 + flow, x.pc1, 0.5)
    assert got["chamfer"].value.item() == pytest.approx(want.value.item())
    assert got["chamfer"].value.item() != pytest.approx(chamfer_loss(x.pc0, x.pc1).value.item())
    dyn = dynamic_chamfer_loss(x.pc0 + flow, x.pc1, x.dyn0, x.dyn1, 0.5)
    assert got["dynamic_chamfer"].value.item() == pytest.approx(dyn.value.item())
    assert got["dynamic_chamfer"].counted.sum() < x.dyn0.sum()  # 1.2 m apart: beyond 0.5 m
    bf = balanced_focal_loss(logits, x.foreground, 2.5, 1.0, cfg.focal_beta)
    assert got["bf"].value.item() == pytest.approx(bf.value.item())


def test_trace_total_and_weights():
    x, rng = _inputs()
    logits = torch.from_numpy(rng.normal(size=(40, 3)).astype(np.float32))
    cfg = LossConfig(cluster=0, bf=0, rigid=0, smc=0, dom=0, static=2.0)
    terms = loss_terms(x, torch.zeros(40, 3), logits, cfg)
    trace = Trace()
    trace_terms(trace, terms, frame=7)
    got = trace.stage("loss", 7)
    for name, t in terms.items():
        np.testing.assert_array_equal(got[name], t.per_point.numpy())
        np.testing.assert_array_equal(got[f"{name}_counted"], t.counted.numpy())
        assert float(got[f"{name}_value"]) == pytest.approx(t.value.item())
    want = sum(getattr(cfg, k) * t.value.item() for k, t in terms.items())
    assert set(terms) == {"chamfer", "dynamic_chamfer", "static"}
    assert total(terms, cfg).item() == pytest.approx(want)
    empty = total({}, cfg)
    assert empty.shape == () and empty.item() == 0.0
    assert with_weights(cfg, static=0.5, dom=0.3) == dataclasses.replace(cfg, static=0.5, dom=0.3)


def test_a_fit_whose_weights_sum_to_one_is_a_fit():
    """Kabsch weights need not be counts: weights summing to 1 fit the same motion."""
    from semanticflow_core.geometry import rot_zyx
    from semanticflow_core.losses.semantic import kabsch

    src = torch.from_numpy(np.random.default_rng(3).normal(size=(20, 3)))
    R_true = torch.from_numpy(rot_zyx(0.3, 0.0, 0.1))
    dst = src @ R_true.T + torch.tensor([1.0, 2.0, 0.0], dtype=src.dtype)
    R, t = kabsch(src, dst, torch.full((1, 20), 1 / 20, dtype=src.dtype))
    torch.testing.assert_close(R[0], R_true)
    torch.testing.assert_close(t[0], torch.tensor([1.0, 2.0, 0.0], dtype=src.dtype))
