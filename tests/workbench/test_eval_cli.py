"""semanticflow eval: known answers from ground-truth and ego-only predictions."""

import json

import numpy as np
import pytest

from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.eval.objects import dynamic_objects
from tests.workbench.test_cli import _one_line_error, run


def _write_pred(scene_path, out, flow_fn, label_fn):
    scene = open_scene(scene_path)
    with SceneWriter(out) as w:
        for pair in scene.pairs():
            w.add_group(
                pair.frame0.timestamp_ns,
                {"flow": flow_fn(pair), "label": label_fn(pair).astype(np.int32)},
            )
    return out


def test_perfect_predictions_score_perfectly(sim_scene, tmp_path):
    pred = _write_pred(sim_scene, tmp_path / "gt.h5", lambda p: p.frame0.flow, dynamic_objects)
    res = run("eval", pred, "--gt", sim_scene, "--json", tmp_path / "m.json")
    assert res.returncode == 0, res.stderr
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["flow"]["three_way"] == 0.0 and m["flow"]["dynamic_iou"] == 1.0
    assert m["flow"]["strict"] == 1.0
    for k in ("ap", "pq", "f1", "precision", "recall", "miou", "ri"):
        assert abs(m["seg"][k] - 1.0) < 1e-9, k
    assert "| BS | FS | FD | 3-way |" in res.stdout


def test_ego_only_predictions(sim_scene, tmp_path):
    pred = _write_pred(
        sim_scene,
        tmp_path / "ego.h5",
        lambda p: p.ego_flow(),
        lambda p: np.zeros(p.frame0.num_points),
    )
    res = run("eval", pred, "--gt", sim_scene, "--json", tmp_path / "m.json")
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["flow"]["bs"] < 1e-6 and m["flow"]["fs"] < 1e-6 and m["flow"]["fd"] > 0.2
    assert m["flow"]["dynamic_iou"] == 0.0
    assert m["seg"]["recall"] == 0.0 and m["seg"]["f1"] == 0.0
    assert res.returncode == 0


def test_eval_scores_the_instances_when_the_file_has_them(sim_scene, tmp_path):
    # label (argmax of the masks) all background, instance the true moving objects: the
    # segmentation is scored on instance, as infer writes it.
    scene = open_scene(sim_scene)
    with SceneWriter(tmp_path / "inst.h5") as w:
        for pair in scene.pairs():
            n = pair.frame0.num_points
            w.add_group(
                pair.frame0.timestamp_ns,
                {
                    "flow": pair.frame0.flow,
                    "label": np.zeros(n, np.int32),
                    "label_score": np.ones(n, np.float32),
                    "instance": dynamic_objects(pair).astype(np.int32),
                    "instance_score": np.ones(n, np.float32),
                },
            )
    res = run("eval", tmp_path / "inst.h5", "--gt", sim_scene, "--json", tmp_path / "m.json")
    assert res.returncode == 0, res.stderr
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["seg"]["pq"] == pytest.approx(1.0) and m["seg"]["recall"] == pytest.approx(1.0)


def test_eval_bad_input(sim_scene, tmp_path):
    _one_line_error(run("eval", tmp_path / "none.h5", "--gt", sim_scene), "no such file")
    scene = open_scene(sim_scene)
    with SceneWriter(tmp_path / "short.h5") as w:
        w.add_group(
            scene.timestamps[0],
            {"flow": np.zeros((5, 3), np.float32), "label": np.zeros(5, np.int32)},
        )
    _one_line_error(
        run("eval", tmp_path / "short.h5", "--gt", sim_scene),
        f"frame 0, t={scene.timestamps[0]}: prediction for 5 points",
    )


