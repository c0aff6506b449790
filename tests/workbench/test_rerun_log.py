"""``semanticflow log``: the recording read back (rerun.chunk.RrdReader) holds the entity
tree of DESIGN.md, on its timelines, with the values the pipeline computed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.data import open_scene
from semanticflow_core.geometry import inv_se3, transform_points
from semanticflow_core.inspect import inspect_scene, load_setup
from semanticflow_core.model.infer import predict_pair
from tests.conftest import SERVE_PORTS
from tests.workbench.test_cli import _one_line_error, run
from workbench import palette
from workbench.cli import main
from workbench.rerun_log import entities as E
from workbench.rerun_log.config import LogConfig
from workbench.rerun_log.layers import arrow_selection, arrow_vectors
from workbench.rerun_log.readback import read_recording

REPO = Path(__file__).resolve().parents[2]
SCENE = REPO / "sample_logs" / "scene_000.h5"
CKPT = REPO / "checkpoints" / "tiny.pt"
FRAMES = (2, 3)
ARGS = ["--frames", "2:4", "--context", "1"]


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    """A recording of frames 2-3 with the shipped model and every layer, and the states it
    was made of."""
    out = tmp_path_factory.mktemp("rrd") / "a.rrd"
    argv = ["log", str(SCENE), *ARGS, "--checkpoint", str(CKPT), "--layers", "all"]
    assert main([*argv, "--save", str(out)]) == 0
    with open_scene(SCENE) as scene:
        states = list(
            inspect_scene(scene, range(2, 4), CoarseConfig(), load_setup(CKPT), context=1)
        )
    return read_recording(out), states, out


def _rgba(c: tuple[int, int, int]) -> int:
    return (c[0] << 24) | (c[1] << 16) | (c[2] << 8) | 255


def test_entity_tree_of_the_design_exists(logged):
    rec, states, _ = logged
    terms = sorted(states[0].losses)
    assert terms == sorted(
        ["chamfer", "dynamic_chamfer", "static", "cluster", "bf", "rigid", "smc", "dom"]
    )
    want = {
        "world", "world/ego", "world/ego/lidar/pc0", "world/ego/lidar/pc1",
        "world/ego/lidar/ground", "world/ego/coarse/dynamic", "world/ego/coarse/clusters_raw",
        "world/ego/coarse/clusters", "world/ego/model/gru/flow", "world/ego/model/gru/labels",
        "world/ego/flow/pred", "world/ego/flow/gt", "world/ego/flow/epe",
        "world/ego/instances/pred", "world/ego/instances/gt", "world/ego/instances/slots",
        "docs/frame",
        *(f"world/ego/loss/{t}" for t in terms), *(f"metrics/loss/{t}" for t in terms),
        *(f"metrics/flow/{k}" for k in ("bs", "fs", "fd", "three_way")),
        *(f"metrics/seg/{k}" for k in ("ap", "pq", "f1", "precision", "recall", "miou", "ri")),
    }  # fmt: skip
    assert want <= rec.entities, want - rec.entities
    assert rec.static["world"]["ViewCoordinates:xyz"] is not None


def test_timelines(logged):
    rec, states, _ = logged
    for i, st in zip(FRAMES, states, strict=True):
        row = rec.one(E.PC0, frame=i)
        assert row.times == {
            "frame": i,
            "sensor_time": st.timestamp_ns,
            "gru_iter": E.GRU_ITER_STRIDE * i,
        }
        k = [r.times["gru_iter"] for r in rec.at(E.GRU_FLOW, frame=i)]
        assert k == [E.GRU_ITER_STRIDE * i + j for j in (1, 2, 3, 4)]  # the tiny preset's K = 4
    assert {r.times["frame"] for r in rec.rows[E.PC0]} == set(FRAMES)


def test_points_and_pose(logged):
    rec, states, _ = logged
    for i, st in zip(FRAMES, states, strict=True):
        f0, f1 = st.pair.frame0, st.pair.frame1
        # pc0 and ground split frame t: each point is sent once.
        g = st.labels.ground.astype(bool)
        assert 0 < g.sum() < f0.num_points
        np.testing.assert_array_equal(rec.one(E.PC0, frame=i).array("Points3D:positions"),
                                      f0.points[~g])  # fmt: skip
        np.testing.assert_array_equal(rec.one(E.GROUND, frame=i).array("Points3D:positions"),
                                      f0.points[g])  # fmt: skip
        # t+1 is drawn in t's coordinates (moved back by the ego motion), off its ground.
        pc1 = rec.one(E.PC1, frame=i).array("Points3D:positions")
        back = transform_points(inv_se3(st.pair.ego_motion), f1.points)
        np.testing.assert_allclose(pc1, back[~st.labels1.ground.astype(bool)], atol=1e-4)
        tr = rec.one(E.EGO, frame=i)
        np.testing.assert_allclose(tr.array("Transform3D:translation")[0], f0.pose[:3, 3])


def test_predicted_flow_equals_the_models_output(logged):
    """The arrows are the flow of a fresh forward pass, at the documented subsample."""
    rec, states, _ = logged
    setup = load_setup(CKPT)
    cfg = LogConfig()
    instances = 0
    for i, st in zip(FRAMES, states, strict=True):
        # the scene has poses: the model gets their ego motion, as infer gives it
        pred = predict_pair(
            setup.model, st.pair, setup.crop_m, setup.remove_ground,
            ego_motion=st.pair.ego_motion,
        )  # fmt: skip
        pts = st.pair.frame0.points
        # Drawn with the frame's true ego motion (the scene has poses), the rule both
        # viewers share, not the model's own estimate.
        assert st.pair.ego_motion is not None
        v = arrow_vectors(pts, pred.flow, st.pair.ego_motion, cfg)
        sel = arrow_selection(v, cfg)
        assert len(sel) > 10
        row = rec.one(E.FLOW_PRED, frame=i)
        np.testing.assert_allclose(row.array("Arrows3D:vectors"), v[sel], atol=1e-5)
        np.testing.assert_array_equal(row.array("Arrows3D:origins"), pts[sel])
        # 'motion' arrows undo the ego motion: applying it gives back pc0 + flow.
        moved = transform_points(st.pair.ego_motion, pts[sel] + v[sel])
        np.testing.assert_allclose(moved, pts[sel] + pred.flow[sel], atol=1e-3)
        # The last GRU iteration is the final flow.
        last = rec.at(E.GRU_FLOW, frame=i)[-1].array("Arrows3D:vectors")
        np.testing.assert_allclose(last, v[sel], atol=1e-5)
        labels = rec.one(E.INSTANCES_SLOTS, frame=i).array("Points3D:class_ids")
        np.testing.assert_array_equal(labels, pred.label[pred.label > 0])
        # instances/pred holds what bench scores, the grouped foreground, coloured by
        # track: the same points, each instance on one track, its id kept beside it
        row = rec.one(E.INSTANCES_PRED, frame=i)
        on = pred.instance > 0
        np.testing.assert_array_equal(row.array("Points3D:positions"), pts[on])
        inst, track = row.array("instance"), row.array("Points3D:class_ids")
        np.testing.assert_array_equal(inst, pred.instance[on])
        assert all(len(np.unique(track[inst == k])) == 1 for k in np.unique(inst))
        assert (track > 0).all()
        instances += len(inst)
    assert instances > 0  # the frames' moving cars


def test_coarse_layers_and_annotation_contexts(logged):
    rec, states, _ = logged
    for i, st in zip(FRAMES, states, strict=True):
        ids = rec.one(E.CLUSTERS, frame=i).array("Points3D:class_ids")
        np.testing.assert_array_equal(ids, st.labels.cluster[st.labels.cluster > 0])
        raw = rec.one(E.CLUSTERS_RAW, frame=i).array("Points3D:class_ids")
        np.testing.assert_array_equal(raw, st.labels.cluster_raw[st.labels.cluster_raw > 0])
        psi = rec.one(E.DYNAMIC, frame=i).array("Points3D:positions")
        assert len(psi) == int(st.labels.dufo.sum())
        ctx = rec.one(E.COARSE, frame=i).components["AnnotationContext:context"][0]
        colours = {c["class_id"]: c["class_description"]["info"]["color"] for c in ctx}
        for k in np.unique(ids):
            assert colours[int(k)] == _rgba(palette.instance_colour(int(k)))
        res = rec.one(E.ICP_RESIDUALS, frame=i)
        icp = st.trace.stage("coarse/ego", st.timestamp_ns)
        np.testing.assert_allclose(res.array("residual"), icp["residual"], rtol=1e-6)


def test_errors_losses_and_metrics(logged):
    rec, states, _ = logged
    for i, st in zip(FRAMES, states, strict=True):
        epe = rec.one(E.FLOW_EPE, frame=i)
        scored = st.confusion != 4
        ok = np.isfinite(st.epe) & scored
        np.testing.assert_allclose(epe.array("epe_m"), st.epe[ok], rtol=1e-6)
        conf = rec.one(E.FLOW_CONFUSION, frame=i).array("Points3D:class_ids")
        np.testing.assert_array_equal(conf, st.confusion[scored])
        for term, view in st.losses.items():
            heat = rec.one(E.loss_points(term), frame=i)
            counted = np.isfinite(view.per_point)
            assert len(heat.array("Points3D:positions")) == int(counted.sum()) > 0
            np.testing.assert_allclose(heat.array(term), view.per_point[counted], rtol=1e-6)
            value = rec.one(f"metrics/loss/{term}", frame=i).array("Scalars:scalars")[0]
            assert value == pytest.approx(view.value, rel=1e-6)
        for key in ("flow/three_way", "flow/fd", "seg/pq", "coarse/psi_iou"):
            got = rec.one(f"metrics/{key}", frame=i).array("Scalars:scalars")[0]
            assert got == pytest.approx(st.metrics[key], rel=1e-9)
        doc = rec.one(E.DOC, frame=i).components["TextDocument:text"]
        assert f"## Frame {i}" in str(doc) and "three_way" in str(doc)
        assert '"ratio_tau": 0.02' in str(doc) and "tiny.pt" in str(doc)  # the configs


def test_the_default_layers_are_lean_and_every_group_is_one_flag_away(logged, tmp_path):
    full, _, full_path = logged
    out = tmp_path / "lean.rrd"
    assert main(["log", str(SCENE), *ARGS, "--checkpoint", str(CKPT), "--save", str(out)]) == 0
    lean = read_recording(out)
    heavy = {E.FLOW_CONFUSION, E.INSTANCES_SLOTS, E.GRU_LABELS, E.ICP_RESIDUALS}
    heavy |= {e for e in full.entities if e.startswith(f"{E.LOSS}/")}
    assert heavy <= full.entities, heavy - full.entities
    assert not heavy & set(lean.rows), heavy & set(lean.rows)  # (static legends aside)
    # what the default views start from is all there, value for value
    kept = {E.PC0, E.PC1, E.GROUND, E.DYNAMIC, E.CLUSTERS, E.CLUSTERS_RAW, E.FLOW_PRED,
            E.FLOW_GT, E.FLOW_EPE, E.INSTANCES_PRED, E.INSTANCES_GT, E.GRU_FLOW}  # fmt: skip
    assert kept <= lean.entities
    for e in kept:
        for i in FRAMES:
            rows_a, rows_b = lean.at(e, frame=i), full.at(e, frame=i)  # (GRU: one per k)
            assert len(rows_a) == len(rows_b) >= 1
            for ra, rb in zip(rows_a, rows_b, strict=True):
                assert ra.times == rb.times and ra.components.keys() == rb.components.keys()
                for k in ra.components:
                    np.testing.assert_array_equal(ra.array(k), rb.array(k))
    # metrics stay: loss scalars too (they cost nothing)
    assert "metrics/loss/chamfer" in lean.entities
    with open_scene(SCENE) as scene:
        points = sum(scene.num_points(i) for i in FRAMES)
    per_point = out.stat().st_size / points
    assert per_point <= 40, per_point  # issue 15's aim for a default recording
    assert full_path.stat().st_size / points > 2.5 * per_point
    # --layers adds groups; a bad name is one line and writes nothing
    out2 = tmp_path / "losses.rrd"
    argv = ["log", str(SCENE), "--frames", "2", "--context", "1", "--checkpoint", str(CKPT)]
    assert main([*argv, "--layers", "lidar,losses", "--save", str(out2)]) == 0
    rec = read_recording(out2)
    assert {E.PC0, "world/ego/loss/chamfer"} <= rec.entities
    assert not {E.FLOW_EPE, E.CLUSTERS, E.GRU_FLOW} & rec.entities
    bad = tmp_path / "bad.rrd"
    _one_line_error(run("log", SCENE, "--layers", "default,lossses", "--save", bad),
                    "--layers", "lossses")  # fmt: skip
    assert not bad.exists()


def test_without_checkpoint_logs_data_and_coarse_only(tmp_path):
    out = tmp_path / "c.rrd"
    assert main(["log", str(SCENE), "--frames", "3", "--context", "1", "--save", str(out)]) == 0
    rec = read_recording(out)
    assert {E.PC0, E.CLUSTERS, E.DYNAMIC, E.FLOW_GT, E.INSTANCES_GT} <= rec.entities
    model = {e for e in rec.entities if "/model/" in e or "/loss/" in e or e == E.FLOW_PRED}
    assert model == set()
    assert "metrics/coarse/psi_iou" in rec.entities and "metrics/flow/three_way" not in rec.entities
    assert "No checkpoint" in str(rec.one(E.DOC, frame=3).components["TextDocument:text"])


def _without_ground_truth(src: Path, dst: Path, frames: int = 4) -> Path:
    with h5py.File(src) as f, h5py.File(dst, "w") as g:
        for key in sorted(f.keys(), key=int)[:frames]:
            for name in ("lidar", "ground_mask", "pose"):
                g.create_dataset(f"{key}/{name}", data=f[key][name][()])
    return dst


def test_without_ground_truth_logs_what_needs_none(tmp_path):
    scene = _without_ground_truth(SCENE, tmp_path / "nogt.h5")
    out = tmp_path / "n.rrd"
    argv = [str(scene), "--frames", "1:3", "--context", "1", "--checkpoint", str(CKPT)]
    assert main(["log", *argv, "--layers", "default,losses", "--save", str(out)]) == 0
    rec = read_recording(out)
    assert {E.PC0, E.CLUSTERS, E.FLOW_PRED, E.GRU_FLOW, "world/ego/loss/chamfer"} <= rec.entities
    gt = {E.FLOW_GT, E.FLOW_EPE, E.FLOW_CONFUSION, E.INSTANCES_GT, "metrics/flow/three_way"}
    assert gt & set(rec.rows) == set()  # (the confusion's static legend is there anyway)
    assert "No ground truth" in str(rec.one(E.DOC, frame=1).components["TextDocument:text"])


@pytest.mark.xdist_group(SERVE_PORTS)
def test_bad_input_is_one_line_and_leaves_no_recording(tmp_path):
    out = tmp_path / "x.rrd"
    _one_line_error(run("log", tmp_path / "missing.h5", "--save", out), "no such file")
    _one_line_error(run("log", SCENE, "--frames", "40:50", "--save", out), "reaches beyond the")
    _one_line_error(run("log", SCENE, "--frames", "a:b", "--save", out), "not a frame range")
    _one_line_error(
        run("log", SCENE, "--checkpoint", CKPT, "--preset", "paper", "--save", out), "preset"
    )
    a_file = tmp_path / "a_file"  # a missing folder is made; a file in the way is refused
    a_file.write_text("x")
    _one_line_error(run("log", SCENE, "--save", a_file / "x.rrd"), "is a file, not a folder")
    a_file.unlink()
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    res = subprocess.run([sys.executable, "-m", "workbench.cli", "log", str(SCENE)],
                         capture_output=True, text=True, env=env)  # fmt: skip
    _one_line_error(res, "no display", "--save")
    import socket

    with socket.socket() as s:  # --serve's web port taken
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("0.0.0.0", 9090))
        s.listen()
        _one_line_error(run("log", SCENE, "--frames", "3", "--serve"), "9090", "in use")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.xdist_group(SERVE_PORTS)
@pytest.mark.parametrize("stop", ["SIGINT", "SIGTERM"])
def test_serve_keeps_the_web_viewer_up_until_interrupted(stop):
    import signal
    import time
    import urllib.request

    proc = subprocess.Popen(
        [sys.executable, "-m", "workbench.cli", "log", str(SCENE), "--frames", "3",
         "--context", "1", "--serve"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        # A suite started in the background (nohup, `&`) ignores SIGINT, and Python keeps
        # an ignored SIGINT ignored: give the server the default, so Ctrl-C stops it.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        lines = []
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if "serving the recording" in line or not line:
                break
        assert any("web viewer at http://localhost:9090/?url=rerun" in x for x in lines), lines
        assert urllib.request.urlopen("http://127.0.0.1:9090/", timeout=10).status == 200
        proc.send_signal(getattr(signal, stop))
        assert proc.wait(timeout=120) == 0  # a loaded CI machine is slow to shut the server
    finally:
        proc.kill()


VARIED = REPO / "checkpoints" / "tiny_varied.pt"


@pytest.fixture(scope="module")
def ab_logged(tmp_path_factory):
    """Frames 2-3 logged as A/B: A the shipped model, B tiny_varied.pt, once from the
    checkpoints and once from their predictions files; and the files themselves."""
    tmp = tmp_path_factory.mktemp("ab")
    preds = {}
    for name, ckpt in (("a", CKPT), ("b", VARIED)):
        preds[name] = tmp / f"{name}.h5"
        assert (
            main(["infer", str(SCENE), "--checkpoint", str(ckpt), "--out", str(preds[name])]) == 0
        )
    ckpts, files = tmp / "ckpts.rrd", tmp / "files.rrd"
    argv = ["log", str(SCENE), *ARGS, "--no-losses"]
    assert (
        main([*argv, "--checkpoint", str(CKPT), "--compare", str(VARIED), "--save", str(ckpts)])
        == 0
    )
    assert main([*argv, "--pred", str(preds["a"]), "--compare-pred", str(preds["b"]),
                 "--save", str(files)]) == 0  # fmt: skip
    return read_recording(ckpts), read_recording(files), preds


def _epe(pred: Path, frame) -> np.ndarray:
    with h5py.File(pred) as f:
        flow = f[str(frame.timestamp_ns)]["flow"][()]
    e = np.linalg.norm(flow - frame.flow, axis=1)
    e[~frame.valid_flow_mask()] = np.nan
    return e


def _delta_row(rec, i: int, f0, ea: np.ndarray, eb: np.ndarray):
    """The delta row of frame ``i``, checked against the two models' EPE ``ea``, ``eb``."""
    row = rec.one(E.EPE_DELTA, frame=i)
    pos = row.array("Points3D:positions")
    # Drawn on the points the error layers draw, EPE_B - EPE_A each.
    at = {tuple(p): k for k, p in enumerate(f0.points.astype(np.float32))}
    idx = np.array([at[tuple(p)] for p in pos])
    d = row.array("epe_delta_m")
    np.testing.assert_allclose(d, eb[idx] - ea[idx], atol=1e-5)
    assert np.abs(d).max() > 0.05  # the two models differ
    # B's EPE layer holds B's EPE, A's holds A's.
    np.testing.assert_allclose(rec.one(E.compared(E.FLOW_EPE), frame=i).array("epe_m"), eb[idx],
                               atol=1e-5)  # fmt: skip
    np.testing.assert_allclose(rec.one(E.FLOW_EPE, frame=i).array("epe_m"), ea[idx], atol=1e-5)
    # Blue where B is better, red where it is worse.
    colours = row.array("Points3D:colors").astype(np.uint32)
    blue, red = (colours >> 8) & 255, colours >> 24
    assert (blue[d < -0.1] > red[d < -0.1]).all() and (red[d > 0.1] > blue[d > 0.1]).all()
    return row


