"""Can the network learn at all? Driven on one simulated pair, the supervised loss brings
its EPE to 3 cm, and the self-supervised losses bring its error on moving points below
half of ego motion's, within a fixed number of steps."""

import dataclasses
import warnings

import numpy as np
import pytest

from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.model.infer import predict_pair
from semanticflow_core.train.checkpoint import load_model
from semanticflow_core.train.config import PRESETS
from semanticflow_core.train.loop import train


@pytest.fixture(scope="module")
def one_pair(sim_scene, tmp_path_factory):
    """Frames 1 and 2 of the simulated test scene, as a scene of one pair."""
    d = tmp_path_factory.mktemp("one_pair")
    with open_scene(sim_scene) as s, SceneWriter(d / "pair.h5") as w:
        w.add(s.frame(1), s.ego_motion(1))
        w.add(s.frame(2))
    return d


def _train_and_score(cfg, data, out):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        train(cfg, data, out)
    model, tcfg, _ = load_model(out / "last.pt")
    with open_scene(data / "pair.h5") as s:
        pair = s.pair(0)
    pred = predict_pair(model, pair, tcfg.data.range_m, tcfg.data.remove_ground)
    f = pair.frame0
    seen = pred.seen & f.valid_flow_mask()
    dyn = pair.dynamic_mask()
    epe = np.linalg.norm(pred.flow - f.flow, axis=1)
    ego = np.linalg.norm(pair.ego_flow() - f.flow, axis=1)
    assert (seen & dyn).sum() > 500  # the pair has moving objects to learn
    return epe[seen].mean(), epe[seen & dyn].mean(), ego[seen & dyn].mean()


def test_supervised_loss_fits_one_pair(one_pair, tmp_path):
    cfg = dataclasses.replace(
        PRESETS["tiny_sup"], steps=300, batch_size=1, workers=0, checkpoint_every=10**6
    )
    epe, fd, ego_fd = _train_and_score(cfg, one_pair, tmp_path / "sup")
    assert epe <= 0.03, f"mean EPE {epe:.4f} m after 300 supervised steps"
    assert fd <= 0.15 * ego_fd, f"moving points: {fd:.3f} m against ego motion's {ego_fd:.3f}"


def test_self_supervised_losses_halve_the_error_on_moving_points(one_pair, tmp_path):
    cfg = dataclasses.replace(
        PRESETS["tiny"], steps=300, batch_size=1, workers=0, checkpoint_every=10**6
    )
    _, fd, ego_fd = _train_and_score(cfg, one_pair, tmp_path / "self")
    assert fd < 0.5 * ego_fd, f"moving points: {fd:.3f} m against ego motion's {ego_fd:.3f}"
