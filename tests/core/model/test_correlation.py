import dataclasses

import pytest
import torch
from torch import nn

from semanticflow_core.errors import InputError
from semanticflow_core.model import ModelConfig
from semanticflow_core.model.correlation import LocalCorrelation


def _identity_correlation(channels: int, radius: int) -> LocalCorrelation:
    corr = LocalCorrelation(channels, channels, radius, stride=2)
    corr.phi = nn.Identity()  # the learned features out of the way: correlate the maps
    return corr


def test_cost_volume_peaks_at_the_true_displacement():
    # One 2×2 blob of value 10 in channel 0 at t, the same blob 4 cells along the last
    # axis and 2 along the second-last at t+1: after 2× pooling, 2 and 1 pooled cells.
    b0, b1 = torch.zeros(1, 4, 32, 32), torch.zeros(1, 4, 32, 32)
    b0[0, 0, 10:12, 10:12] = 10.0
    b1[0, 0, 12:14, 14:16] = 10.0
    r = 3
    out = _identity_correlation(4, r)(b0, b1)
    assert out.shape == (1, (2 * r + 1) ** 2 + 2, 16, 16)
    costs = out[0, :-2, 5, 5]  # the blob's pooled cell at t
    dy, dx = divmod(int(costs.argmax()), 2 * r + 1)
    assert (dy - r, dx - r) == (1, 2)
    # the only non-zero cost: <10, 10> / sqrt(4 channels) = 50
    assert costs.max().item() == pytest.approx(50.0)
    assert int((costs != 0).sum()) == 1
    # soft-argmax in window units: (dx, dy) = (2/3, 1/3), the peak dominates the softmax
    assert out[0, -2:, 5, 5].tolist() == pytest.approx([2 / 3, 1 / 3], abs=1e-6)
    # an empty cell has no preference: every cost 0, soft-argmax at the window's centre
    assert out[0, :, 0, 0].abs().max().item() == pytest.approx(0.0, abs=1e-7)


def test_displacement_beyond_the_window_is_not_seen():
    b0, b1 = torch.zeros(1, 2, 32, 32), torch.zeros(1, 2, 32, 32)
    b0[0, 0, 10:12, 10:12] = 1.0
    b1[0, 0, 10:12, 20:22] = 1.0  # 5 pooled cells away, radius 3
    out = _identity_correlation(2, 3)(b0, b1)
    assert out[0, :-2, 5, 5].abs().max().item() == 0.0


def test_correlation_needs_a_stride_two_level():
    with pytest.raises(InputError, match="correlation_radius"):
        ModelConfig(encoder_channels=(16,), correlation_radius=2)


def test_checkpoints_from_before_these_options_load_as_the_stacked_network(tmp_path):
    # A config written before correlation_radius existed (checkpoints
    # shipped until then) must build the same network it was trained as.
    from semanticflow_core.model import MODEL_PRESETS, SemanticFlowNet
    from semanticflow_core.train.checkpoint import load_model, save_checkpoint
    from semanticflow_core.train.config import TrainConfig

    stacked = dataclasses.replace(MODEL_PRESETS["tiny"], correlation_radius=0)
    cfg = TrainConfig(model=stacked)
    net = SemanticFlowNet(cfg.model)
    path = tmp_path / "old.pt"
    save_checkpoint(path, cfg, 0, net, None)
    state = torch.load(path, weights_only=False)
    for key in ("correlation_radius", "correlation_dim"):
        del state["config"]["model"][key]
    torch.save(state, path)
    model, loaded, _ = load_model(path)
    assert loaded.model.correlation_radius == 0 and model.correlation is None
    old, new = net.state_dict(), model.state_dict()
    assert old.keys() == new.keys() and all(torch.equal(old[k], new[k]) for k in old)