def test_compare_logs_b_beside_a_and_the_epe_delta(ab_logged):
    rec, _, _ = ab_logged
    b_layers = {E.compared(p) for p in (E.FLOW_PRED, E.FLOW_EPE, E.INSTANCES_PRED, E.GRU_FLOW)}
    assert b_layers | {E.EPE_DELTA, E.FLOW_PRED, E.FLOW_EPE} <= rec.entities
    assert {"metrics/compare/A/flow/fd", "metrics/compare/B/flow/fd",
            "metrics/compare/B/seg/pq"} <= rec.entities  # fmt: skip
    with open_scene(SCENE) as scene:
        a, b = (list(inspect_scene(scene, range(2, 4), CoarseConfig(), load_setup(c), context=1))
                for c in (CKPT, VARIED))  # fmt: skip
    for sa, sb in zip(a, b, strict=True):
        _delta_row(rec, sa.index, sa.pair.frame0, sa.epe, sb.epe)
        for who, st in (("A", sa), ("B", sb)):
            row = rec.one(f"metrics/compare/{who}/flow/three_way", frame=sa.index)
            assert row.array("Scalars:scalars")[0] == pytest.approx(st.metrics["flow/three_way"])


def test_compare_from_prediction_files(ab_logged):
    _, rec, preds = ab_logged
    with open_scene(SCENE) as scene:
        for i in FRAMES:
            f0 = scene.pair(i).frame0
            _delta_row(rec, i, f0, _epe(preds["a"], f0), _epe(preds["b"], f0))
    # A file has no network output: no GRU iterations for either model.
    assert E.GRU_FLOW not in rec.entities and E.compared(E.GRU_FLOW) not in rec.entities


