"""The training-speed rewrites compute the network's function as before (issue 29).

Each optimised piece is held to the plain implementation it replaced, on random input,
values and gradients: the cost volume's hand-written backward (model/correlation.py),
the GRU cells' fused gates with GRU_p's input projection on the voxels (model/gru.py),
the voxel means with counts given, and the whole network against the forward it had
before (written out below from the same modules, so the same weights)."""

import dataclasses

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from semanticflow_core.model import MODEL_PRESETS, ModelBatch, SemanticFlowNet
from semanticflow_core.model.correlation import local_costs
from semanticflow_core.model.gru import gru_cell, input_gates
from semanticflow_core.model.voxel import pillar_index, scatter_mean, voxel_ids

CFG = MODEL_PRESETS["tiny"]
# the tiny network on a 19.2 m grid (64² cells), so the float64 comparison runs in seconds
SMALL = dataclasses.replace(CFG, range_m=9.6)


def _costs_reference(a, b, r):
    h, w = a.shape[-2:]
    bp = F.pad(b, (r, r, r, r))
    win = range(2 * r + 1)
    return torch.stack(
        [(a * bp[:, :, dy : dy + h, dx : dx + w]).sum(1) for dy in win for dx in win], dim=1
    )


def _grads(y, inputs, seed=0):
    g = torch.randn(y.shape, generator=torch.Generator().manual_seed(seed))
    return torch.autograd.grad(y, inputs, g)


@pytest.mark.parametrize("r", [0, 1, 4])
def test_local_costs_equal_the_window_of_slices(r):
    gen = torch.Generator().manual_seed(r)
    a = torch.randn(2, 5, 11, 9, generator=gen, requires_grad=True)
    b = torch.randn(2, 5, 11, 9, generator=gen, requires_grad=True)
    ref, new = _costs_reference(a, b, r), local_costs(a, b, r)
    assert new.shape == (2, (2 * r + 1) ** 2, 11, 9)
    torch.testing.assert_close(new, ref, rtol=1e-5, atol=1e-5)
    for g_new, g_ref in zip(_grads(new, (a, b)), _grads(ref, (a, b)), strict=True):
        torch.testing.assert_close(g_new, g_ref, rtol=1e-5, atol=1e-5)


def test_local_costs_gradient_to_one_input_only():
    a = torch.randn(1, 3, 6, 6, requires_grad=True)
    b = torch.randn(1, 3, 6, 6)
    (ga,) = _grads(local_costs(a, b, 2), (a,))
    (ref,) = _grads(_costs_reference(a, b, 2), (a,))
    torch.testing.assert_close(ga, ref, rtol=1e-5, atol=1e-5)


def test_gru_cell_equals_nn_grucell_with_the_input_projection_gathered():
    torch.manual_seed(0)
    cell = torch.nn.GRUCell(8, 8)
    for p in cell.parameters():  # away from the init's small values: saturate some gates
        torch.nn.init.normal_(p, std=0.8)
    h_v = torch.randn(7, 8, requires_grad=True)
    f_p = torch.randn(40, 8, requires_grad=True)
    vox = torch.randint(0, 7, (40,))
    ref = cell(h_v[vox], f_p)
    new = gru_cell(cell, input_gates(cell, h_v).index_select(0, vox), f_p)
    torch.testing.assert_close(new, ref, rtol=1e-5, atol=1e-6)
    inputs = (h_v, f_p, *cell.parameters())
    for g_new, g_ref in zip(_grads(new, inputs), _grads(ref, inputs), strict=True):
        torch.testing.assert_close(g_new, g_ref, rtol=1e-5, atol=1e-5)


def test_scatter_mean_with_counts_given_is_the_same_mean():
    values = torch.randn(50, 4)
    index = torch.randint(0, 12, (50,))
    count = torch.bincount(index, minlength=15).float()
    torch.testing.assert_close(
        scatter_mean(values, index, 15, count), scatter_mean(values, index, 15)
    )


