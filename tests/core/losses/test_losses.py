"""Known answers for every loss term, and scalar == documented reduction of per-point."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from semanticflow_core.geometry import rot_zyx
from semanticflow_core.losses.neighbourhoods import smc_graph, smc_neighbourhoods
from semanticflow_core.losses.seflow import (
    chamfer_loss,
    cluster_flow_loss,
    cluster_targets,
    dynamic_chamfer_loss,
    static_flow_loss,
)
from semanticflow_core.losses.semantic import (
    balanced_focal_loss,
    dom_loss,
    kabsch,
    rigid_loss,
    smoothness_loss,
)

T = torch.tensor


def _check_reduction(term):
    """The documented reduction, recomputed in numpy from the per-point values (not by
    ``losses.common``, which built ``value``)."""
    pp, on = term.per_point.detach().numpy().astype(np.float64), term.counted.numpy()
    if term.denominator is not None:
        want = pp[on].sum() / term.denominator
    else:
        want = pp[on].mean() if on.any() else 0.0
    if term.per_point1 is not None:
        pp1, on1 = term.per_point1.detach().numpy().astype(np.float64), term.counted1.numpy()
        want += pp1[on1].mean() if on1.any() else 0.0
    assert term.value.item() == pytest.approx(want, rel=1e-5, abs=1e-6)
    return term


def test_chamfer_by_hand():
    warped = T([[0.0, 0, 0]])
    pc1 = T([[1.0, 0, 0], [0, 3.0, 0]])
    term = _check_reduction(chamfer_loss(warped, pc1))
    # t -> t+1: d² = 1. t+1 -> t: d² = 1 and 9; 9 > 2² is truncated. 1 + mean([1]) = 2.
    assert term.value.item() == pytest.approx(2.0)
    assert term.per_point.tolist() == [1.0] and term.counted1.tolist() == [True, False]
    assert chamfer_loss(pc1, pc1).value.item() == 0.0


def test_dynamic_chamfer_uses_only_dynamic_points():
    rng = np.random.default_rng(0)
    pc0 = torch.from_numpy(rng.normal(size=(40, 3)).astype(np.float32))
    pc1 = pc0.clone()
    pc1[:20] += 1.0  # the dynamic half moved; the static half did not
    dyn = torch.zeros(40, dtype=torch.bool)
    dyn[:20] = True
    warped = pc0.clone()
    warped[:20] += 1.0
    term = _check_reduction(dynamic_chamfer_loss(warped, pc1, dyn, dyn))
    assert term.value.item() == pytest.approx(0.0, abs=1e-6)
    assert not term.counted[20:].any()
    few = dynamic_chamfer_loss(warped, pc1, dyn & False, dyn)
    assert few.value.item() == 0.0 and not few.counted.any()


def test_static_flow_by_hand():
    residual = T([[3.0, 4.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 2.0]])
    term = _check_reduction(static_flow_loss(residual, T([True, False, True])))
    assert term.value.item() == pytest.approx((5.0 + 2.0) / 2)


def test_static_term_measures_the_flow_beyond_the_ego_motion():
    """With the ego turning and driving, the static term is ‖F − F_ego‖ over the points
    outside ψ: 0 at F = F_ego, the mean ‖F_ego‖ at F = 0. The dynamic point never counts."""
    from semanticflow_core.losses import LossConfig, LossInputs, loss_terms

    pc0 = T([[10.0, 0, 0], [0, 5.0, 0], [-3.0, 4.0, 0], [1.0, 1.0, 1.0]])
    c, s_ = math.cos(0.1), math.sin(0.1)  # ego motion: 0.1 rad about z, then 1 m along x
    rot = T([[c, -s_, 0], [s_, c, 0], [0, 0, 1.0]])
    ego = pc0 @ rot.T + T([1.0, 0, 0]) - pc0
    dyn = T([False, False, False, True])
    x = LossInputs(pc0, pc0 + ego, ego, dyn, torch.zeros(4, dtype=torch.bool),
                   torch.zeros(4, dtype=torch.long))  # fmt: skip
    only = LossConfig(chamfer=0, dynamic_chamfer=0, cluster=0, bf=0, rigid=0, smc=0, dom=0)
    logits = torch.zeros(4, 2)
    at_ego = loss_terms(x, ego.clone(), logits, only)["static"]
    assert at_ego.value.item() == pytest.approx(0.0, abs=1e-6)
    at_zero = _check_reduction(loss_terms(x, torch.zeros(4, 3), logits, only)["static"])
    by_hand = np.linalg.norm(ego.numpy()[:3], axis=1).mean()
    assert by_hand > 0.5 and at_zero.value.item() == pytest.approx(by_hand, rel=1e-5)
    assert at_zero.counted.tolist() == [True, True, True, False]


def test_cluster_flow_pulls_to_the_moved_neighbour():
    pc0 = T([[0.0, 0, 0], [0, 5.0, 0], [0, 10.0, 0], [50.0, 0, 0]])
    pc1 = pc0 + T([1.0, 0, 0])
    cluster = T([1, 1, 1, 0])
    dyn1 = T([True, True, True, False])
    target, has = cluster_targets(pc0, torch.zeros_like(pc0), pc1, cluster, dyn1)
    assert has.tolist() == [True, True, True, False]
    assert torch.allclose(target[:3], T([1.0, 0, 0]).expand(3, 3))
    good = _check_reduction(cluster_flow_loss(target.clone(), target, has))
    assert good.value.item() == pytest.approx(0.0)
    still = cluster_flow_loss(torch.zeros_like(pc0), target, has)
    assert still.value.item() == pytest.approx(1.0)
    # No dynamic neighbour at t+1: the cluster gets no target.
    _, none = cluster_targets(pc0, torch.zeros_like(pc0), pc1, cluster, dyn1 & False)
    assert not none.any()


def test_balanced_focal_by_hand():
    # Three points; p_bg = σ(m⁰) = 0.5, 0.75, 0.25; y = 1, 0, 1 (in a cluster or not).
    logits = T([[0.0, 5.0], [math.log(3.0), -2.0], [-math.log(3.0), 7.0]], requires_grad=True)
    fg = T([True, False, True])
    term = _check_reduction(balanced_focal_loss(logits, fg, alpha=1.0, gamma=2.0, beta=0.75))
    a = 0.75 * (1 - 0.5) ** 2 * -math.log(0.5)  # fg point, p_fg = 0.5
    b = 0.25 * (1 - 0.75) ** 2 * -math.log(0.75)  # bg point, p_bg = 0.75
    c = 0.75 * (1 - 0.75) ** 2 * -math.log(0.75)  # fg point, p_fg = 0.75
    assert term.value.item() == pytest.approx((a + b + c) / 3, rel=1e-6)
    assert term.per_point.tolist() == pytest.approx([a, b, c], rel=1e-6)
    # σ on the background logit alone: the object slots get no gradient from L_BF.
    term.value.backward()
    assert (logits.grad[:, 0] != 0).all() and (logits.grad[:, 1:] == 0).all()
    # α scales both terms; β = 0.5 weighs them equally.
    half = balanced_focal_loss(logits.detach(), fg, alpha=2.0, gamma=2.0, beta=0.5)
    want = 2 * 0.5 / 0.75 * (a + c) + 2 * 0.5 / 0.25 * b
    assert half.value.item() == pytest.approx(want / 3, rel=1e-6)


def _rigid(points, R, t):
    return points @ R.T + t


def test_rigid_loss_zero_for_a_rigid_object_despite_background_probability():
    rng = np.random.default_rng(1)
    a = torch.from_numpy(rng.uniform(-2, 2, (60, 3)).astype(np.float32))
    Ra = torch.from_numpy(rot_zyx(0.3, 0.05, 0.0).astype(np.float32))
    flow = _rigid(a, Ra, T([1.0, 0.5, 0.0])) - a
    # softmax = [0.3, 0.7]: background probability 0.3, labelled slot 1 by argmax.
    logits = T([[math.log(0.3), math.log(0.7)]]).expand(60, 2)
    labels = logits.argmax(dim=1)
    term = _check_reduction(rigid_loss(a, flow, labels, num_classes=2))
    assert term.value.item() == pytest.approx(0.0, abs=1e-5)
    assert term.counted.all()


def test_rigid_loss_by_hand_for_a_non_rigid_flow():
    # Four points scaled by 2: the best rigid fit is the identity, each residual ‖p‖ = 1.
    sq = T([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])
    flow = sq.clone().requires_grad_(True)  # p + F = 2p
    labels = T([1, 1, 1, 1])
    term = _check_reduction(rigid_loss(sq, flow, labels, num_classes=3))
    assert term.value.item() == pytest.approx(4 / (4 * 2), abs=1e-6)  # Σ / (N·(C−1))
    assert term.per_point.tolist() == pytest.approx([1.0] * 4, abs=1e-6)
    term.value.backward()  # the gradient reaches F̂: pull each point back toward p
    np.testing.assert_allclose(flow.grad.numpy(), sq.numpy() / 8, atol=1e-6)


def test_rigid_loss_background_and_small_slots_never_count():
    rng = np.random.default_rng(2)
    pts = torch.from_numpy(rng.uniform(-3, 3, (20, 3)).astype(np.float32))
    wild = torch.from_numpy(rng.normal(size=(20, 3)).astype(np.float32))  # not rigid at all
    background = rigid_loss(pts, wild, torch.zeros(20, dtype=torch.long), num_classes=4)
    assert background.value.item() == 0.0 and not background.counted.any()
    labels = torch.zeros(20, dtype=torch.long)
    labels[:2] = 2  # two points: too few for a fit
    labels[5:12] = 3
    term = _check_reduction(rigid_loss(pts, wild, labels, num_classes=4))
    assert term.counted.tolist() == [i in range(5, 12) for i in range(20)]
    assert term.value.item() > 0


def test_rigid_on_instances_keeps_a_static_wall_out_of_a_moving_cars_body():
    """The argmax puts a wall and a car in one slot (as the trained network does); over the
    predicted instances the wall is background (sigmoid(m0) >= 0.5) and the car, moving
    rigidly, costs nothing."""
    from semanticflow_core.losses import PRESETS, LossInputs, loss_terms

    rng = np.random.default_rng(3)
    car = rng.uniform(0, 1, (80, 3)) * [4.0, 2.0, 1.5]  # 4 x 2 x 1.5 m at the origin
    wall = np.c_[rng.uniform(-5, 10, 120), np.full(120, 4.0), rng.uniform(0, 3, 120)]
    pc0 = torch.from_numpy(np.concatenate([car, wall]).astype(np.float32))
    flow = torch.zeros(200, 3)
    flow[:80] = T([1.0, 0.0, 0.0])  # 10 m/s, rigid
    logits = torch.zeros(200, 3)
    logits[:, 1] = 4.0  # slot 1 wins the argmax everywhere
    logits[:80, 0], logits[80:, 0] = -2.0, 2.0  # p_fg: car 0.88, wall 0.12
    x = LossInputs(pc0, pc0 + flow, torch.zeros_like(pc0), flow[:, 0] > 0, flow[:, 0] > 0,
                   (flow[:, 0] > 0).long())  # fmt: skip
    on = dataclasses.replace(PRESETS["full"], rigid_on_instances=True)
    inst = loss_terms(x, flow, logits, on)["rigid"]
    argmax = loss_terms(x, flow, logits, PRESETS["full"])["rigid"]  # the default: slots
    assert inst.value.item() == pytest.approx(0.0, abs=1e-5)
    assert inst.counted.tolist() == [True] * 80 + [False] * 120
    assert argmax.value.item() > 0.1 and argmax.counted.all()


def test_kabsch_by_label_is_kabsch_over_binary_masks():
    from semanticflow_core.losses.semantic import kabsch_by_label

    rng = np.random.default_rng(4)
    src = torch.from_numpy(rng.normal(size=(90, 3)))
    dst = (
        src @ torch.from_numpy(rot_zyx(0.4, 0.1, 0.0)).T
        + torch.from_numpy(rng.normal(size=(90, 3))) * 0.1
    )
    labels = torch.from_numpy(rng.integers(0, 4, 90))
    masks = (labels[None] == torch.arange(1, 4)[:, None]).double()
    for a, b in zip(kabsch_by_label(src, dst, labels, 3), kabsch(src, dst, masks), strict=True):
        torch.testing.assert_close(a, b)


def test_kabsch_fixes_a_mirrored_target():
    """dst = src mirrored in z. The best fit by any orthogonal matrix is the mirror
    diag(1, 1, −1) (det −1); the best rotation flips the axis of least spread instead,
    z, twice: the identity. Worked out from cov = diag(9, 4, −0.25): U = I, V = diag(1, 1,
    −1), det(V Uᵀ) = −1, so R = V diag(1, 1, −1) Uᵀ = I."""
    from semanticflow_core.losses.semantic import kabsch_by_label

    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    src = torch.from_numpy(corners * [3.0, 2.0, 0.5])  # a box: cov diag(9, 4, 0.25)
    dst = src * torch.tensor([1.0, 1.0, -1.0], dtype=src.dtype)
    for R, t in (kabsch(src, dst, torch.ones(1, 8, dtype=src.dtype)),
                 kabsch_by_label(src, dst, torch.ones(8, dtype=torch.long), 1)):  # fmt: skip
        assert torch.linalg.det(R[0]).item() == pytest.approx(1.0, abs=1e-9)
        torch.testing.assert_close(R[0], torch.eye(3, dtype=src.dtype), atol=1e-9, rtol=0)
        torch.testing.assert_close(t[0], torch.zeros(3, dtype=src.dtype), atol=1e-9, rtol=0)


def test_kabsch_fixes_reflections():
    rng = np.random.default_rng(2)
    flat = torch.from_numpy(np.c_[rng.normal(size=(50, 2)), np.zeros(50)].astype(np.float32))
    R_true = torch.from_numpy(rot_zyx(0.5, 0.2, 0.1).astype(np.float32))
    R, t = kabsch(flat, flat @ R_true.T, torch.ones(1, 50))
    assert torch.linalg.det(R[0]).item() == pytest.approx(1.0, abs=1e-4)
    assert torch.allclose(R[0], R_true, atol=1e-4)


def test_smc_neighbourhoods_by_hand():
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0]], np.float32)
    nb = smc_neighbourhoods(pts, k=1, radius=1.5, ball_k=2)
    assert nb.knn.tolist() == [[1], [0], [1]]
    # Within 1.5 m: 0 <-> 1 only; unused slots hold the point itself and are not real.
    assert nb.ball_ok.tolist() == [[True, False], [True, False], [False, False]]
    assert nb.ball.tolist() == [[1, 0], [0, 1], [2, 2]]
    # Fewer points than k: the missing neighbours are the point itself.
    two = smc_neighbourhoods(pts[:2], k=3, radius=1.5, ball_k=2)
    assert two.knn.tolist() == [[1, 0, 0], [0, 1, 1]]


def test_smc_by_hand_on_three_points():
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0]], np.float32)
    nb = smc_neighbourhoods(pts, k=1, radius=1.5, ball_k=2)
    probs = T([[0.9, 0.1], [0.5, 0.5], [0.1, 0.9]])
    logits = probs.log().requires_grad_(True)
    graph = smc_graph(nb, w_knn=1.0, w_ball=2.0)
    term = _check_reduction(smoothness_loss(logits, graph))
    d01 = 0.4**2 + 0.4**2  # ‖m0 − m1‖² = ‖m2 − m1‖² = 0.32
    want = [d01 + 2 * d01, d01 + 2 * d01, d01]  # point 2 has no ball neighbour
    assert term.per_point.tolist() == pytest.approx(want, rel=1e-5)
    assert term.value.item() == pytest.approx(sum(want) / 3, rel=1e-5)
    term.value.backward()
    assert (logits.grad.abs().sum(dim=1) > 0).all()
    # A constant mask is perfectly smooth.
    flat = smoothness_loss(torch.zeros(3, 2), graph)
    assert flat.value.item() == 0.0


def test_smc_neighbourhoods_match_brute_force():
    rng = np.random.default_rng(4)
    pts = rng.uniform(0, 6, (500, 3)).astype(np.float32)
    nb = smc_neighbourhoods(pts, k=6, radius=0.8, ball_k=10)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    np.fill_diagonal(d, np.inf)
    for i in range(0, 500, 37):
        order = np.argsort(d[i])
        assert set(nb.knn[i]) == set(order[:6])
        within = [j for j in order[:10] if d[i, j] <= 0.8]
        assert set(nb.ball[i][nb.ball_ok[i]]) == set(within)


def test_dom_by_hand_on_four_points():
    pc0 = T([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0], [10.0, 0, 0]])
    big = -1e9
    logits = T([[0.0, 0.0, big], [0.0, big, 0.0], [big, 0.0, 0.0], [0.0, big, 0.0]])
    logits.requires_grad_(True)
    fg = T([True, True, True, True])
    g = torch.Generator().manual_seed(0)
    # δ = 9.5: only the pair (0, 3) is farther apart. m0 = [½, ½, 0], m3 = [½, 0, ½].
    term = _check_reduction(dom_loss(pc0, logits, fg, delta_m=9.5, generator=g))
    assert term.value.item() == pytest.approx(0.5, abs=1e-6)
    assert term.counted.tolist() == [True, False, False, True]
    term.value.backward()
    assert (logits.grad[[0, 3]].abs().sum(dim=1) > 0).all()
    assert (logits.grad[[1, 2]] == 0).all()
    # δ = 8.5: pairs (0,3), (1,3) (cos 1) -> (0.5 + 1) / 2. Background points never count.
    two = dom_loss(pc0, logits.detach(), fg, delta_m=8.5, generator=g)
    assert two.value.item() == pytest.approx(0.75, abs=1e-6)
    not_fg = dom_loss(pc0, logits.detach(), T([True, True, True, False]), 9.5, generator=g)
    assert not_fg.value.item() == 1.0 and not not_fg.counted.any()  # L_min, no pair


def _grad_where(term_fn, *inputs):
    for x in inputs:
        x.grad = None
    term_fn().value.backward()
    return [
        torch.zeros(len(x), dtype=torch.bool) if x.grad is None else x.grad.abs().sum(dim=1) > 0
        for x in inputs
    ]


def test_each_term_alone_gives_gradient_where_it_should():
    """A term that lost its gradient (a detach, a constant) fails here by itself."""
    from semanticflow_core.losses import PRESETS, LossInputs, loss_terms

    rng = np.random.default_rng(5)
    n = 240
    pc0 = torch.from_numpy(rng.uniform(-6, 6, (n, 3)).astype(np.float32))
    dyn = torch.zeros(n, dtype=torch.bool)
    dyn[:60] = True
    cluster = torch.where(dyn, 1, 0)
    cluster[30:60] = 2
    pc1 = pc0.clone()
    pc1[:60] += T([0.8, 0.0, 0.0])
    x = LossInputs(pc0, pc1, torch.zeros_like(pc0), dyn, dyn, cluster)
    flow = (0.05 * torch.from_numpy(rng.normal(size=(n, 3)).astype(np.float32))).requires_grad_()
    logits = torch.zeros(n, 4)
    logits[:30, 1] = 3.0  # two predicted objects, the rest background
    logits[30:60, 2] = 3.0
    logits[:, 0] = torch.where(dyn, -3.0, 3.0)
    logits = (logits + torch.from_numpy(rng.normal(size=(n, 4)).astype(np.float32))).detach()
    logits.requires_grad_(True)
    g = torch.Generator().manual_seed(0)
    cfg = dataclasses.replace(PRESETS["full"], dom_delta_m=1.0, rigid_on_instances=True)
    # L_Rigid's masks: the foreground (sigmoid(m0) < 0.5) grouped as inference groups it.
    from semanticflow_core.grouping import group_instances

    fg = (torch.sigmoid(logits[:, 0]) < 0.5).numpy()
    inst = group_instances(pc0.numpy(), flow.detach().numpy(), fg, 2.0, 0.3, 3)
    assert 0 < (inst > 0).sum() < n
    expect = {  # term: (points whose flow gets a gradient, points whose logits do)
        "chamfer": ("all", None),
        "dynamic_chamfer": (dyn, None),
        "static": (~dyn, None),
        "cluster": (dyn, None),
        "bf": (None, "all"),
        "rigid": (torch.from_numpy(inst > 0), None),
        "smc": (None, "all"),
        "dom": (None, cluster > 0),
    }
    for name, (want_flow, want_logits) in expect.items():
        gf, gl = _grad_where(
            lambda name=name: loss_terms(x, flow, logits, cfg, g)[name], flow, logits
        )
        for got, want in ((gf, want_flow), (gl, want_logits)):
            if want is None:
                assert not got.any(), name
            elif isinstance(want, str):
                assert got.float().mean() > 0.9, name  # (a few chamfer pairs are truncated)
            else:
                assert got[want].float().mean() > 0.9 and not got[~want].any(), name


def test_presets_are_the_ablation_rows_and_the_total_sums_weighted_terms():
    from semanticflow_core.losses import PRESETS, LossInputs, loss_terms, total

    assert PRESETS["seflow"].active() == ("chamfer", "dynamic_chamfer", "static", "cluster")
    assert PRESETS["seflow+bf+rigid"].active()[-2:] == ("bf", "rigid")
    assert (
        PRESETS["full"].active()[-1] == "dom"
        and "dom" not in PRESETS["seflow+bf+rigid+smc"].active()
    )
    rng = np.random.default_rng(6)
    pc0 = torch.from_numpy(rng.uniform(-5, 5, (300, 3)).astype(np.float32))
    dyn = torch.from_numpy(rng.random(300) < 0.3)
    x = LossInputs(pc0, pc0 + 0.2, torch.zeros_like(pc0), dyn, dyn, torch.where(dyn, 1, 0))
    flow, logits = torch.zeros(300, 3), torch.zeros(300, 8)
    cfg = PRESETS["full"]
    terms = loss_terms(x, flow, logits, cfg, torch.Generator().manual_seed(0))
    assert set(terms) == set(cfg.active())
    want = sum(getattr(cfg, k) * t.value for k, t in terms.items())
    assert torch.allclose(total(terms, cfg), want)
    for t in terms.values():
        assert t.per_point.shape == (300,)


def test_balanced_cluster_loss_weighs_each_cluster_alike():
    """A one-point cluster 1 m off and a three-point cluster on target: per point the
    loss is 1/4, per cluster (cluster_balance) (1 + 0) / 2; the points without a target
    count in neither."""
    flow = torch.zeros(5, 3)
    target = torch.zeros(5, 3)
    target[0, 0] = 1.0
    has = torch.tensor([True, True, True, True, False])
    cluster = torch.tensor([7, 2, 2, 2, 0])
    assert float(cluster_flow_loss(flow, target, has).value) == pytest.approx(0.25)
    balanced = cluster_flow_loss(flow, target, has, cluster)
    assert float(balanced.value) == pytest.approx(0.5)
    assert balanced.per_point.tolist()[:4] == pytest.approx([2.0, 0.0, 0.0, 0.0])


def test_cluster_loss_point_weights_by_hand():
    """Points 0-1 off by 0.2 m at weight 4, points 2-3 off by 1.0 m at weight 1, point 4
    without a target: (4·0.2·2 + 1.0·2) / 4 unbalanced; balanced over clusters 3 and 4,
    (0.8 + 1.0) / 2."""
    target = torch.zeros(5, 3)
    target[0:2, 1] = 0.2
    target[2:4, 1] = 1.0
    target[4, 1] = 9.0
    has = torch.tensor([True] * 4 + [False])
    cluster = torch.tensor([3, 3, 4, 4, 4])
    w = torch.tensor([4.0, 4.0, 1.0, 1.0, 1.0])
    flow = torch.zeros(5, 3)
    assert float(cluster_flow_loss(flow, target, has, None, w).value) == pytest.approx(0.9)
    balanced = cluster_flow_loss(flow, target, has, cluster, w)
    assert float(balanced.value) == pytest.approx(0.9, rel=1e-5)
    assert balanced.per_point.tolist()[:4] == pytest.approx([0.8, 0.8, 1.0, 1.0])


def test_slow_cluster_weight_weighs_the_walkers_alone():
    """A 20-point cluster off by 0.2 m everywhere, its first 10 points walkers: 0.2 at
    weight 1 or without a walker mask, (10·5·0.2 + 10·0.2) / 20 = 0.6 at weight 5."""
    from semanticflow_core.losses import LossConfig, LossInputs, loss_terms

    pc0 = torch.rand(20, 3)
    ego = torch.zeros(20, 3)
    target = torch.zeros(20, 3)
    target[:, 1] = 0.2
    has = torch.ones(20, dtype=torch.bool)
    cluster = torch.ones(20, dtype=torch.long)
    walker = torch.arange(20) < 10
    only = LossConfig(chamfer=0, dynamic_chamfer=0, static=0, bf=0, rigid=0, smc=0, dom=0)
    five = LossConfig(**{**only.to_dict(), "slow_cluster_weight": 5.0})
    flow, logits = torch.zeros(20, 3), torch.zeros(20, 4)

    def cost(cfg, mask):
        x = LossInputs(pc0, pc0.clone(), ego, has, has, cluster, None, target, has, mask)
        return float(loss_terms(x, flow, logits, cfg)["cluster"].value)

    assert cost(only, walker) == pytest.approx(0.2, rel=1e-5)
    assert cost(five, None) == pytest.approx(0.2, rel=1e-5)
    assert cost(five, walker) == pytest.approx(0.6, rel=1e-5)
