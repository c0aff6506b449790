import dataclasses

import numpy as np
import pytest
import torch

from semanticflow_core.errors import InputError
from semanticflow_core.model import MODEL_PRESETS, ModelBatch, ModelConfig, SemanticFlowNet

CFG = MODEL_PRESETS["tiny"]  # with the local cost volume (model/correlation.py)
# the paper's network: the two pillar maps stacked, no cost volume
CFG_STACKED = dataclasses.replace(CFG, correlation_radius=0)
BOTH = pytest.mark.parametrize("cfg", [CFG_STACKED, CFG], ids=["stacked", "correlation"])


def _batch(sizes, seed=0, shift=(0.0, 0.0, 0.0)):
    rng = np.random.default_rng(seed)
    pcs0 = [torch.from_numpy(rng.uniform(-20, 20, (n, 3)).astype(np.float32)) for n in sizes]
    pcs1 = [p + torch.tensor([0.5, 0.0, 0.0]) for p in pcs0]
    ego = torch.eye(4).repeat(len(sizes), 1, 1)
    ego[:, :3, 3] = torch.tensor(shift)
    idx = lambda ps: torch.cat([torch.full((len(p),), i) for i, p in enumerate(ps)])  # noqa: E731
    return ModelBatch(torch.cat(pcs0), idx(pcs0), torch.cat(pcs1), idx(pcs1), ego)


@BOTH
def test_full_resolution_and_starting_at_ego_motion(cfg):
    torch.manual_seed(0)
    net = SemanticFlowNet(cfg)
    x = _batch([700, 300], shift=(1.0, -0.5, 0.0))
    out = net(x, keep_iterations=True)
    assert out.flow.shape == (1000, 3) and out.logits.shape == (1000, cfg.num_classes)
    # The flow head starts at zero, so an untrained net predicts F = F_ego exactly.
    assert torch.allclose(out.flow, x.ego_flow(), atol=1e-6)
    assert torch.allclose(x.ego_flow(), torch.tensor([1.0, -0.5, 0.0]).expand(1000, 3))
    assert len(out.iterations) == cfg.iterations


@BOTH
def test_pairs_in_a_batch_do_not_see_each_other(cfg):
    torch.manual_seed(1)
    net = SemanticFlowNet(cfg).eval()
    for p in net.flow_head.parameters():
        torch.nn.init.normal_(p, std=0.1)
    both = _batch([500, 400], seed=3)
    alone = ModelBatch(
        both.pc0[:500], both.batch0[:500], both.pc1[:500], both.batch1[:500], both.ego_motion[:1]
    )
    with torch.no_grad():
        a, b = net(alone), net(both)
    # float rounding differs with the batch's layout (~1e-5); cross-talk would be ~1e-1
    assert torch.allclose(a.flow, b.flow[:500], atol=5e-5)
    assert torch.allclose(a.logits, b.logits[:500], atol=5e-5)


@BOTH
def test_point_order_does_not_matter(cfg):
    torch.manual_seed(2)
    net = SemanticFlowNet(cfg).eval()
    for p in net.flow_head.parameters():
        torch.nn.init.normal_(p, std=0.1)
    x = _batch([600], seed=4)
    perm = torch.randperm(600)
    y = ModelBatch(x.pc0[perm], x.batch0, x.pc1, x.batch1, x.ego_motion)
    with torch.no_grad():
        a, b = net(x), net(y)
    assert torch.allclose(a.flow[perm], b.flow, atol=1e-5)


@BOTH
def test_every_parameter_gets_a_gradient(cfg):
    net = SemanticFlowNet(cfg)
    out = net(_batch([400]))
    ((out.flow - 1.0).square().sum() + out.logits.square().sum()).backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum()]
    assert missing == []


def test_grid_and_receptive_field():
    assert CFG.grid_size % 4 == 0 and CFG.grid_size * CFG.voxel_m >= 2 * CFG.range_m
    assert CFG.receptive_field_m() == pytest.approx(41 * 0.3)
    with pytest.raises(InputError, match="voxel_m"):
        ModelConfig(voxel_m=0.0)


