"""The Viser viewer: a real server on a free port, driven through its GUI handles."""

from __future__ import annotations

import dataclasses
import socket
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from semanticflow_core.coarse.config import ClusterConfig, CoarseConfig
from semanticflow_core.coarse.labels_file import open_labels, write_labels
from semanticflow_core.coarse.pipeline import label_scene
from semanticflow_core.coarse.window import label_frames
from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.errors import InputError
from semanticflow_core.inspect import load_setup
from semanticflow_core.sim import LidarConfig, SimConfig, simulate_scene
from tests.workbench.test_cli import _one_line_error, run
from workbench import palette
from workbench.cli import main
from workbench.viewer import ViewerApp
from workbench.viewer.controls import control_specs, with_values
from workbench.viewer.layers import flow_arrows, subsample
from workbench.viewer.pick import nearest_to_ray

pytest.importorskip("viser")

REPO = Path(__file__).resolve().parents[2]
CKPT = REPO / "checkpoints" / "tiny.pt"
FRAME, CONTEXT = 1, 1


def coarse(scene_path, cfg, i=FRAME):
    """Frame i's labels straight from the core, as the viewer should compute them."""
    return dict(label_frames(open_scene(scene_path), i, i + 2, cfg, CONTEXT))[i]


@pytest.fixture(scope="module")
def sim_scene(tmp_path_factory):
    """A lighter scene than the shared fixture's (about 11k points a frame): every
    threshold change re-runs the coarse stage and the model."""
    path = tmp_path_factory.mktemp("view") / "scene.h5"
    simulate_scene(SimConfig(frames=3, seed=11, lidar=LidarConfig(azimuth_steps=450)), path)
    return path


@pytest.fixture(scope="module")
def app(sim_scene):
    a = ViewerApp(sim_scene, load_setup(CKPT), frame=FRAME, context=CONTEXT, port=0)
    yield a
    a.close()


# ----------------------------------------------------------------- pure parts
def test_control_specs_come_from_the_field_declarations():
    specs = {s.key: s for s in control_specs(CoarseConfig())}
    eps = specs["cluster.eps_m"]
    doc = {f.name: f.metadata["doc"] for f in dataclasses.fields(ClusterConfig)}
    # eps has lo=0 open, step 0.05: the slider starts one step above 0.
    assert (eps.kind, eps.lo, eps.hi, eps.step, eps.widget) == ("float", 0.05, 5.0, 0.05, "slider")
    assert eps.doc == doc["eps_m"]
    assert (specs["cluster.min_samples"].lo, specs["cluster.min_samples"].hi) == (1, 200)
    assert specs["cluster.min_cluster_points"].widget == "number"  # 10000 steps
    assert specs["cluster.consensus"].widget == "checkbox"
    for sub in ("ground", "dynamic", "cluster", "ego"):
        cls = type(getattr(CoarseConfig(), sub))
        for f in dataclasses.fields(cls):  # every field with both bounds has a control
            if f.metadata.get("lo") is not None and f.metadata.get("hi") is not None:
                assert f"{sub}.{f.name}" in specs


def test_with_values_rebuilds_nested_configs_and_refuses_nonsense():
    cfg = with_values(CoarseConfig(), {("cluster", "eps_m"): 0.4, ("dynamic", "d_s"): 0.5})
    assert cfg.cluster.eps_m == 0.4 and cfg.dynamic.d_s == 0.5
    assert cfg.ego == CoarseConfig().ego
    with pytest.raises(InputError, match="min_range_m must be below max_range_m"):
        with_values(CoarseConfig(), {("dynamic", "max_range_m"): 1.0})


def test_nearest_to_ray_prefers_the_front_point_within_the_radius():
    pts = np.array([[0, 0, 0], [0, 0, 5], [1, 0, 0], [0.05, 0, 3]], np.float32)
    down = np.array([0.0, 0.0, -1.0])
    assert nearest_to_ray(pts, [0, 0, 10], down, radius_m=0.1) == 1
    assert nearest_to_ray(pts, [0, 0, 10], -down, radius_m=0.1) is None  # all behind
    # Nothing within 5 cm of a slanted ray: the smallest angle (0.01 rad, point 0) wins.
    slant = np.array([0.01, 0.0, -1.0])
    assert nearest_to_ray(pts[[0, 2]], [0, 0, 10], slant, radius_m=0.05) == 0
    assert nearest_to_ray(pts[[2]], [0, 0, 10], slant, radius_m=0.05) is None


