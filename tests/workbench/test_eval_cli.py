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
    # With flow labels the pooled harm follows the metrics: ego flow adds none.
    harm = m["harm"]["pooled"]
    assert harm["pairs"] == open_scene(sim_scene).num_pairs and harm["points"] > 0
    assert harm["above"]["0.05"]["points"] == 0 and harm["median_m"] < 1e-5
    assert harm["static"] is None  # no label sidecar beside the scene
    assert res.stdout.index("| BS | FS |") < res.stdout.index("harm (3 pairs; it needs no flow")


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
    # Table 1b, per class: the ego flow predicts no motion, normalised dynamic EPE 1 exactly
    ego_b = rows["ego"]["bucketed"]
    assert ego_b["CAR"] == pytest.approx(1.0) and ego_b["MEAN"] == pytest.approx(1.0)
    assert rows["icpflow"]["bucketed"]["CAR"] < 1.0
    table1b = res.stdout.split("Table 1b")[1].split("Table 2")[0]
    head = "| method | BACKGROUND | CAR | OTHER_VEHICLES | PEDESTRIAN | WHEELED_VRU | MEAN |"
    assert head in table1b
    assert "| ego | n/a | 1.000 |" in table1b
    _one_line_error(run("bench", "--data", sim_scene, "--methods", "magic"), "unknown: magic")
    _one_line_error(
        run("bench", "--data", sim_scene, "--methods", "semanticflow"), "needs --checkpoint"
    )


def test_bench_without_flow_labels_says_so_and_points_to_eval(sim_scene, tmp_path):
    """It once printed tables of nan and exited 0."""
    from tests.conftest import strip_flow_labels

    bare = strip_flow_labels(sim_scene, tmp_path / "bare.h5")
    res = run("bench", "--data", bare, "--methods", "ego,icpflow")
    _one_line_error(res, "no pair has flow labels")
    assert res.returncode == 2 and "semanticflow eval" in res.stderr
    assert "nan" not in res.stdout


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


# The harm report's scene: one pair, the ego moving 1 m along x (F_ego = (-1, 0, 0)), four
# ground points at z = 0 and ten non-ground points 1 m up at x = 2..11, y = 1 (horizontal
# range 2.2 to 11.05 m: eight in the 0-10 m band, two in 10-20 m). The prediction adds
# |d| to F_ego: 0.19, 0.21, 0.16, 0.04 on points 0-3 (predicted instance 5, mean 0.15),
# 0.01, 0.02, 0.03, 0.01, 0.02, 0.03 on the rest.
HARM_D = [0.19, 0.21, 0.16, 0.04, 0.01, 0.02, 0.03, 0.01, 0.02, 0.03]


def _harm_scene(tmp_path, poses=True):
    from semanticflow_core.data import Frame

    ng = np.column_stack([np.arange(2.0, 12.0), np.ones(10), np.ones(10)])
    ground = np.array([[1.0, 0, 0], [0, 2, 0], [-3, 0, 0], [0, -4, 0]])
    pts = np.vstack([ng, ground]).astype(np.float32)
    gmask = np.r_[np.zeros(10, bool), np.ones(4, bool)]
    move = np.eye(4)
    move[0, 3] = 1.0
    path = tmp_path / ("harm.h5" if poses else "bare.h5")
    with SceneWriter(path) as w:
        for k, pose in enumerate((np.eye(4), move)):
            kw = {"pose": pose} if poses else {}
            w.add(Frame(points=pts, timestamp_ns=k * 100_000_000, ground_mask=gmask, **kw))
    flow = np.tile([-1.0, 0, 0], (14, 1))
    flow[:10, 2] += HARM_D  # straight up: |d| is the added z
    instance = np.r_[np.full(4, 5), np.zeros(10, int)].astype(np.int32)
    with SceneWriter(tmp_path / "pred.h5") as w:
        w.add_group(0, {"flow": flow.astype(np.float32), "label": instance, "instance": instance})
    return path, tmp_path / "pred.h5"


