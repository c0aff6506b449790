"""``semanticflow log`` on a scene with poses and no flow labels (what a real sequence
gives): the harm scalars are harm.py's figures for each frame, and the points coloured by
‖F − F_ego‖ brighten as the deviation grows."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from semanticflow_core.coarse.labels_file import open_labels
from semanticflow_core.data import open_scene
from semanticflow_core.eval.harm import HarmConfig, pair_harm
from semanticflow_core.inspect.harm_view import harm_metrics
from semanticflow_core.sim import LidarConfig, SimConfig, simulate_scene
from tests.conftest import strip_flow_labels
from workbench import palette
from workbench.cli import main
from workbench.rerun_log import entities as E
from workbench.rerun_log.blueprint import default_blueprint
from workbench.rerun_log.layers import residual_classes
from workbench.rerun_log.readback import read_recording

REPO = Path(__file__).resolve().parents[2]
CKPT = REPO / "checkpoints" / "tiny.pt"
FRAMES = (1, 2)


def _luminance(rgba: np.ndarray) -> np.ndarray:
    c = rgba.astype(np.uint32)
    return 0.2126 * (c >> 24) + 0.7152 * ((c >> 16) & 255) + 0.0722 * ((c >> 8) & 255)


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    """A light simulated scene with its flow labels removed (poses and ground kept), its
    labels and the shipped model's predictions as files, and the recording of frames 1-2
    made from them."""
    tmp = tmp_path_factory.mktemp("harm")
    sim, scene = tmp / "sim.h5", tmp / "nogt.h5"
    simulate_scene(SimConfig(frames=4, seed=11, lidar=LidarConfig(azimuth_steps=450)), sim)
    strip_flow_labels(sim, scene)
    labels, pred, out = tmp / "nogt.labels.h5", tmp / "pred.h5", tmp / "nogt.rrd"
    assert main(["label", str(scene), "--out", str(labels)]) == 0
    assert main(["infer", str(scene), "--checkpoint", str(CKPT), "--out", str(pred)]) == 0
    argv = ["log", str(scene), "--frames", "1:3", "--pred", str(pred), "--labels", str(labels)]
    assert main([*argv, "--save", str(out)]) == 0
    return read_recording(out), scene, labels, pred


def test_with_flow_labels_the_residual_is_logged_and_the_harm_is_not(tmp_path):
    """The residual needs a prediction and poses, not flow labels; the harm scores are
    for scenes without them (with them, the EPE is logged)."""
    sim = tmp_path / "sim.h5"
    simulate_scene(SimConfig(frames=3, seed=12, lidar=LidarConfig(azimuth_steps=450)), sim)
    pred, out = tmp_path / "pred.h5", tmp_path / "gt.rrd"
    assert main(["infer", str(sim), "--checkpoint", str(CKPT), "--out", str(pred)]) == 0
    argv = ["log", str(sim), "--frames", "1", "--context", "1", "--pred", str(pred)]
    assert main([*argv, "--save", str(out)]) == 0
    rec = read_recording(out)
    assert {E.FLOW_RESIDUAL, E.FLOW_EPE, "metrics/flow/three_way"} <= rec.entities
    assert not any(e.startswith(E.HARM) for e in rec.entities)
    with open_scene(sim) as scene, h5py.File(pred) as f:
        pair = scene.pair(1)
        flow = f[str(pair.frame0.timestamp_ns)]["flow"][()]
    d = np.linalg.norm(flow - pair.ego_flow(), axis=1)
    row = rec.one(E.FLOW_RESIDUAL, frame=1)
    pos = row.array("Points3D:positions")  # pc0's points: frame t off the ground
    np.testing.assert_array_equal(pos, rec.one(E.PC0, frame=1).array("Points3D:positions"))
    at = {tuple(q): k for k, q in enumerate(pair.frame0.points.astype(np.float32))}
    idx = np.array([at[tuple(q)] for q in pos])
    np.testing.assert_array_equal(row.array("Points3D:class_ids"), residual_classes(d[idx]))


def _expected(scene_path, labels_path, pred_path, i):
    """Frame i's harm straight from harm.py, on the files (what ``eval`` scores), and its
    ‖F − F_ego‖ per point."""
    with open_scene(scene_path) as scene, h5py.File(pred_path) as f:
        pair = scene.pair(i)
        f0 = pair.frame0
        g = f[str(f0.timestamp_ns)]
        flow, instance = g["flow"][()], g["instance"][()]
        lab = open_labels(labels_path, scene).frame(i, f0.num_points)
        h = pair_harm(f0.points, flow, pair.ego_flow(), f0.ground_mask, lab.dufo, instance)
        residual = np.linalg.norm(flow - pair.ego_flow(), axis=1)
        return h, residual, f0.points, lab.ground.astype(bool)


def test_harm_scalars_are_harm_py_figures(logged):
    rec, scene, labels, pred = logged
    for i in FRAMES:
        h, _, _, _ = _expected(scene, labels, pred, i)
        assert h.points > 1000 and h.static is not None
        want = harm_metrics(h, HarmConfig())
        for key in ("harm/median", "harm/p90", "harm/share/above_0.05", "harm/share/above_0.1",
                    "harm/share/above_0.2", "harm/share/static_moved_0.1",
                    "harm/static_instances", "harm/band/range_0-10m",
                    "harm/band/height_below_0.5m"):  # fmt: skip
            assert key in want
        for key, value in want.items():
            path = E.metric(key)
            if not np.isfinite(value):  # an empty band logs nothing
                assert not rec.at(path, frame=i)
                continue
            got = rec.one(path, frame=i).array("Scalars:scalars")[0]
            assert got == pytest.approx(value, rel=1e-6, abs=1e-9), key
        assert want["harm/median"] == pytest.approx(h.median_m)
        assert want["harm/share/above_0.1"] == pytest.approx(h.share_above(0.1))
        # the frame's document has them too, and says where they come from
        doc = str(rec.one(E.DOC, frame=i).components["TextDocument:text"])
        assert "### harm" in doc and f"| median | {h.median_m:.4g} |" in doc
        assert f"over the {h.points} non-ground points" in doc
    # no flow labels: no EPE-based metric, no EPE layer
    assert not {e for e in rec.rows if e.startswith(("metrics/flow", "metrics/seg"))}
    assert E.FLOW_EPE not in rec.entities


def test_residual_points_brighten_with_the_deviation(logged):
    rec, scene, labels, pred = logged
    legend = rec.static[E.FLOW_RESIDUAL]["AnnotationContext:context"][0]
    colour_of = {c["class_id"]: c["class_description"]["info"]["color"] for c in legend}
    assert sorted(colour_of) == list(range(1, 32))  # 1 cm bins up to 0.3 m, and above
    for i in FRAMES:
        _, residual, points, ground = _expected(scene, labels, pred, i)
        row = rec.one(E.FLOW_RESIDUAL, frame=i)
        np.testing.assert_array_equal(row.array("Points3D:positions"), points[~ground])
        d = residual[~ground]
        ids = row.array("Points3D:class_ids")
        np.testing.assert_array_equal(ids, residual_classes(d))
        np.testing.assert_array_equal(ids, np.minimum(np.floor(d * 100), 30) + 1)
        colours = np.array([colour_of[int(k)] for k in ids], np.uint32)
        # The colours are the EPE's map, at each centimetre bin's centre.
        rgb = np.stack([colours >> 24, (colours >> 16) & 255, (colours >> 8) & 255], 1)
        centre = np.minimum((ids.astype(np.float64) - 1 + 0.5) * 0.01, 0.3)
        near = palette.residual_colours(centre)
        np.testing.assert_array_equal(rgb, near)
        # Brighter is worse: a point 1 cm or more further from F_ego than another (below
        # the 0.3 m top of the scale) is brighter; every point from 0.3 m up has the top.
        lum = _luminance(colours)
        order = np.argsort(d)
        ds, ls = d[order], lum[order]
        assert ds[0] < 0.01 and ds[-1] > 0.3  # the frame spans the scale
        prev = np.searchsorted(ds, ds - 0.01, side="right") - 1  # last one ≥ 1 cm below
        best = np.maximum.accumulate(ls)
        j = (prev >= 0) & (ds <= 0.3)
        assert j.sum() > 10 and (best[prev[j]] < ls[j]).all()
        assert (ls[ds >= 0.3] == ls[-1]).all() and ls[0] < ls[-1] / 3
        assert (lum[d < 0.01] < 60).all()  # 0 is dark


def test_the_blueprint_shows_the_harm_scores():
    """Without flow labels the metric column plots ``metrics/harm`` (the EPE views would
    stay empty), and the Scene view shows the residual colours in place of pc0."""
    import rerun.blueprint as rrb

    def views(bp):
        out, todo = {}, [bp.root_container]
        while todo:
            c = todo.pop()
            for x in getattr(c, "contents", None) or []:
                if isinstance(x, rrb.View):
                    out[x.name] = x
                else:
                    todo.append(x)
        return out

    harm, plain = views(default_blueprint(harm=True)), views(default_blueprint())
    assert E.HARM in {str(v.origin) for v in harm.values()}
    assert f"{E.HARM}/share" in {str(v.origin) for v in harm.values()}
    assert f"{E.MOTION}/share_short" in {str(v.origin) for v in harm.values()}
    assert "Flow EPE (m)" in plain and "Flow EPE (m)" not in harm
    assert not any(str(v.origin).startswith(E.HARM) for v in plain.values())
    assert "Losses" in harm and "Losses" not in views(default_blueprint(harm=True, losses=False))


def test_motion_scalars_are_motion_py_figures(logged):
    """``metrics/motion/...`` is eval/motion.py's score of the files' flow and instances
    with the sidecar's clusters of t and ψ of t+1, and the frame's document lists the
    worst objects."""
    from semanticflow_core.eval.motion import pair_motion
    from semanticflow_core.inspect.harm_view import motion_metrics

    rec, scene, labels, pred = logged
    for i in FRAMES:
        with open_scene(scene) as s, h5py.File(pred) as f:
            pair = s.pair(i)
            f0, f1 = pair.frame0, pair.frame1
            g = f[str(f0.timestamp_ns)]
            lab = open_labels(labels, s)
            l0, l1 = lab.frame(i, f0.num_points), lab.frame(i + 1, f1.num_points)
            m = pair_motion(f0.points, f1.points, g["flow"][()], pair.ego_flow(), f0.ground_mask,
                            f1.ground_mask, l0.cluster, l1.dufo, g["instance"][()])  # fmt: skip
        want = motion_metrics(m)
        assert want["motion/objects"] == len(m.objects) > 0
        for key, value in want.items():
            if not np.isfinite(value):
                assert not rec.at(E.metric(key), frame=i)
                continue
            got = rec.one(E.metric(key), frame=i).array("Scalars:scalars")[0]
            assert got == pytest.approx(value, rel=1e-6, abs=1e-9), key
        doc = str(rec.one(E.DOC, frame=i).components["TextDocument:text"])
        assert f"Motion, without flow labels: {len(m.objects)} objects" in doc
        for o in m.worst(3):
            assert o.describe() in doc