def reference_forward(net: SemanticFlowNet, x: ModelBatch):
    """The network's forward as it was before issue 29's rewrites (commit e3ad5a7), on the
    same modules: ``nn.GRUCell`` calls, the cost volume by autograd over slices, the
    encoder fed the channels-last view. Returns (flow, logits)."""
    cfg, g, b = net.cfg, net.grid()[1], x.size  # the grid of the net's mode (infer_range_m)
    ego_flow = x.ego_flow()
    pc0 = x.pc0 + ego_flow
    f0, cell0 = net._embed(pc0, x.batch0, x.ground_z)
    f1, cell1 = net._embed(x.pc1, x.batch1, x.ground_z)
    d = f0.shape[1]
    bev = torch.cat([scatter_mean(f0, cell0, b * g * g), scatter_mean(f1, cell1, b * g * g)], dim=1)
    bev = bev.view(b, g, g, 2 * d).permute(0, 3, 1, 2)
    extra = None
    if net.correlation is not None:
        c = net.correlation
        a = F.avg_pool2d(c.phi(bev[:, :d]), c.stride)
        bb = F.avg_pool2d(c.phi(bev[:, d:]), c.stride)
        corr = _costs_reference(a, bb, c.radius) * c.channels**-0.5
        weights = corr.softmax(dim=1)
        disp = torch.stack([(weights * o).sum(1) for o in c.offsets], dim=1)
        extra = net.correlation_in(torch.cat([corr, disp], dim=1))
    ctx = net.encoder(bev, extra).permute(0, 2, 3, 1).reshape(b * g * g, -1)
    grid_pts = pc0
    if cfg.height_ref == "ground" and x.ground_z is not None:
        grid_pts = pc0 - F.pad(x.ground_z[x.batch0, None], (2, 0))
    vox, n_vox = voxel_ids(grid_pts, x.batch0, cfg.voxel_m)
    first = torch.full((n_vox,), len(pc0), dtype=torch.long)
    first = first.scatter_reduce(0, vox, torch.arange(len(pc0)), "amin")
    h_v = net.to_voxel_state(ctx[cell0[first]])
    f_p = net.to_point_state(f0)
    for _ in range(cfg.iterations):
        h_v = net.gru_v(scatter_mean(f_p, vox, n_vox), h_v)
        f_p = net.gru_p(h_v[vox], f_p)
    residual, logits = net._heads(f0, f_p)
    return ego_flow + residual, logits


