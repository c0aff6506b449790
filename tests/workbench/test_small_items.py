"""Small fixes, each pinned: the tune map shows every class, the Review page tells a GUI
user what to do without ground truth (and finds SCENE.pred.h5 by itself), the viewers
refuse a missing file before torch loads, and review names the scene a predictions file
belongs to."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.labels_file import default_labels_path, write_labels
from semanticflow_core.coarse.pipeline import label_scene
from semanticflow_core.data import SceneWriter, open_scene
from tests.conftest import write_toy_scene
from tests.review_sample import sample4
from workbench.cli import main

REPO = Path(__file__).resolve().parents[2]
CKPT = REPO / "checkpoints" / "tiny.pt"


# --- the tune app's top-down map: the point budget spread over the classes -----------


def test_topdown_map_shows_every_class_of_a_frame_flooded_by_one():
    pytest.importorskip("plotly")
    from workbench.tune import figures
    from workbench.tune.compute import PSI_DYNAMIC, PSI_GROUND, PSI_NAMES, PSI_STATIC, TopDown

    rng = np.random.default_rng(0)
    classes = np.concatenate(
        [np.full(100_000, PSI_DYNAMIC), np.full(3_000, PSI_STATIC), np.full(2_000, PSI_GROUND)]
    ).astype(np.uint8)
    rng.shuffle(classes)
    xy = rng.uniform(-40, 40, (len(classes), 2)).astype(np.float32)
    counts = {k: int((classes == k).sum()) for k in PSI_NAMES}
    view = TopDown(xy, classes, dict(PSI_NAMES), counts, len(classes))
    fig = figures.topdown_figure(view)
    drawn = {t.name.split(" (")[0]: len(t.x) for t in fig.data}
    assert set(drawn) == set(PSI_NAMES.values())  # every class is a trace, in the legend
    assert all(n > 0 for n in drawn.values()), drawn
    assert sum(drawn.values()) <= figures.MAX_POINTS
    assert drawn["ψ static"] == 3_000 and drawn["ground"] == 2_000  # the small ones whole
    assert fig.layout.showlegend is True and all(t.showlegend is not False for t in fig.data)
    # the drawn points are the class's own
    for t in fig.data:
        k = next(k for k, v in PSI_NAMES.items() if t.name.startswith(v))
        pts = np.stack([np.asarray(t.x), np.asarray(t.y)], axis=1)
        assert np.isin(pts.view("f4,f4"), xy[classes == k].view("f4,f4")).all()


def test_balanced_sample_is_proportional_beyond_the_floor():
    from workbench.tune.figures import balanced_sample

    classes = np.repeat([0, 1, 2], [60_000, 30_000, 10])
    keep = balanced_sample(classes, 9_000)
    got = np.bincount(classes[keep], minlength=3)
    assert len(keep) <= 9_000 and got[2] == 10  # a rare class whole
    assert got[0] > got[1] > got[2] and abs(got[0] / got[1] - 1.5) < 0.3
    assert np.array_equal(keep, np.unique(keep))  # sorted, no repeats
    assert np.array_equal(balanced_sample(classes[:500], 9_000), np.arange(500))


# --- the Review page: no --pred for a GUI user; SCENE.pred.h5 found by name -------------


def _write_pred(scene_path: Path, out: Path, scene_name: str) -> Path:
    """What ``semanticflow infer`` writes (zero flow, every point label 0), recording
    ``scene_name`` as the scene it was made of."""
    attrs = {"kind": "semanticflow-predictions", "scene": scene_name}
    with open_scene(scene_path) as scene, SceneWriter(out, attrs=attrs) as w:
        for pair in scene.pairs():
            n = pair.frame0.num_points
            w.add_group(
                pair.frame0.timestamp_ns,
                {
                    "flow": np.zeros((n, 3), np.float32),
                    "label": np.zeros(n, np.int32),
                    "ego_motion": pair.ego_motion,
                },
            )
    return out


@pytest.fixture(scope="module")
def no_gt(tmp_path_factory):
    """The 4-frame sample without ground truth, its labels as the default sidecar."""
    scene, _ = sample4(tmp_path_factory)
    d = tmp_path_factory.mktemp("nogt")
    nogt = d / "nogt.h5"
    with open_scene(scene) as s, SceneWriter(nogt) as w:
        for i in range(len(s)):
            w.add(dataclasses.replace(s.frame(i), flow=None, flow_valid=None, category=None,
                                      instance_id=None))  # fmt: skip
    with open_scene(nogt) as s:  # its own labels (a copy of scene4's would be stale)
        write_labels(default_labels_path(nogt), s, list(label_scene(s, CoarseConfig())),
                     CoarseConfig())  # fmt: skip
    return nogt


def _review_app(scene):
    from workbench.tune.review_page import render

    render(scene)


def test_review_page_without_ground_truth_says_what_to_do_in_the_app(no_gt, monkeypatch):
    pytest.importorskip("streamlit")
    from streamlit.testing.v1 import AppTest

    from workbench.tune import review_page

    monkeypatch.setattr(review_page, "log_available", lambda: False)
    pred = no_gt.with_name("nogt.pred.h5")
    pred.unlink(missing_ok=True)
    at = AppTest.from_function(_review_app, args=(str(no_gt),), default_timeout=180).run()
    assert not at.exception
    (err,) = at.error
    assert "--pred" not in err.value
    assert "pick a predictions file in the sidebar" in err.value and "nogt.pred.h5" in err.value

    _write_pred(no_gt, pred, no_gt.name)  # SCENE.pred.h5 beside it: picked by itself
    at = AppTest.from_function(_review_app, args=(str(no_gt),), default_timeout=180).run()
    assert not at.exception and not at.error, [e.value for e in at.error]
    pick = at.selectbox(key=f"review_pred_pick_{no_gt}")
    assert pick.value == "nogt.pred.h5"
    assert pick.options[0] == "none" and pick.options[-1] == "another file…"
    assert any(f"predictions: {pred}" in c.value for c in at.caption)
    assert at.dataframe  # the ranking is there

    pick.set_value("another file…").run()  # a path typed in
    assert not at.exception
    at.text_input(key="review_pred").set_value(str(pred)).run()
    assert not at.exception and not at.error
    assert any(f"predictions: {pred}" in c.value for c in at.caption)
    at.selectbox(key=f"review_pred_pick_{no_gt}").set_value("none").run()
    assert "pick a predictions file in the sidebar" in at.error[0].value


# --- a missing input file: refused before torch, viser or streamlit is imported ---------


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["view", "/nope.h5"], "/nope.h5: no such file"),
        (["view", "{scene}", "--checkpoint", "/nope.pt"], "/nope.pt: no such checkpoint"),
        (["view", "{scene}", "--compare", "/nope.pt", "--checkpoint", "{ckpt}"], "/nope.pt"),
        (["view", "/"], "/: not a file"),
        (["tune", "--data", "/nope"], "/nope: no such folder"),
        (["infer", "/nope.h5", "--checkpoint", "{ckpt}", "--out", "{out}"], "no such file"),
        (["infer", "{scene}", "--checkpoint", "/nope.pt", "--out", "{out}"], "no such checkpoint"),
    ],
)
def test_a_missing_file_is_refused_before_the_heavy_imports(argv, needle, tmp_path):
    scene = REPO / "sample_logs" / "scene_000.h5"
    argv = [a.format(scene=scene, ckpt=CKPT, out=tmp_path / "p.h5") for a in argv]
    code = (
        "import sys\n"
        "from workbench.cli import main\n"
        f"rc = main({argv!r})\n"
        "heavy = [m for m in ('torch', 'viser', 'streamlit') if m in sys.modules]\n"
        "print(rc, heavy)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert res.stdout.strip() == "2 []", (res.stdout, res.stderr)
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("semanticflow: error: ") and needle in err[0], err
    assert not (tmp_path / "p.h5").exists()


# --- review names the scene a predictions file was made of -----------------------------


def _err(capsys, argv, *needles):
    assert main([str(a) for a in argv]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("semanticflow: error: "), lines
    for n in needles:
        assert n in lines[0], lines[0]


def test_review_refuses_the_predictions_of_another_scene(tmp_path_factory, capsys):
    scene, _ = sample4(tmp_path_factory)
    tmp = tmp_path_factory.mktemp("other")
    other = write_toy_scene(tmp / "other.h5", frames=3, n=50)
    theirs = _write_pred(other, tmp / "other.pred.h5", other.name)
    _err(capsys, ["review", scene, "--pred", theirs],
         f"{theirs} is the prediction of other.h5, not of {scene.name}")  # fmt: skip
    ours = _write_pred(scene, tmp / "ours.pred.h5", scene.name)
    _err(capsys, ["review", scene, "--pred", ours, "--compare", theirs],
         f"{theirs} is the prediction of other.h5, not of {scene.name}")  # fmt: skip
    # log reads predictions the same way
    rrd = tmp / "x.rrd"
    _err(capsys, ["log", scene, "--pred", theirs, "--frames", "0:1", "--save", rrd],
         f"{theirs} is the prediction of other.h5, not of {scene.name}")  # fmt: skip
    assert not rrd.exists()
    # a scene renamed since: its frames still fit, so it is reviewed
    renamed = _write_pred(scene, tmp / "renamed.pred.h5", "old_name.h5")
    assert main(["review", str(scene), "--pred", str(renamed)]) == 0
    assert f"predictions: {renamed}" in capsys.readouterr().out
