"""``semanticflow train --rerun``: loss curves and a validation frame's predictions on the
``step`` timeline, without changing what is trained."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from semanticflow_core.coarse.window import label_frames
from semanticflow_core.data import open_scene
from semanticflow_core.inspect import ModelSetup, frame_state
from semanticflow_core.model.infer import predict_pair
from semanticflow_core.train.checkpoint import load_model
from tests.workbench.test_cli import _one_line_error, run
from workbench.cli import main
from workbench.rerun_log import entities as E
from workbench.rerun_log.config import LogConfig
from workbench.rerun_log.layers import arrow_selection, arrow_vectors
from workbench.rerun_log.readback import read_recording

CONFIG = {"steps": 2, "batch_size": 1, "loss": {"dom_points": 256}}


@pytest.fixture(scope="module")
def runs(sim_scene, tmp_path_factory):
    d = tmp_path_factory.mktemp("live")
    shutil.copy(sim_scene, d / "scene.h5")
    (d / "cfg.json").write_text(json.dumps(CONFIG))
    base = ["train", "--data", str(d / "scene.h5"), "--config", str(d / "cfg.json")]
    assert main([*base, "--out", str(d / "plain")]) == 0
    live = [*base, "--out", str(d / "live"), "--rerun", str(d / "live.rrd"), "--rerun-every", "1"]
    assert main(live) == 0
    return d


def test_loss_curves_are_the_training_losses(runs):
    rec = read_recording(runs / "live.rrd")
    logged = [json.loads(x) for x in (runs / "live" / "metrics.jsonl").read_text().splitlines()]
    for entry in logged:
        for term in ("total", "chamfer", "bf"):
            row = rec.one(f"{E.TRAIN}/loss/{term}", step=entry["step"])
            assert row.array("Scalars:scalars")[0] == pytest.approx(entry[term], rel=1e-9)


def test_validation_frame_shows_the_model_of_that_step(runs):
    rec = read_recording(runs / "live.rrd")
    model, cfg, _ = load_model(runs / "live" / "last.pt")
    with open_scene(runs / "scene.h5") as scene:
        frame = scene.num_pairs // 2
        pair = scene.pair(frame)
    # the scene has poses: the model gets their ego motion, on every route
    pred = predict_pair(
        model, pair, cfg.data.range_m, cfg.data.remove_ground, ego_motion=pair.ego_motion
    )
    v = arrow_vectors(pair.frame0.points, pred.flow, pair.ego_motion, LogConfig())
    sel = arrow_selection(v, LogConfig())
    rows = rec.at(E.FLOW_PRED, step=2)
    assert len(rows) == 1 and rows[0].times["frame"] == frame
    torch.testing.assert_close(
        torch.as_tensor(rows[0].array("Arrows3D:vectors")).reshape(-1, 3),
        torch.as_tensor(v[sel]), atol=1e-5, rtol=0,
    )  # fmt: skip
    # After 2 steps the flow barely leaves F_ego, so few arrows pass the 5 cm cut; the
    # mask slots and the validation loss pin the logged model to step 2's weights.
    slots = rec.one(E.INSTANCES_SLOTS, step=2).array("Points3D:class_ids")
    np.testing.assert_array_equal(slots, pred.label[pred.label > 0])
    assert len(slots) > 0
    with open_scene(runs / "scene.h5") as scene:
        labs = [x for _, x in label_frames(scene, frame, frame + 2, cfg.coarse, context=2)]
    setup = ModelSetup(model, cfg.data.range_m, cfg.data.remove_ground, cfg.loss, "cpu", cfg.seed)
    want = frame_state(frame, pair, labs[0], labs[1], setup).losses["chamfer"].value
    got = rec.one("metrics/loss/chamfer", step=2).array("Scalars:scalars")[0]
    assert got == pytest.approx(want, rel=1e-6)
    first = rec.one("metrics/loss/chamfer", step=1).array("Scalars:scalars")[0]
    assert first != pytest.approx(want, rel=1e-6)  # a different model at step 1


def test_the_live_view_does_not_change_training(runs):
    a = torch.load(runs / "plain" / "last.pt", weights_only=False)["model"]
    b = torch.load(runs / "live" / "last.pt", weights_only=False)["model"]
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_bad_sink_is_one_line(runs, tmp_path):
    res = run(
        "train", "--data", runs / "scene.h5", "--config", runs / "cfg.json",
        "--out", tmp_path / "r", "--rerun", "nowhere.txt",
    )  # fmt: skip
    _one_line_error(res, "nowhere.txt")
    assert not (tmp_path / "r").exists()
