"""The Streamlit tuning app (``semanticflow tune``): widgets from the config metadata,
metrics equal to the QualityReport, bad thresholds, saving, and one headless-browser run."""

from __future__ import annotations

import dataclasses
import shutil
import socket
import sys
from pathlib import Path

import pytest

from semanticflow_core.coarse.config import PRESETS, CoarseConfig
from semanticflow_core.coarse.report import QualityReport
from semanticflow_core.coarse.window import label_frames
from semanticflow_core.config import field_choices
from semanticflow_core.data import SceneWriter, open_scene
from workbench.cli import main
from workbench.cli.common import coarse_config
from workbench.tune import compute, controls

pytest.importorskip("streamlit")
pytest.importorskip("plotly")
from streamlit.testing.v1 import AppTest  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
APP = REPO / "workbench" / "tune" / "app.py"


@pytest.fixture(scope="module")
def data_dir(sim_scene, tmp_path_factory) -> Path:
    """A folder holding only the 4-frame simulated scene (and a sidecar the app must skip)."""
    d = tmp_path_factory.mktemp("tune_data")
    shutil.copy(sim_scene, d / "scene.h5")
    (d / "scene.labels.h5").write_bytes(b"not a scene")
    return d


def _app(monkeypatch, data: Path) -> AppTest:
    monkeypatch.setenv("SEMANTICFLOW_TUNE_DATA", str(data))
    at = AppTest.from_file(str(APP), default_timeout=120)
    at.run()
    assert not at.exception, at.exception
    return at


def _widget(at: AppTest, key: str):
    for kind in ("slider", "number_input", "checkbox", "selectbox"):
        found = [w for w in getattr(at, kind) if w.key == key]
        if found:
            return found[0]
    raise AssertionError(f"no widget {key}")


def _direct_summary(scene_path: Path, cfg: CoarseConfig) -> dict:
    """Frames 0..3 with one context frame, scored the way `label --report` scores."""
    rep = QualityReport()
    with open_scene(scene_path) as scene:
        for i, lab in label_frames(scene, 0, 4, cfg, context=1):
            if i + 1 < len(scene):
                rep.add(scene.pair(i), lab, 50)
    return rep.summary()


def test_sweep_values_lie_on_the_step_grid():
    ctrls = {c.key: c for c in controls.controls()}
    # eps > 0 (open bound): from one step in; linspace 0.05..5 snapped to 0.05 steps.
    assert controls.sweep_values(ctrls["cluster.eps_m"], 5) == [0.05, 1.3, 2.55, 3.75, 5.0]
    assert controls.sweep_values(ctrls["dynamic.d_p"], 9) == [0, 1, 2, 3, 4, 5]
    assert controls.sweep_values(ctrls["cluster.min_cluster_points"], 2) == [1, 10000]