# -------------------------------------------------------------- the live app
def test_points_and_instance_colours(app, sim_scene):
    pc0 = app.handles["pc0"]
    f0 = open_scene(sim_scene).frame(FRAME)
    assert pc0.points.dtype == np.float32 and np.array_equal(pc0.points, f0.points)
    expected = coarse(sim_scene, CoarseConfig())
    assert np.array_equal(app.state.labels.cluster, expected.cluster)
    assert np.array_equal(pc0.colors, palette.instance_colours(expected.cluster))
    psi = app.handles["psi"]
    assert np.array_equal(psi.points, f0.points[expected.dufo.astype(bool)])


def test_layer_toggles_and_colour_by(app):
    app.toggles["psi"].value = True
    assert app.handles["psi"].visible
    app.toggles["psi"].value = False
    assert app.handles["psi"].visible is False
    st = app.state
    options = app.colour_by.options
    for term in ("chamfer", "dynamic_chamfer", "static", "cluster", "bf", "rigid", "smc", "dom"):
        assert f"loss: {term}" in options
    assert {"EPE", "confusion", "GT instance"} <= set(options)
    app.colour_by.value = "ψ"
    dyn = st.labels.dufo.astype(bool)
    cols = app.handles["pc0"].colors
    assert (cols[dyn] == palette.DYNAMIC).all() and (cols[~dyn] == palette.BACKGROUND).all()
    app.colour_by.value = "loss: chamfer"
    assert np.array_equal(app.handles["pc0"].colors, palette.heat(st.losses["chamfer"].per_point))
    app.colour_by.value = "predicted instance"  # the moving instances bench scores
    cols = app.handles["pc0"].colors
    assert np.array_equal(cols, palette.instance_colours(st.prediction.instance))
    app.colour_by.value = "instance"
    app.point_size.value = 0.1
    assert app.handles["pc0"].point_size == pytest.approx(0.1)


def test_click_shows_the_nearest_points_values(app):
    st = app.state
    pts = st.pair.frame0.points
    i = int(np.argmax(pts[:, 2]))  # the top-most point: nothing lies above it
    values = app.pick(pts[i] + np.array([0, 0, 30.0]), [0, 0, -1])
    assert values["point"] == i and app.selected == i
    assert values["psi"] == st.labels.dufo[i] and values["cluster"] == st.labels.cluster[i]
    np.testing.assert_allclose(values["gt_flow"], st.pair.frame0.flow[i], rtol=1e-6)
    np.testing.assert_allclose(values["pred_flow"], st.prediction.flow[i], rtol=1e-6)
    assert values["pred_instance"] == st.prediction.instance[i]
    for term, view in st.losses.items():
        np.testing.assert_equal(values[f"loss/{term}"], view.per_point[i])
    assert f"| cluster | {st.labels.cluster[i]} |" in app.point_panel.content
    assert app.pick([0, 0, 1000.0], [0, 0, 1]) is None  # a ray into the sky


def test_nonsense_threshold_shows_the_error_and_keeps_the_labels(app):
    before, colours = app.state, app.handles["pc0"].colors.copy()
    app.controls.handles["dynamic.max_range_m"].value = 1.0  # = min_range_m
    assert "min_range_m must be below max_range_m" in app.threshold_error.content
    assert app.state is before and app.cfg.dynamic.max_range_m == 100.0
    assert np.array_equal(app.handles["pc0"].colors, colours)
    app.controls.handles["dynamic.max_range_m"].value = 100.0  # valid again: cached
    assert app.threshold_error.content == "" and app.state is before


def test_eps_slider_reruns_the_coarse_stage(app, sim_scene):
    old = app.state.labels.cluster
    app.controls.handles["cluster.eps_m"].value = 0.3
    cfg = dataclasses.replace(CoarseConfig(), cluster=ClusterConfig(eps_m=0.3))
    assert app.cfg == cfg
    expected = coarse(sim_scene, cfg).cluster
    assert not np.array_equal(expected, old)
    assert np.array_equal(app.state.labels.cluster, expected)
    assert np.array_equal(app.handles["pc0"].colors, palette.instance_colours(expected))
    app.reset_button.value = True  # back to the defaults (cached)
    assert app.cfg == CoarseConfig() and app.controls.handles["cluster.eps_m"].value == 0.8


def test_frame_slider_and_play_pause(app, sim_scene):
    app.frame_slider.value = 0
    assert app.state.index == 0
    assert np.array_equal(app.handles["pc0"].points, open_scene(sim_scene).frame(0).points)
    app.state_for(1, app.cfg)  # computed beforehand: this test is about playback, not speed
    app.fps.value = 30.0
    app.toggle_play()
    deadline = time.time() + 60
    while app.state.index == 0 and time.time() < deadline:
        time.sleep(0.05)
    app.toggle_play()
    assert not app.playing and app.state.index != 0