def test_trace_of_inference_holds_every_iteration(sim_scene):
    from semanticflow_core.data import open_scene
    from semanticflow_core.model.infer import predict_pair
    from semanticflow_core.trace import Trace

    torch.manual_seed(3)
    net = SemanticFlowNet(CFG).eval()
    for p in net.flow_head.parameters():
        torch.nn.init.normal_(p, std=0.1)
    pair = open_scene(sim_scene).pair(0)
    trace = Trace()
    pred = predict_pair(net, pair, 32.0, True, trace=trace)
    gru = trace.stage("model/gru", pair.frame0.timestamp_ns)
    assert sorted(gru) == sorted(
        [f"flow_{k}" for k in range(1, 5)] + [f"label_{k}" for k in range(1, 5)]
    )
    # The last iteration is the output; earlier ones differ (the GRUs refine).
    np.testing.assert_allclose(gru["flow_4"], pred.flow, atol=1e-6)
    assert not np.allclose(gru["flow_1"], pred.flow)
    assert gru["flow_1"].shape == (pair.frame0.num_points, 3)


def test_trace_of_losses():
    from semanticflow_core.losses import PRESETS, LossInputs, loss_terms
    from semanticflow_core.losses.terms import trace_terms
    from semanticflow_core.trace import Trace

    pc0 = torch.rand(200, 3) * 10
    dyn = torch.rand(200) < 0.3
    x = LossInputs(pc0, pc0 + 0.1, torch.zeros_like(pc0), dyn, dyn, dyn.long())
    terms = loss_terms(
        x,
        torch.zeros(200, 3),
        torch.zeros(200, 16),
        PRESETS["full"],
        torch.Generator().manual_seed(0),
    )
    trace = Trace()
    trace_terms(trace, terms, frame=7)
    stage = trace.stage("loss", 7)
    for name, t in terms.items():
        assert stage[name].shape == (200,) and float(stage[f"{name}_value"]) == float(t.value)


def test_a_wider_grid_at_inference_keeps_the_pillars_and_sees_to_35_m():
    """Issue 36, item 3: ``infer_range_m`` widens the grid in eval mode only, by whole
    coarsest cells (35 m -> 35.6 m), so every pillar keeps its boundaries and the same
    weights give nearly the same flow away from the old border (GroupNorm's statistics
    are over the whole grid, so the empty ring moves them a little); a point at 34 m gets
    its own."""
    wide_cfg = dataclasses.replace(CFG, infer_range_m=35.0)
    assert wide_cfg.eval_range_m() == pytest.approx(35.6) and CFG.eval_range_m() == 32.0
    assert dataclasses.replace(CFG, infer_range_m=33.2).eval_range_m() == pytest.approx(33.2)
    torch.manual_seed(0)
    net = SemanticFlowNet(CFG)
    torch.nn.init.normal_(net.flow_head.weight, std=0.5)  # a flow that depends on the input
    wide = SemanticFlowNet(wide_cfg)
    wide.load_state_dict(net.state_dict())
    rng = np.random.default_rng(3)
    pts = rng.uniform(-34, 34, (4000, 3)).astype(np.float32)
    pts[:, 2] = rng.uniform(0, 2, 4000)
    p0 = torch.from_numpy(pts)
    x = ModelBatch(p0, torch.zeros(4000, dtype=torch.long), p0 + 0.3,
                   torch.zeros(4000, dtype=torch.long), torch.eye(4)[None])  # fmt: skip
    with torch.no_grad():
        net.eval(), wide.eval()
        a, b = net(x).flow, wide(x).flow
        wide.train()
        assert wide.grid() == (32.0, CFG.grid_size)  # training keeps its grid and its speed
    inner = torch.from_numpy((np.abs(pts[:, :2]) < 32 - CFG.receptive_field_m()).all(1))
    assert inner.sum() > 500
    assert (a[inner] - b[inner]).abs().max() < 0.02 < (a - x.ego_flow()).abs().max()
    with pytest.raises(InputError, match="absolute_xy"):
        dataclasses.replace(CFG, infer_range_m=35.0, absolute_xy=True)