def test_eval_without_flow_labels_prints_the_harm_report(tmp_path):
    from semanticflow_core.coarse.config import CoarseConfig
    from semanticflow_core.coarse.labels_file import default_labels_path, write_labels
    from semanticflow_core.coarse.pipeline import FrameLabels

    scene, pred = _harm_scene(tmp_path)
    res = run("eval", pred, "--gt", scene, "--json", tmp_path / "m.json")
    assert res.returncode == 0, res.stderr
    assert "harm (1 pair; it needs no flow labels)" in res.stdout
    assert "no label sidecar" in res.stdout and "BS" not in res.stdout
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["frames"] == 0
    h = m["harm"]["pooled"]
    assert h["points"] == 10  # the ground points are left out
    # sorted |d|: .01 .01 .02 .02 .03 .03 .04 .16 .19 .21
    assert h["median_m"] == pytest.approx(0.03, abs=1e-5)
    assert h["high_m"] == pytest.approx(0.192, abs=1e-5)  # p90: .19 + 0.1 * (.21 - .19)
    shares = {t: h["above"][t]["share"] for t in ("0.05", "0.1", "0.2")}
    assert shares == {"0.05": 0.3, "0.1": 0.3, "0.2": 0.1}
    assert h["static"] is None and h["range_bands"] is None and h["instances"] is None
    assert "| all | 10 | 0.0300 | 0.1920 | 0.3000 | 0.3000 | 0.1000 | n/a | n/a | n/a |" in (
        res.stdout
    )

    # The label sidecar beside the scene (ψ: every point static) is found by its name.
    with open_scene(scene) as s:
        labels = [
            FrameLabels(
                ts,
                np.zeros(14, bool),
                np.zeros(14, np.uint8),
                *[np.zeros(14, np.int32)] * 2,
                ego_motion=None,
            )  # fmt: skip
            for ts in s.timestamps
        ]
        write_labels(default_labels_path(scene), s, labels, CoarseConfig())
    res = run("eval", pred, "--gt", scene, "--json", tmp_path / "m.json")
    assert res.returncode == 0, res.stderr
    h = json.loads((tmp_path / "m.json").read_text())["harm"]["pooled"]
    assert h["static"] == {"band": "all", "points": 10, "harmed": 3, "share": 0.3}
    assert [(b["band"], b["points"], b["harmed"]) for b in h["range_bands"]] == [
        ("0-10 m", 8, 3), ("10-20 m", 2, 0), ("20-35 m", 0, 0), ("35+ m", 0, 0)
    ]  # fmt: skip
    assert [b["points"] for b in h["height_bands"]] == [0, 10, 0, 0]  # all 1 m up
    (inst,) = h["instances"]
    assert (inst["pair"], inst["instance"], inst["points"], inst["static_share"]) == (0, 5, 4, 1)
    assert inst["mean_deviation_m"] == pytest.approx(0.15, abs=1e-5)
    assert "| range 0-10 m | 8 | 3 | 0.3750 |" in res.stdout
    assert "| 0 | 5 | 4 | 1.000 | 0.1500 |" in res.stdout


def test_eval_scene_without_poses_or_flow_labels_is_one_line_error(tmp_path):
    scene, pred = _harm_scene(tmp_path, poses=False)
    _one_line_error(
        run("eval", pred, "--gt", scene), "bare.h5", "neither flow ground truth nor poses"
    )


def test_eval_without_flow_labels_prints_the_motion_score(sim_scene, tmp_path):
    """A prediction that gives every mover the ego flow: eval's motion section finds the
    movers' rigid fits and reports their points left short, worst first."""
    import h5py

    from tests.conftest import strip_flow_labels

    bare = strip_flow_labels(sim_scene, tmp_path / "bare.h5")
    assert run("label", bare).returncode == 0
    pred = tmp_path / "pred.h5"
    with open_scene(sim_scene) as s, h5py.File(pred, "w") as f:
        for pair in s.pairs():
            g = f.create_group(str(pair.frame0.timestamp_ns))
            g.create_dataset("flow", data=pair.ego_flow().astype(np.float32))
            g.create_dataset("label", data=dynamic_objects(pair))
    res = run("eval", pred, "--gt", bare, "--json", tmp_path / "m.json")
    assert res.returncode == 0, res.stderr
    assert "motion (3 pairs; it needs no flow labels)" in res.stdout
    assert "worst objects (most points left short)" in res.stdout
    m = json.loads((tmp_path / "m.json").read_text())["motion"]["pooled"]
    assert m["pairs"] == 3 and m["short"] > 0.5 * m["points"] > 0
    worst = m["worst"][0]
    assert worst["fitted_motion_m"] > 0.3 and worst["predicted_motion_m"] < 1e-3


def test_harm_and_motion_read_each_sidecar_frame_once():
    """eval asks for frame i as t (harm, motion) and as t+1 (motion of pair i-1): the
    shared reader reads each frame of the sidecar once."""
    from workbench.cli.harm_table import sidecar_frames

    reads = []

    class Labels:
        def frame(self, i, n):
            reads.append(i)
            return (i, n)

    frame = sidecar_frames(Labels())
    for i in range(4):  # the order evaluate asks in: t for the harm, then t and t+1
        assert frame(i, 10 + i) == (i, 10 + i)  # frame i has 10 + i points
        frame(i, 10 + i), frame(i + 1, 11 + i)
    assert reads == [0, 1, 2, 3, 4]


def test_a_prediction_of_an_older_scene_is_flagged_stale(sim_scene, tmp_path):
    """infer records the scene's marks and the checkpoint's hash; after a point of the
    scene moves, eval and log say the prediction is stale (as they do for labels)."""
    import shutil
    from pathlib import Path

    import h5py

    from semanticflow_core.data.scene import file_sha256, scene_fingerprint

    ckpt = Path(__file__).resolve().parents[2] / "checkpoints" / "tiny.pt"
    scene = shutil.copy(sim_scene, tmp_path / "s.h5")
    pred = tmp_path / "s.pred.h5"
    assert run("infer", scene, "--checkpoint", ckpt, "--out", pred).returncode == 0
    with open_scene(scene) as s, h5py.File(pred) as f:
        assert f.attrs["scene_fingerprint"] == scene_fingerprint(s)
        assert f.attrs["checkpoint_sha256"] == file_sha256(ckpt)[:16]
        first = str(s.timestamps[0])
    fresh = run("eval", pred, "--gt", scene)
    assert fresh.returncode == 0 and "stale" not in fresh.stderr
    with h5py.File(scene, "r+") as h:  # one point moves 0.5 m
        h[first]["lidar"][4, 0] += 0.5
    log = ["log", scene, "--pred", pred, "--frames", "0", "--save", tmp_path / "x.rrd"]
    for res in (run("eval", pred, "--gt", scene), run(*log)):
        assert res.returncode == 0, res.stderr
        assert f"{pred}: stale: s.h5 changed since these predictions were made" in res.stderr
