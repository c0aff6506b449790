"""Can the network learn at all? Driven on one simulated pair for 40 steps, the
supervised flow loss brings its error on moving points to 0.28 of ego motion's, and the
self-supervised losses to 0.25 (measured here; the thresholds sit a little above).
Longer runs are the benchmarks' job (``make bench-learning``): CI trains a few steps."""

import dataclasses
import warnings

import numpy as np
import pytest

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.labels_file import default_labels_path, write_labels
from semanticflow_core.coarse.pipeline import label_scene
from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.model.infer import predict_pair
from semanticflow_core.train.checkpoint import load_model
from semanticflow_core.train.config import PRESETS
from semanticflow_core.train.loop import train


@pytest.fixture(scope="module")
def one_pair(sim_scene, tmp_path_factory):
    """Frames 1 and 2 of the simulated test scene as a scene of one pair, with the
    pseudo-labels the coarse stage gives them in the whole scene (DUFOMap and the
    temporal consensus need more than two frames)."""
    d = tmp_path_factory.mktemp("one_pair")
    cfg = CoarseConfig()
    with open_scene(sim_scene) as s:
        labels = list(label_scene(s, cfg))
        with SceneWriter(d / "pair.h5") as w:
            w.add(s.frame(1), s.ego_motion(1))
            w.add(s.frame(2))
    last = dataclasses.replace(labels[2], ego_motion=None)  # frame 2 ends the pair scene
    with open_scene(d / "pair.h5") as pair:
        write_labels(default_labels_path(d / "pair.h5"), pair, [labels[1], last], cfg)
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


STEPS = 40


def test_supervised_loss_fits_one_pair(one_pair, tmp_path):
    # The flow loss alone: the mask term's matched targets move with the prediction and
    # slow a one-pair fit down. Measured at 40 steps: mean EPE 0.077 m, moving points
    # 0.143 m against ego motion's 0.508 m (0.040 m and 0.074 m at 80 steps).
    cfg = dataclasses.replace(
        PRESETS["tiny_sup"],
        steps=STEPS,
        batch_size=1,
        workers=0,
        checkpoint_every=10**6,
        supervised_mask_weight=0.0,
    )
    epe, fd, ego_fd = _train_and_score(cfg, one_pair, tmp_path / "sup")
    assert epe <= 0.095, f"mean EPE {epe:.4f} m after {STEPS} supervised steps"
    assert fd <= 0.35 * ego_fd, f"moving points: {fd:.3f} m against ego motion's {ego_fd:.3f}"


def test_self_supervised_losses_cut_the_error_on_moving_points(one_pair, tmp_path):
    # Measured at 40 steps: 0.129 m on moving points against ego motion's 0.508 m.
    cfg = dataclasses.replace(
        PRESETS["tiny"], steps=STEPS, batch_size=1, workers=0, checkpoint_every=10**6
    )
    _, fd, ego_fd = _train_and_score(cfg, one_pair, tmp_path / "self")
    assert fd < 0.32 * ego_fd, f"moving points: {fd:.3f} m against ego motion's {ego_fd:.3f}"