def test_widgets_carry_the_config_bounds_and_metrics_equal_the_report(
    monkeypatch, data_dir, sim_scene
):
    at = _app(monkeypatch, data_dir)
    assert [o for o in at.selectbox(key="tune_scene").options] == ["scene.h5"]
    keys = set()
    for section in controls.SECTIONS:
        sub = type(getattr(CoarseConfig(), section))
        for f in dataclasses.fields(sub):
            key = f"{section}.{f.name}"
            w = _widget(at, key)
            keys.add(key)
            assert w.help == f.metadata["doc"], key
            assert w.value == f.default, key
            opts = field_choices(sub, f.name)
            if opts:
                assert list(w.options) == list(opts), key
            elif f.metadata.get("lo") is not None:
                m = f.metadata
                # an open lower bound is not a valid value: the widget starts a step in
                lo = m["lo"] + m["step"] if m["lo_open"] else m["lo"]
                assert (w.min, w.max) == pytest.approx((lo, m["hi"])), key
                assert w.step == (m["step"] or 1), key
    assert {"dynamic.resolution_m", "dynamic.d_s", "dynamic.d_p", "dynamic.ratio_tau",
            "dynamic.combine", "dynamic.vote_ratio", "cluster.eps_m", "cluster.min_samples",
            "cluster.min_cluster_points", "cluster.z_scale", "cluster.consensus",
            "ego.voxel_m", "ego.max_corr_m"} <= keys  # fmt: skip
    assert _widget(at, "cluster.min_cluster_points").type == "number_input"  # 10000 steps

    want = _direct_summary(sim_scene, CoarseConfig())
    got = at.session_state["tune_summary"]
    assert got["frames"] == want["frames"] == 3
    for k, v in want.items():  # ICP is multithreaded: the last bits of ego errors wobble
        assert got[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    shown = {m.label: m.value for m in at.metric}
    for k, (label, digits, _) in compute.METRICS.items():
        assert shown[label] == f"{want[k]:.{digits}f}", label
    assert len(at.get("plotly_chart")) == 1  # the error map

    # A stricter ratio test flags fewer points: ψ recall falls, and the delta says so.
    at.slider(key="dynamic.ratio_tau").set_value(0.3).run()
    assert not at.exception
    recall = next(m for m in at.metric if m.label == "ψ recall")
    assert float(recall.value) < want["psi_recall"] - 0.1
    assert recall.delta.startswith("-")


def test_nonsense_thresholds_show_an_error_and_save_nothing(monkeypatch, data_dir, tmp_path):
    at = _app(monkeypatch, data_dir)
    keep = tmp_path / "saved.json"
    keep.write_text("keep me\n")
    at.slider(key="dynamic.min_range_m").set_value(50.0)
    at.slider(key="dynamic.max_range_m").set_value(10.0).run()
    assert not at.exception
    assert any("min_range_m must be below max_range_m" in e.value for e in at.error)
    assert not at.metric
    at.text_input(key="tune_save_path").set_value(str(keep))
    at.button(key="tune_save").click().run()
    assert any(e.value.startswith("not saved: DynamicConfig") for e in at.error)
    assert keep.read_text() == "keep me\n"


def test_saved_config_round_trips_through_label_and_load(monkeypatch, data_dir, tmp_path):
    at = _app(monkeypatch, data_dir)
    at.selectbox(key="tune_preset").set_value("seflow")
    at.button(key="tune_apply").click().run()
    assert _widget(at, "dynamic.combine").value == "dufomap"
    assert _widget(at, "cluster.consensus").value is False
    saved = tmp_path / "saved.json"
    at.slider(key="dynamic.ratio_tau").set_value(0.05)
    at.text_input(key="tune_save_path").set_value(str(saved))
    at.button(key="tune_save").click().run()
    assert not at.exception and any(str(saved) in s.value for s in at.success)
    seflow = PRESETS["seflow"]
    want = dataclasses.replace(seflow, dynamic=dataclasses.replace(seflow.dynamic, ratio_tau=0.05))
    # `semanticflow label --config saved.json` reads it with this function.
    assert coarse_config(saved) == want

    fresh = _app(monkeypatch, data_dir)
    fresh.text_input(key="tune_load_path").set_value(str(saved))
    fresh.button(key="tune_load").click().run()
    assert not fresh.exception
    assert _widget(fresh, "dynamic.ratio_tau").value == 0.05
    assert _widget(fresh, "cluster.method").value == "hdbscan"
    fresh.text_input(key="tune_load_path").set_value(str(tmp_path / "nope.json"))
    fresh.button(key="tune_load").click().run()
    assert any("nope.json: no such file" in e.value for e in fresh.error)


def test_sweep_of_a_cluster_threshold(monkeypatch, data_dir):
    at = _app(monkeypatch, data_dir)
    at.selectbox(key="sw_key").set_value("cluster.min_cluster_points")
    at.slider(key="sw_n").set_value(2)
    at.button(key="sw_run").click().run()
    assert not at.exception
    points = at.session_state["tune_sweep_points"]
    assert [p[0] for p in points] == [1, 10000]
    lo, hi = points[0][1], points[1][1]
    assert lo["cluster_f1"] > 0.5 and hi["cluster_f1"] == 0.0  # no cluster has 10000 points
    assert lo["psi_iou"] == hi["psi_iou"]  # clusters do not feed ψ (the vote has its own)
    assert len(at.get("plotly_chart")) == 2


def _stripped_scene(
    src: Path, dst: Path, keep_gt: bool = True, keep_pose: bool = True, frames: int = 2
) -> Path:
    with open_scene(src) as scene, SceneWriter(dst) as w:
        for i in range(frames):
            f = scene.frame(i)
            if not keep_gt:
                f = dataclasses.replace(f, flow=None, flow_valid=None, category=None,
                                        instance_id=None)  # fmt: skip
            if not keep_pose:
                f = dataclasses.replace(f, pose=None)
            w.add(f)
    return dst


@pytest.mark.parametrize(
    ("keep_gt", "keep_pose", "says"),
    [
        (False, True, "quality needs ground truth"),
        (True, False, "the ego-motion error is unavailable"),
    ],
)
def test_scene_without_ground_truth_or_poses(
    monkeypatch, sim_scene, tmp_path, keep_gt, keep_pose, says
):
    _stripped_scene(sim_scene, tmp_path / "s.h5", keep_gt, keep_pose)
    at = _app(monkeypatch, tmp_path)
    assert not at.error
    assert at.session_state["tune_summary"] is None
    assert any("only the label statistics" in w.value for w in at.warning)
    assert any(says in i.value for i in at.info)
    if not keep_pose:
        assert any("no poses" in i.value for i in at.info)
    assert len(at.dataframe) == 1 and len(at.dataframe[0].value) == 2  # frames 0..1
    assert len(at.get("plotly_chart")) == 1  # ψ itself, without the confusion


def test_an_unreadable_scene_shows_its_error(monkeypatch, tmp_path):
    (tmp_path / "junk.h5").write_bytes(b"garbage" * 100)
    at = _app(monkeypatch, tmp_path)
    (err,) = at.sidebar.error
    assert err.value.startswith(f"{tmp_path / 'junk.h5'}: not a readable HDF5 file")
    assert not at.metric


def _one_line(capsys, *needles):
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("semanticflow: error: "), lines
    for n in needles:
        assert n in lines[0]


def test_cli_refuses_a_busy_port_and_a_folder_without_scenes(capsys, tmp_path, data_dir):
    assert main(["tune", "--data", str(tmp_path / "missing")]) == 2
    _one_line(capsys, "missing", "no such folder")
    (tmp_path / "only.labels.h5").write_bytes(b"x")
    assert main(["tune", "--data", str(tmp_path)]) == 2
    _one_line(capsys, "no scene files")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["tune", "--data", str(data_dir), "--port", str(port)]) == 2
    note, error = capsys.readouterr().err.strip().splitlines()  # the folder's sidecar, noted
    assert note == "semanticflow: note: skipped 1 label sidecar, not scenes (scene.labels.h5)"
    assert error.startswith("semanticflow: error: ") and f"127.0.0.1:{port}" in error
    assert "in use" in error


def test_cli_runs_streamlit_headless_without_a_display(monkeypatch, tmp_path):
    from workbench.cli.tune import APP as app
    from workbench.cli.tune import streamlit_command

    monkeypatch.delenv("DISPLAY", raising=False)
    cmd = streamlit_command(tmp_path, "0.0.0.0", 8600)
    assert cmd[:5] == [sys.executable, "-m", "streamlit", "run", str(app)]
    flags = dict(zip(cmd[5:-3:2], cmd[6:-3:2], strict=True))
    assert flags["--server.headless"] == "true"
    assert (flags["--server.address"], flags["--server.port"]) == ("0.0.0.0", "8600")
    assert cmd[-3:] == ["--", "--data", str(tmp_path)]
    monkeypatch.setenv("DISPLAY", ":0")  # a desktop: let streamlit open the browser
    cmd = streamlit_command(tmp_path, "127.0.0.1", 8600)
    assert cmd[cmd.index("--server.headless") + 1] == "false"