def test_export_av2_layout(av2_log, tmp_path):
    import zipfile

    import pyarrow.feather as feather

    from semanticflow_core.data.av2 import convert_av2

    scene_path = convert_av2(av2_log, tmp_path / "log.h5") and tmp_path / "log.h5"
    pred = _write_pred(
        scene_path,
        tmp_path / "pred.h5",
        lambda p: p.frame0.flow,
        lambda p: np.zeros(p.frame0.num_points),
    )
    out = tmp_path / "submission.zip"
    res = run("export", "av2", pred, "--scene", scene_path, "--out", out)
    assert res.returncode == 0, res.stderr
    scene = open_scene(scene_path)
    f0 = scene.frame(0)
    name = f"{av2_log.name}/{scene.timestamps[0]}.feather"
    with zipfile.ZipFile(out) as z:
        assert z.namelist() == [name]
        table = feather.read_table(z.open(name))
    assert table.column_names == ["flow_tx_m", "flow_ty_m", "flow_tz_m", "is_dynamic"]
    assert str(table.schema.field("flow_tx_m").type) == "halffloat"
    mask = (np.abs(f0.points[:, :2]) <= 50).all(axis=1) & ~f0.ground_mask
    assert table.num_rows == mask.sum()
    # Exported from the ground truth: AV2's own dynamic flags on the same points.
    assert (
        table.column("is_dynamic").to_numpy() == scene.pair(0).dynamic_mask(threshold_m=0.05)[mask]
    ).mean() > 0.999


def test_bench_runs_every_method_on_the_same_frames(sim_scene, tmp_path):
    res = run(
        "bench",
        "--data",
        sim_scene,
        "--methods",
        "ego,icpflow,coarse,dbscan,ward",
        "--max-pairs",
        "1",
        "--json",
        tmp_path / "b.json",
    )
    assert res.returncode == 0, res.stderr
    rows = {r["method"]: r for r in json.loads((tmp_path / "b.json").read_text())["rows"]}
    assert rows["ego"]["bs"] < 1e-6 and rows["ego"]["dynamic_iou"] == 0.0
    # ICP per cluster recovers part of the motion the ego flow misses.
    assert rows["icpflow"]["fd"] < rows["ego"]["fd"]
    assert rows["coarse"]["f1"] > rows["dbscan"]["f1"]  # dbscan also segments static things
    assert "Table 1: scene flow" in res.stdout and "Table 2: instance segmentation" in res.stdout
    _one_line_error(run("bench", "--data", sim_scene, "--methods", "magic"), "unknown: magic")
    _one_line_error(
        run("bench", "--data", sim_scene, "--methods", "semanticflow"), "needs --checkpoint"
    )


def test_bench_extra_rows_and_table3_mean_std(sim_scene, tmp_path):
    from pathlib import Path

    ckpt = Path(__file__).resolve().parents[2] / "checkpoints" / "tiny.pt"
    res = run(
        "bench",
        "--data",
        sim_scene,
        "--methods",
        "semanticflow,semanticflow_rigid,semanticflow_argmax",
        "--checkpoint",
        ckpt,
        "--extra",
        f"again={ckpt}",
        "--ablation",
        ckpt,
        ckpt,
        "--max-pairs",
        "1",
        "--json",
        tmp_path / "b.json",
    )
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / "b.json").read_text())
    rows = {r["method"]: r for r in doc["rows"] if "three_way" in r}
    seg = {r["method"]: r for r in doc["rows"] if "pq" in r}
    # The paper's argmax decoding is a segmentation row of its own, with no flow.
    assert "semanticflow_argmax" in seg and "semanticflow_argmax" not in rows
    assert {"semanticflow", "again"} <= set(seg)
    # The same checkpoint under another name scores the same (up to float32 summation
    # order across torch's threads: CI saw 7e-7 relative); refinement changes the flow.
    assert rows["again"]["three_way"] == pytest.approx(rows["semanticflow"]["three_way"], rel=1e-5)
    assert rows["semanticflow_rigid"]["three_way"] != rows["semanticflow"]["three_way"]
    # Two runs of one preset give one Table 3 row: their mean, and a zero spread.
    line = next(x for x in res.stdout.splitlines() if x.startswith("| tiny | 2 |"))
    assert f"{rows['semanticflow']['three_way']:.4f} ± 0.0000" in line
    _one_line_error(
        run("bench", "--data", sim_scene, "--extra", "nameless"), "expected NAME=CHECKPOINT"
    )
