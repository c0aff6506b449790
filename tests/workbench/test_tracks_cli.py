"""Tracks through the workbench: ``infer`` writes a per-point ``track`` and the tracks'
summaries, ``eval`` scores them, and ``log`` colours the instances by track, each
labelled with its id, speed and heading."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from semanticflow_core.data import open_scene
from semanticflow_core.eval.objects import dynamic_objects
from semanticflow_core.geometry import transform_points
from tests.workbench.test_cli import run
from workbench.rerun_log import entities as E
from workbench.rerun_log.readback import read_recording

CKPT = Path(__file__).resolve().parents[2] / "checkpoints" / "tiny.pt"
pytestmark = pytest.mark.skipif(not CKPT.exists(), reason="no shipped checkpoints/tiny.pt")


@pytest.fixture(scope="module")
def inferred(sim_scene, tmp_path_factory):
    pred = tmp_path_factory.mktemp("tracks") / "p.h5"
    res = run("infer", sim_scene, "--checkpoint", CKPT, "--out", pred)
    assert res.returncode == 0, res.stderr
    return sim_scene, pred


def test_infer_writes_tracks_that_follow_the_moving_objects(inferred):
    scene_path, pred = inferred
    with open_scene(scene_path) as scene, h5py.File(pred) as f:
        summary = {t["id"]: t for t in json.loads(f.attrs["tracks"])}
        held: dict[int, list[int]] = {}
        for i, pair in enumerate(scene.pairs()):
            g = f[str(pair.frame0.timestamp_ns)]
            track, inst = g["track"][()], g["instance"][()]
            assert ((track > 0) == (inst > 0)).all()  # every instance is on a track
            for k in np.unique(track[track > 0]):
                assert i in summary[int(k)]["frames"]
                n = summary[int(k)]["frames"].index(i)
                assert summary[int(k)]["points"][n] == int((track == k).sum())
            objects = dynamic_objects(pair)
            for o in np.unique(objects[objects > 0]):
                on = (objects == o) & (track > 0)
                if on.sum() >= 50:
                    held.setdefault(int(o), []).append(int(np.bincount(track[on]).argmax()))
    kept = [o for o, ts in held.items() if len(ts) >= 2]
    assert kept, "no moving object tracked over two frames"
    for o in kept:  # a moving car seen in consecutive frames keeps one track
        assert len(set(held[o])) == 1, (o, held[o])


def test_eval_scores_the_tracks(inferred):
    """eval's figures are tracking_scores of the file's tracks against the moving objects,
    over the points eval scores (the 70 m box, ground out), pooled over the pairs."""
    from semanticflow_core.eval.flow import REGION_PRESETS, eval_mask
    from semanticflow_core.eval.tracking import tracking_scores

    scene_path, pred = inferred
    res = run("eval", pred, "--gt", scene_path, "--json", pred.with_suffix(".json"))
    assert res.returncode == 0, res.stderr
    tr = json.loads(pred.with_suffix(".json").read_text())["tracking"]
    gt, ids = [], []
    with open_scene(scene_path) as scene, h5py.File(pred) as f:
        for pair in scene.pairs():
            f0 = pair.frame0
            m = eval_mask(f0.points, f0.ground_mask, f0.valid_flow_mask(),
                          REGION_PRESETS["opensceneflow"])  # fmt: skip
            gt.append(dynamic_objects(pair)[m])
            ids.append(f[str(f0.timestamp_ns)]["track"][()][m])
    want = tracking_scores(gt, ids)
    assert tr["s_assoc"] == pytest.approx(want.s_assoc) and tr["objects"] == want.objects >= 1
    assert tr["id_switches"] == want.id_switches and tr["s_cls"] == pytest.approx(want.s_cls)
    assert "tracks of moving objects over the sequence" in res.stdout
    assert f"| {tr['s_assoc']:.3f} |" in res.stdout


def test_log_colours_instances_by_track_with_speed_and_heading(inferred, tmp_path):
    scene_path, pred = inferred
    out = tmp_path / "t.rrd"
    assert run("log", scene_path, "--pred", pred, "--save", out).returncode == 0
    rec = read_recording(out)
    with open_scene(scene_path) as scene, h5py.File(pred) as f:
        for i, pair in enumerate(scene.pairs()):
            g = f[str(pair.frame0.timestamp_ns)]
            track, flow, em = g["track"][()], g["flow"][()], g["ego_motion"][()]
            row = rec.one(E.INSTANCES_PRED, frame=i)
            np.testing.assert_array_equal(row.array("Points3D:class_ids"), track[track > 0])
            ctx = row.components["AnnotationContext:context"][0]
            labels = {c["class_id"]: c["class_description"]["info"]["label"] for c in ctx}
            pts = pair.frame0.points.astype(np.float64)
            residual = pts + flow - transform_points(em, pts)
            for k in np.unique(track[track > 0]):
                d = residual[track == k].mean(0)
                speed = np.linalg.norm(d[:2]) / pair.dt_s
                want = f"track {k} · {speed:.1f} m/s · {np.degrees(np.arctan2(d[1], d[0])):.0f}°"
                assert labels[int(k)] == want