def test_scene_without_ground_truth_or_poses(sim_scene, tmp_path):
    bare = tmp_path / "bare.h5"
    src = open_scene(sim_scene)
    with SceneWriter(bare) as w:
        for i in range(3):
            f = src.frame(i)
            w.add(dataclasses.replace(
                f, pose=None, flow=None, flow_valid=None, category=None, instance_id=None
            ))  # fmt: skip
    with ViewerApp(bare, frame=0, context=0, port=0) as a:
        assert "flow_gt" not in a.handles and "error" not in a.handles
        assert not a.toggles["flow_gt"].visible and not a.toggles["error"].visible
        assert "GT instance" not in a.colour_by.options
        assert "no ground truth" in a.status.content and "no poses" in a.status.content
        assert "estimated" in a.status.content
        assert np.array_equal(a.handles["pc0"].points, src.frame(0).points)
    assert not a._player.is_alive()


def test_cli_refuses_a_port_in_use(sim_scene):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        _one_line_error(run("view", sim_scene, "--port", port), f"127.0.0.1:{port}", "in use")


def test_a_host_beyond_loopback_warns_that_there_is_no_authentication(sim_scene):
    from workbench.ports import warn_if_exposed

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # loopback: no warning at all
        assert not warn_if_exposed("127.0.0.1") and not warn_if_exposed("localhost")
    with pytest.warns(UserWarning, match="no authentication"):
        assert warn_if_exposed("0.0.0.0")
    with socket.socket() as s:  # the warning comes first, then the refusal
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("0.0.0.0", 0))
        s.listen()
        port = s.getsockname()[1]
        res = run("view", sim_scene, "--host", "0.0.0.0", "--port", port)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 2, res.stderr
    assert (
        lines[0].startswith("semanticflow: warning: --host 0.0.0.0")
        and "authentication" in lines[0]
    )
    assert lines[1].startswith("semanticflow: error: 0.0.0.0:") and "in use" in lines[1]