def test_compare_without_ground_truth_logs_the_flow_difference(tmp_path):
    scene = _without_ground_truth(SCENE, tmp_path / "nogt.h5")
    preds = {}
    for name, ckpt in (("a", CKPT), ("b", VARIED)):
        preds[name] = tmp_path / f"{name}.h5"
        assert (
            main(["infer", str(scene), "--checkpoint", str(ckpt), "--out", str(preds[name])]) == 0
        )
    out = tmp_path / "n.rrd"
    argv = ["log", str(scene), "--frames", "1:2", "--context", "1", "--save", str(out)]
    assert main([*argv, "--pred", str(preds["a"]), "--compare-pred", str(preds["b"])]) == 0
    row = read_recording(out).one(E.EPE_DELTA, frame=1)
    with h5py.File(preds["a"]) as fa, h5py.File(preds["b"]) as fb, open_scene(scene) as sc:
        ts = str(sc.timestamps[1])
        want = np.linalg.norm(fb[ts]["flow"][()] - fa[ts]["flow"][()], axis=1)
        pts = sc.frame(1).points.astype(np.float32)
    at = {tuple(p): k for k, p in enumerate(pts)}
    idx = np.array([at[tuple(p)] for p in row.array("Points3D:positions")])
    np.testing.assert_allclose(row.array("flow_diff_m"), want[idx], atol=1e-5)
    assert "epe_delta_m" not in row.components


def test_compare_refuses_bad_pairings(tmp_path):
    out = tmp_path / "x.rrd"
    _one_line_error(run("log", SCENE, "--compare", VARIED, "--save", out), "needs model A")
    _one_line_error(
        run("log", SCENE, "--checkpoint", CKPT, "--pred", tmp_path / "a.h5", "--save", out),
        "not both",
    )
    _one_line_error(
        run("log", SCENE, "--checkpoint", CKPT, "--compare-pred", tmp_path / "b.h5", "--save", out),
        "no such file",
    )
    assert list(tmp_path.iterdir()) == []
