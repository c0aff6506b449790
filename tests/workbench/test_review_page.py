"""The Streamlit Review page, driven with AppTest on the 4-frame sample and its labels."""

import subprocess
from pathlib import Path

import pytest

pytest.importorskip("streamlit")
from streamlit.testing.v1 import AppTest  # noqa: E402

from semanticflow_core.coarse.labels_file import open_labels  # noqa: E402
from semanticflow_core.data import open_scene  # noqa: E402
from semanticflow_core.review.scene import ReviewInputs, review_scene  # noqa: E402
from tests.review_sample import sample4  # noqa: E402
from workbench.tune import review_page  # noqa: E402


def _app(scene):
    from workbench.tune.review_page import render

    render(scene)


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    scene, labels = sample4(tmp_path_factory)
    with open_scene(scene) as s:
        rep = review_scene(s, inputs=ReviewInputs(open_labels(labels, s)))
    return scene, labels, rep


def _page(scene) -> AppTest:
    at = AppTest.from_function(_app, args=(str(scene),), default_timeout=120)
    return at.run()


def test_page_ranks_and_drills_down(sample, monkeypatch):
    scene, labels, rep = sample
    monkeypatch.setattr(review_page, "log_available", lambda: False)
    at = _page(scene)
    assert not at.exception and not at.error
    assert at.text_input(key="review_labels").value == str(labels)  # the default sidecar
    table = at.dataframe[0].value
    assert list(table["reason"]) == [e.reason for e in rep.entries]
    assert list(table["severity"]) == [round(e.severity, 2) for e in rep.entries]
    top = rep.entries[0]
    assert top.reason in [m.value for m in at.markdown]
    code = at.code[0].value
    assert f"semanticflow log {scene} --frames {top.frame}:{top.frame + 1}" in code
    assert f"semanticflow view {scene} --frame {top.frame} --labels {labels}" in code
    assert any("`semanticflow log` is not in this install" in i.value for i in at.info)
    assert not at.button  # no recording button without the log command
    frames = at.dataframe[1].value
    assert list(frames["frame"]) == [f.frame for f in rep.frames]
    at.selectbox(key="review_entry").set_value(1).run()
    assert rep.entries[1].reason in [m.value for m in at.markdown]


def test_recording_button_runs_the_log_command(sample, monkeypatch):
    scene, labels, rep = sample
    calls = []

    def fake_run(cmd, **kw):  # writes what `semanticflow log --save OUT` would
        calls.append(cmd)
        Path(cmd[cmd.index("--save") + 1]).write_bytes(b"RRF2 recording")
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(review_page, "log_available", lambda: True)
    monkeypatch.setattr(review_page.subprocess, "run", fake_run)
    at = _page(scene)
    at.button(key="review_write_rrd").click().run()
    assert not at.exception and not at.error
    f = rep.entries[0].frame
    (cmd,) = calls
    assert cmd[2:] == [
        "workbench.cli", "log", str(scene), "--frames", f"{f}:{f + 1}", "--layers", "all",
        "--labels", str(labels), "--save", cmd[-1],
    ]  # fmt: skip
    assert Path(cmd[-1]).name == f"review_frame_{f}.rrd"
    assert at.get("download_button")  # the recording is offered for download


def test_page_shows_bad_input_without_crashing(sample, tmp_path):
    scene, labels, _ = sample
    at = _page(tmp_path / "none.h5")
    assert not at.exception and "no such file" in at.error[0].value
    junk = tmp_path / "junk.labels.h5"
    junk.write_bytes(b"junk" * 100)
    at = _page(scene)
    at.text_input(key="review_labels").set_value(str(junk)).run()
    assert not at.exception and "not a readable label file" in at.error[0].value
    at.text_input(key="review_labels").set_value(str(labels)).run()
    at.slider(key="review.epe_severe_m").set_value(0.1).run()
    assert not at.exception and "These thresholds make no sense" in at.error[0].value


def test_log_available_reads_the_cli(capsys):
    from workbench.cli import build_parser

    with pytest.raises(SystemExit) as e:  # --help exits 0 for a command, 2 for an unknown one
        build_parser().parse_args(["log", "--help"])
    capsys.readouterr()
    assert review_page.log_available() == (e.value.code == 0)


def _app_without_scene():
    from workbench.tune.review_page import render

    render()


def test_scene_comes_from_the_tune_apps_data_folder(sample, monkeypatch):
    scene, _, rep = sample
    monkeypatch.setenv("SEMANTICFLOW_TUNE_DATA", str(scene.parent))  # the app's --data
    monkeypatch.setattr(review_page, "log_available", lambda: False)
    at = AppTest.from_function(_app_without_scene, default_timeout=120).run()
    assert not at.exception
    if _tune_app_present():
        assert at.selectbox(key="review_scene").options == [scene.name]
    else:  # without the tune app: a path typed in
        at.text_input(key="review_path").set_value(str(scene)).run()
    assert list(at.dataframe[0].value["reason"]) == [e.reason for e in rep.entries]


def _tune_app_present() -> bool:
    import importlib.util

    return all(
        importlib.util.find_spec(m) is not None
        for m in ("workbench.tune.tune_page", "workbench.tune.compute")
    )
