"""A dataset folder as users keep it: label sidecars, predictions and a broken file beside
the scenes. Every command that takes a folder skips the project's own files with one
note, goes on past the broken file with its one error line, and exits 2 at the end; labels
go stale when the scene's content changes; ``--out`` an existing folder is refused first."""

import json
import shutil

import h5py
import numpy as np
import pytest

from tests.workbench.test_cli import _one_line_error, run
from tests.workbench.test_train_cli import CONFIG
from workbench.cli import main


@pytest.fixture
def dataset(sim_scene, tmp_path):
    """scene.h5 beside a prediction file, a text-named prediction and a truncated scene."""
    d = tmp_path / "data"
    d.mkdir()
    scene = shutil.copy(sim_scene, d / "scene.h5")
    with h5py.File(d / "scene.pred.h5", "w") as f:  # as `infer` writes it
        f.attrs["kind"] = "semanticflow-predictions"
        f.create_group("0")
    (d / "broken.h5").write_bytes(sim_scene.read_bytes()[:4096])  # a copy cut short
    return d, scene


def _lines(text: str, word: str) -> list[str]:
    return [ln for ln in text.splitlines() if word in ln]


def _check_stderr(res, d):
    assert "Traceback" not in res.stderr
    assert _lines(res.stderr, "note:") == [
        "semanticflow: note: skipped 1 prediction file, not scenes (scene.pred.h5)"
    ]
    errors = _lines(res.stderr, "error:")
    assert len(errors) == 1 and f"{d / 'broken.h5'}: not a readable HDF5 file" in errors[0]


def test_label_goes_on_past_a_broken_member(dataset):
    d, scene = dataset
    res = run("label", d)
    assert res.returncode == 2
    _check_stderr(res, d)
    assert f"labelled: {d / 'scene.labels.h5'}" in res.stdout
    assert not (d / "broken.labels.h5").exists() and not (d / "scene.pred.labels.h5").exists()
    # a second run over the glob that now matches the sidecar: skipped, up to date
    res = run("label", *sorted(d.glob("*.h5")))
    assert res.returncode == 2
    assert "skipped 1 label sidecar, 1 prediction file, not scenes" in res.stderr
    assert f"up to date: {d / 'scene.labels.h5'}" in res.stdout


def test_bench_goes_on_past_a_broken_member(dataset):
    d, _ = dataset
    res = run("bench", "--data", d, "--methods", "ego", "--max-pairs", "1")
    assert res.returncode == 2
    _check_stderr(res, d)
    assert "| ego |" in res.stdout  # the scene that reads was scored


def test_train_goes_on_past_a_broken_member(dataset, tmp_path):
    d, _ = dataset
    (tmp_path / "cfg.json").write_text(json.dumps({**CONFIG, "steps": 1}))
    out = tmp_path / "run"
    res = run("train", "--data", d, "--config", tmp_path / "cfg.json", "--out", out)
    assert res.returncode == 2
    _check_stderr(res, d)
    assert (out / "last.pt").is_file()
    assert "run " in res.stdout and "1 steps" in res.stdout


def test_one_point_moved_makes_the_labels_stale(sim_scene, tmp_path, capsys):
    scene = shutil.copy(sim_scene, tmp_path / "scene.h5")
    labels = tmp_path / "scene.labels.h5"
    assert main(["label", str(scene)]) == 0
    assert main(["label", str(scene)]) == 0
    assert f"up to date: {labels}" in capsys.readouterr().out
    with h5py.File(scene, "r+") as f:
        g = f[sorted(f, key=int)[2]]
        pts = g["lidar"][()]
        pts[17] += np.float32(0.5)  # one point of frame 2, half a metre
        g["lidar"][...] = pts
    before = labels.read_bytes()
    assert main(["label", str(scene)]) == 0
    out = capsys.readouterr().out
    assert f"stale: {labels}" in out and f"labelled: {labels}" in out
    assert labels.read_bytes() != before  # its fingerprint at least is the new scene's
    assert main(["label", str(scene)]) == 0
    assert f"up to date: {labels}" in capsys.readouterr().out


def test_a_stale_sidecar_is_named_by_the_viewers(sim_scene, tmp_path, capsys):
    scene = shutil.copy(sim_scene, tmp_path / "scene.h5")
    assert main(["label", str(scene)]) == 0
    with h5py.File(scene, "r+") as f:
        g = f[sorted(f, key=int)[0]]
        pose = g["pose"][()]
        pose[0, 3] += 0.5
        g["pose"][...] = pose
    capsys.readouterr()
    rrd = tmp_path / "x.rrd"
    labels = str(tmp_path / "scene.labels.h5")
    argv = ["log", str(scene), "--labels", labels, "--frames", "0:1", "--save", str(rrd)]
    assert main(argv) == 0
    warned = _lines(capsys.readouterr().err, "stale:")
    assert len(warned) == 1 and "scene.h5 changed since these labels were made" in warned[0]


def test_label_out_an_existing_folder_is_refused_before_any_work(sim_scene, tmp_path, monkeypatch):
    monkeypatch.setattr(
        "semanticflow_core.coarse.pipeline.label_scene",
        lambda *a, **k: pytest.fail("labelled before refusing"),
    )
    folder = tmp_path / "out"
    folder.mkdir()
    res_code = main(["label", str(sim_scene), "--out", str(folder)])
    assert res_code == 2
    assert list(folder.iterdir()) == []


def test_label_out_an_existing_folder_is_one_line(sim_scene, tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    _one_line_error(run("label", sim_scene, "--out", folder), str(folder), "is a folder")
    (tmp_path / "f.txt").write_text("x")
    two = tmp_path / "two"
    two.mkdir()
    shutil.copy(sim_scene, two / "a.h5")
    shutil.copy(sim_scene, two / "b.h5")
    _one_line_error(
        run("label", two, "--out", tmp_path / "f.txt"), "f.txt", "--out must be a folder"
    )
