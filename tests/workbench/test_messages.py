"""What a new user mistypes gets a one-line error that says what the file is, before any
work is done (issue 14's list of misleading messages)."""

from pathlib import Path

import pytest

from workbench.cli import main

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "checkpoints" / "tiny.pt"


def _one_line(capsys, *needles):
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("semanticflow: error: "), lines
    for n in needles:
        assert n in lines[0], lines[0]


def test_a_folder_as_checkpoint_says_it_is_a_folder_and_points_at_best_pt(
    sim_scene, tmp_path, capsys
):
    run = tmp_path / "run"
    run.mkdir()
    args = ["infer", str(sim_scene), "--checkpoint", str(run), "--out", str(tmp_path / "p.h5")]
    assert main(args) == 2
    _one_line(capsys, "a folder, not a checkpoint file")
    (run / "best.pt").write_bytes(b"")
    assert main(args) == 2
    _one_line(capsys, "best.pt is in it")


def test_an_unknown_preset_names_the_presets(sim_scene, tmp_path, capsys):
    args = ["infer", str(sim_scene), "--checkpoint", str(SHIPPED), "--preset", "bogus"]
    assert main([*args, "--out", str(tmp_path / "p.h5")]) == 2
    _one_line(capsys, "unknown preset 'bogus'", "tiny_sup")


@pytest.mark.parametrize(
    "argv",
    [
        ["plot", "{scene}", "--frame", "0", "--out", "{dir}"],
        ["infer", "{scene}", "--checkpoint", str(SHIPPED), "--out", "{dir}"],
        ["eval", "{scene}", "--gt", "{scene}", "--json", "{dir}"],
        ["export-checkpoint", str(SHIPPED), "{dir}"],
    ],
    ids=["plot", "infer", "eval", "export-checkpoint"],
)
def test_an_output_that_is_a_folder_is_refused_before_any_work(
    argv, sim_scene, tmp_path, capsys, monkeypatch
):
    out = tmp_path / "existing"
    out.mkdir()
    # the handler must not even start: a computation that runs would fail this test
    monkeypatch.setattr("workbench.cli.data.plot", lambda a: pytest.fail("plotted"))
    argv = [a.format(scene=sim_scene, dir=out) for a in argv]
    assert main(argv) == 2
    _one_line(capsys, str(out), "is a folder; give a file name")
    assert list(out.iterdir()) == []


def test_an_output_under_a_file_is_refused(sim_scene, tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("x")
    out = tmp_path / "notes.txt" / "p.png"
    assert main(["plot", str(sim_scene), "--frame", "0", "--out", str(out)]) == 2
    _one_line(capsys, "notes.txt is a file, not a folder")


def test_label_files_and_scenes_are_told_apart(sim_scene, tmp_path, capsys):
    folder = tmp_path / "labels"
    folder.mkdir()
    for labels, says in [
        (folder, "a folder, not a label file"),
        (tmp_path / "none.labels.h5", "no such label file"),
        (sim_scene, "a scene, not a label file"),
    ]:
        argv = ["view", str(sim_scene), "--labels", str(labels), "--port", "0"]
        assert main(argv) == 2
        _one_line(capsys, str(labels), says)
