"""One answer per question: on a real KITTI frame with poses, ``log --checkpoint`` (the
model run on the fly) and ``infer`` then ``log --pred`` (the model's file) give the model
the same ego motion, the poses', and so the same harm scores. The on-the-fly route once fed
it the coarse stage's ICP instead, and scored 25-33x worse on harm."""

from __future__ import annotations

from pathlib import Path

import pytest

from semanticflow_core.data.kitti import convert_kitti
from tests.conftest import kitti_first_sweeps
from workbench.cli import main
from workbench.rerun_log import entities as E
from workbench.rerun_log.readback import read_recording

CKPT = Path(__file__).resolve().parents[2] / "checkpoints" / "tiny.pt"
HARM = (
    "harm/median", "harm/p90", "harm/share/above_0.1", "harm/share/static_moved_0.1",
    "harm/static_instances",
)  # fmt: skip


def _harm(rec, frame: int) -> dict[str, float]:
    return {k: float(rec.one(E.metric(k), frame=frame).array("Scalars:scalars")[0]) for k in HARM}


@pytest.mark.skipif(not CKPT.exists(), reason="no shipped checkpoints/tiny.pt")
def test_log_checkpoint_and_infer_then_log_pred_agree_on_a_real_frame(kitti_seq, tmp_path, capsys):
    scene = tmp_path / "k.h5"
    convert_kitti(kitti_first_sweeps(kitti_seq, tmp_path / "k"), scene)
    labels, pred = tmp_path / "k.labels.h5", tmp_path / "k.pred.h5"
    assert main(["label", str(scene), "--out", str(labels)]) == 0
    assert main(["infer", str(scene), "--checkpoint", str(CKPT), "--out", str(pred)]) == 0
    common = ["log", str(scene), "--frames", "1", "--labels", str(labels)]
    from_file, on_the_fly = tmp_path / "pred.rrd", tmp_path / "ckpt.rrd"
    assert main([*common, "--pred", str(pred), "--save", str(from_file)]) == 0
    assert main([*common, "--checkpoint", str(CKPT), "--save", str(on_the_fly)]) == 0
    assert f"1 frame of {scene.name}" in capsys.readouterr().out  # not "1 frames"
    a, b = _harm(read_recording(from_file), 1), _harm(read_recording(on_the_fly), 1)
    assert a["harm/median"] < 0.005  # the model keeps KITTI's background still
    for key in HARM:
        assert b[key] == pytest.approx(a[key], rel=1e-4, abs=1e-6), key
    doc = str(read_recording(on_the_fly).one(E.DOC, frame=1).components["TextDocument:text"])
    assert "ego motion: the scene" in doc  # the document says which