def test_a_checkpoint_of_another_preset_is_one_line(sim_scene, tmp_path, capsys):
    # In-process (a subprocess would import torch again): main() prints the one line.
    args = ["view", str(sim_scene), "--checkpoint", str(CKPT), "--preset", "full", "--port", "0"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"semanticflow: error: {CKPT}: checkpoint is from preset 'tiny', not 'full'"]
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    assert main(["view", str(sim_scene), "--checkpoint", str(junk), "--port", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "junk.pt: not a readable checkpoint" in err[0]


def test_a_sidecar_is_shown_until_a_threshold_moves(sim_scene, tmp_path):
    scene = open_scene(sim_scene)
    cfg = dataclasses.replace(CoarseConfig(), cluster=ClusterConfig(eps_m=0.5))
    path = tmp_path / "scene.labels.h5"
    write_labels(path, scene, label_scene(scene, cfg), cfg)
    side = open_labels(path, scene)
    with ViewerApp(scene, labels=side, frame=FRAME, context=CONTEXT, port=0) as a:
        assert a.cfg == cfg  # the sliders start at the sidecar's own config
        assert a.controls.handles["cluster.eps_m"].value == 0.5
        assert "sidecar scene.labels.h5" in a.status.content
        stored = side.frame(FRAME).cluster
        assert np.array_equal(a.state.labels.cluster, stored)
        assert np.array_equal(a.handles["pc0"].colors, palette.instance_colours(stored))
        a.controls.handles["cluster.min_samples"].value = 9  # re-run on demand
        assert "computed on the fly" in a.status.content and a.cfg.cluster.min_samples == 9
        a.reset_button.value = True
        assert "sidecar" in a.status.content and np.array_equal(a.state.labels.cluster, stored)


def test_flow_arrows_show_motion_relative_to_the_static_world():
    # Ego moves 1 m forward: frame t's coordinates map into t+1's by x - 1.
    ego = np.eye(4)
    ego[0, 3] = -1.0
    pts = np.array([[5, 0, 0], [0, 5, 0], [0, 0, 1]], np.float32)
    flow = np.array([[-1, 0, 0], [-0.5, 0, 0], [-1, 0.01, 0]], np.float32)  # static, moving, 1 cm
    a = flow_arrows(pts, flow, ego, np.ones(3, bool), 0.05, 10, palette.GT_ARROW)
    assert a.total == 1
    np.testing.assert_allclose(a.segments, [[[0, 5, 0], [0.5, 5, 0]]], atol=1e-6)
    assert (a.colours == palette.GT_ARROW).all()
    assert list(subsample(np.ones(10, bool), 4)) == [0, 3, 6, 9]
    assert list(subsample(np.array([0, 1, 1, 0], bool), 4)) == [1, 2]


VARIED = REPO / "checkpoints" / "tiny_varied.pt"


def test_compare_flips_between_a_b_and_the_delta(sim_scene):
    a_setup, b_setup = load_setup(CKPT), load_setup(VARIED)
    with ViewerApp(sim_scene, a_setup, frame=FRAME, context=CONTEXT, port=0,
                   compare=b_setup) as app:  # fmt: skip
        scene = open_scene(sim_scene)
        pair, f0 = scene.pair(FRAME), scene.frame(FRAME)
        st_a = app.state
        ea = st_a.epe
        # B is run on A's pseudo-labels, as training would see them.
        from semanticflow_core.inspect import frame_state

        want_b = frame_state(FRAME, pair, st_a.labels, st_a.labels1, b_setup)
        eb = want_b.epe
        assert np.abs(eb - ea)[np.isfinite(ea)].max() > 0.05  # the two models differ
        app.colour_by.value = "EPE"
        assert np.array_equal(app.handles["pc0"].colors, palette.epe_colours(ea))
        assert "showing **A**" in app.ab_status.content
        app.show_model("B")
        assert np.array_equal(app.handles["pc0"].colors, palette.epe_colours(eb))
        assert "showing **B**" in app.ab_status.content
        i = int(np.nanargmax(np.abs(eb - ea)))
        values = app.pick(f0.points[i] + np.array([0, 0, 30.0]), [0, 0, -1])
        np.testing.assert_allclose(values["pred_flow"], want_b.prediction.flow[i], rtol=1e-6)
        app.show_model("B − A")
        delta = eb - ea
        cols = app.handles["pc0"].colors
        assert np.array_equal(cols, palette.diverging(delta, 0.25))
        better, worse = delta < -0.1, delta > 0.1
        assert better.any() or worse.any()
        assert (cols[better, 2] > cols[better, 0]).all() and (cols[worse, 0] > cols[worse, 2]).all()
        assert "B is better" in app.status.content
        app.colour_by.value = "instance"  # the delta colouring stays in B − A
        assert np.array_equal(app.handles["pc0"].colors, cols)
        values = app.pick(f0.points[i] + np.array([0, 0, 30.0]), [0, 0, -1])
        assert values["B − A"] == pytest.approx(float(delta[values["point"]]))
        app.show_model("A")
        assert np.array_equal(
            app.handles["pc0"].colors, palette.instance_colours(st_a.labels.cluster)
        )
        with pytest.raises(ValueError):
            app.show_model("C")


def test_compare_needs_model_a(sim_scene):
    _one_line_error(run("view", sim_scene, "--compare", VARIED, "--port", "0"), "needs model A")


def test_a_prediction_file_colours_by_track_and_a_click_shows_the_track(sim_scene, tmp_path):
    """view --pred: infer's file instead of a model; 'predicted track' colours each
    object as across frames, and the clicked point's panel names its track, the frames
    it spans and its mean speed (the file's track summaries)."""
    import json

    import h5py

    from workbench.viewer.pick import point_values

    pred = tmp_path / "p.h5"
    assert run("infer", sim_scene, "--checkpoint", CKPT, "--out", pred).returncode == 0
    with h5py.File(pred) as f:
        summary = {t["id"]: t for t in json.loads(f.attrs["tracks"])}
    a = ViewerApp(sim_scene, frame=FRAME, context=CONTEXT, port=0, predictions=pred)
    try:
        st = a.state
        assert st is not None and st.prediction is not None and st.prediction.track is not None
        assert "predicted track" in a.colour_by.options
        a.colour_by.value = "predicted track"
        np.testing.assert_array_equal(
            a.handles["pc0"].colors, palette.instance_colours(st.prediction.track)
        )
        i = int(np.flatnonzero(st.prediction.track > 0)[0])
        k = int(st.prediction.track[i])
        v = point_values(st, i, a.tracks)
        frames = summary[k]["frames"]
        assert v["pred_track"] == k
        assert v["track_frames"] == f"{frames[0]}–{frames[-1]} ({len(frames)} frames)"
        assert v["track_speed_mps"] == pytest.approx(summary[k]["mean_speed_mps"])
    finally:
        a.close()
    with pytest.raises(InputError, match="--checkpoint or --pred, not both"):
        ViewerApp(sim_scene, load_setup(CKPT), port=0, predictions=pred)