def _scene_batch(sizes, seed=0):
    """Pairs of clustered points (several per voxel, as in a sweep) inside the grid."""
    rng = np.random.default_rng(seed)
    pcs0, pcs1 = [], []
    for n in sizes:
        centres = rng.uniform(-9, 9, (n // 20, 3)) * [1, 1, 0.05]
        p = centres[rng.integers(0, len(centres), n)] + rng.normal(0, 0.4, (n, 3))
        pcs0.append(torch.tensor(p, dtype=torch.float32))
        pcs1.append(torch.tensor(p + [0.6, -0.3, 0.0], dtype=torch.float32))
    ego = torch.eye(4).repeat(len(sizes), 1, 1)
    ego[:, :3, 3] = torch.tensor([0.4, 0.1, 0.0])
    idx = lambda ps: torch.cat([torch.full((len(q),), i) for i, q in enumerate(ps)])  # noqa: E731
    return ModelBatch(
        torch.cat(pcs0), idx(pcs0), torch.cat(pcs1), idx(pcs1), ego, torch.tensor([0.1, -0.2])
    )


@pytest.mark.parametrize(
    "cfg", [SMALL, dataclasses.replace(SMALL, correlation_radius=0)], ids=["correlation", "stacked"]
)
def test_network_equals_its_reference_forward_values_and_gradients(cfg):
    # In float64: in float32 the ~1e-5 rounding differences flip a few ReLUs near zero,
    # which moves a parameter's gradient (a sum of cancelling terms) by ~1 %.
    torch.manual_seed(3)
    net = SemanticFlowNet(cfg).double()
    for p in (*net.flow_head.parameters(), *net.mask_head.parameters()):
        torch.nn.init.normal_(p, std=0.3)  # the zero-initialised flow head would hide ΔF
    x = _scene_batch([3000, 2000])
    x = ModelBatch(*(t.double() if t.is_floating_point() else t for t in dataclasses.astuple(x)))
    cells = pillar_index(x.pc0, x.batch0, 0.3, cfg.range_m, cfg.grid_size)[0]
    assert len(torch.unique(cells)) < 3500  # several points a pillar, as in a sweep
    out = net(x)
    flow, logits = reference_forward(net, x)
    torch.testing.assert_close(out.flow, flow, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(out.logits, logits, rtol=1e-9, atol=1e-9)
    params = [p for _, p in net.named_parameters()]
    gen = torch.Generator().manual_seed(1)
    wf = torch.randn(flow.shape, generator=gen, dtype=torch.float64)
    wl = torch.randn(logits.shape, generator=gen, dtype=torch.float64)
    new = torch.autograd.grad((out.flow * wf).sum() + (out.logits * wl).sum(), params)
    ref = torch.autograd.grad((flow * wf).sum() + (logits * wl).sum(), params)
    for (name, _), g_new, g_ref in zip(net.named_parameters(), new, ref, strict=True):
        torch.testing.assert_close(g_new, g_ref, rtol=1e-7, atol=1e-9, msg=name)


def test_the_shipped_checkpoint_predicts_as_with_the_reference_forward():
    # The same function: equal to 1e-9 in float64. In float32 the encoder's input layout
    # (default instead of channels-last strides) has oneDNN sum the convolutions in
    # another order, and the trained network carries that rounding (~1e-6) up to ~3 mm of
    # flow on a few points with the weights of 2026-12-21 (the experiment record), and
    # up to 1.8 cm on one of 7,000 points with those of 2026-12-24 (50 points above 3 mm;
    # the mean stays 3e-5 m): how much a network amplifies rounding depends on its
    # weights. The float64 check below is the one that says the function is the same.
    from pathlib import Path

    from semanticflow_core.train.checkpoint import load_model

    ckpt = Path(__file__).resolve().parents[3] / "checkpoints" / "tiny.pt"
    model, cfg, _ = load_model(ckpt)
    x = _scene_batch([4000, 3000], seed=5)
    with torch.no_grad():
        out = model(x)
        flow, _ = reference_forward(model, x)
        assert float((out.flow - flow).abs().max()) < 5e-2
        assert float((out.flow - flow).abs().mean()) < 1e-4
        # the trained weights on the 64² grid of SMALL (no weight depends on the grid), so
        # float64's slow convolutions take a second
        small = SemanticFlowNet(dataclasses.replace(cfg.model, range_m=SMALL.range_m))
        small.load_state_dict(model.state_dict())
        model = small.double()
        x = ModelBatch(
            *(t.double() if t.is_floating_point() else t for t in dataclasses.astuple(x))
        )
        out = model(x)
        flow, logits = reference_forward(model, x)
    torch.testing.assert_close(out.flow, flow, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(out.logits, logits, rtol=1e-9, atol=1e-9)


def test_the_faster_networks_are_settings_off_by_default(tmp_path):
    # correlation_pool_first changes the network: off in every preset, and a checkpoint
    # whose config predates it loads with it off
    from semanticflow_core.train.checkpoint import load_model, save_checkpoint
    from semanticflow_core.train.config import PRESETS, TrainConfig

    assert not any(p.model.correlation_pool_first for p in PRESETS.values())
    cfg = TrainConfig(model=SMALL)
    net = SemanticFlowNet(cfg.model)
    path = tmp_path / "old.pt"
    save_checkpoint(path, cfg, 0, net, None)
    state = torch.load(path, weights_only=False)
    del state["config"]["model"]["correlation_pool_first"]
    torch.save(state, path)
    model, loaded, _ = load_model(path)
    assert loaded.model == SMALL and not model.correlation.pool_first
    # the setting keeps every weight's shape: the same checkpoint builds either network
    fast = SemanticFlowNet(dataclasses.replace(SMALL, correlation_pool_first=True))
    fast.load_state_dict(net.state_dict())
    x = _scene_batch([800, 700])
    with torch.no_grad():
        assert not torch.allclose(fast(x).logits, net(x).logits)
