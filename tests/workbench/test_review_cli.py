"""``semanticflow review``: the tables, the JSON, predictions, and one-line errors."""

import dataclasses
import hashlib
import json

import h5py
import numpy as np
import pytest

from semanticflow_core.coarse.labels_file import open_labels
from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.review.scene import ReviewInputs, review_scene
from tests.review_sample import sample4
from workbench.cli import main
from workbench.cli.review import frame_runs

HEADER = "| rank | frames | kind | source | id | points | severity | reason |"


@pytest.fixture(scope="module")
def sample(tmp_path_factory):
    return sample4(tmp_path_factory)


def _digest(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _write_pred(scene_path, out, flow_fn, label_fn):
    with open_scene(scene_path) as scene, SceneWriter(out) as w:
        for pair in scene.pairs():
            w.add_group(
                pair.frame0.timestamp_ns,
                {
                    "flow": flow_fn(pair).astype(np.float32),
                    "label": label_fn(pair).astype(np.int32),
                    "ego_motion": pair.ego_motion,
                },
            )
    return out


def _err(capsys, argv, *needles):
    """main() as the entry point runs it: exit 2 and one line on stderr, no traceback."""
    assert main([str(a) for a in argv]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("semanticflow: error: "), lines
    for n in needles:
        assert n in lines[0]


def test_review_prints_the_tables_and_writes_the_json(sample, tmp_path, capsys):
    scene, labels = sample
    before = (_digest(scene), _digest(labels))
    out_json = tmp_path / "r.json"
    assert main(["review", str(scene), "--top", "3", "--json", str(out_json)]) == 0
    out = capsys.readouterr().out
    assert f"labels: {labels}; predictions: none" in out  # the default sidecar was found
    top = out.split(HEADER)[1].split("\n\nframes")[0].strip().splitlines()[1:]
    assert [row.split(" | ")[0] for row in top] == ["| 1", "| 2", "| 3"]
    rep = json.loads(out_json.read_text())
    with open_scene(scene) as s:
        direct = review_scene(s, inputs=ReviewInputs(open_labels(labels, s))).to_json()
    assert [{k: v for k, v in e.items() if k != "commands"} for e in rep["entries"]] == direct[
        "entries"
    ]
    first = rep["entries"][0]
    assert first["reason"] in top[0] and f"| {first['severity']:.2f} |" in top[0]
    f = first["frame"]
    assert first["commands"] == {
        "rerun": f"semanticflow log {scene} --frames {f}:{f + 1} --layers all --labels {labels} "
        f"--save review_frame_{f}.rrd",
        "viser": f"semanticflow view {scene} --frame {f} --labels {labels}",
    }
    frames = rep["frames"]
    assert sorted(r["frame"] for r in frames) == [0, 1, 2]
    assert frames[0]["score"] == pytest.approx(
        sum(e["severity"] for e in rep["entries"] if e["frame"] == frames[0]["frame"]), abs=1e-3
    )
    assert f"| 1 | {frames[0]['frame']} | {frames[0]['score']:.2f} |" in out
    assert f"- frame {frames[0]['frame']}: `semanticflow log" in out
    assert (_digest(scene), _digest(labels)) == before  # inputs are never modified


def test_review_with_predictions_with_and_without_ground_truth(sample, tmp_path, capsys):
    scene, labels = sample
    ego = _write_pred(
        scene, tmp_path / "ego.h5", lambda p: p.ego_flow(), lambda p: np.zeros(p.frame0.num_points)
    )
    out_json = tmp_path / "r.json"
    assert main(["review", str(scene), "--pred", str(ego), "--json", str(out_json)]) == 0
    assert f"predictions: {ego}" in capsys.readouterr().out
    entries = json.loads(out_json.read_text())["entries"]
    pred_kinds = {e["kind"] for e in entries if e["source"] == "pred"}
    assert {"missed", "flow_outlier"} <= pred_kinds and "false_dynamic" not in pred_kinds
    # The same frames without ground truth: the model against the pseudo-labels.
    nogt = tmp_path / "nogt.h5"
    with open_scene(scene) as s, SceneWriter(nogt) as w:
        for i in range(len(s)):
            f = dataclasses.replace(
                s.frame(i), flow=None, flow_valid=None, category=None, instance_id=None
            )
            w.add(f)
    assert main(["review", str(nogt), "--labels", str(labels), "--pred", str(ego)]) == 0
    out = capsys.readouterr().out
    assert "3 frames (0 with ground truth)" in out
    rows = out.split(HEADER)[1].split("\n\nframes")[0].strip().splitlines()[1:]
    assert rows and all(" | pred-vs-labels | " in r and "no ground truth: " in r for r in rows)
    _err(capsys, ["review", nogt, "--labels", labels], "nogt.h5", "needs ground truth or --pred")


def test_review_bad_input(sample, tmp_path, capsys):
    scene, labels = sample
    _err(capsys, ["review", tmp_path / "none.h5"], "none.h5", "no such file")
    junk = tmp_path / "junk.labels.h5"
    junk.write_bytes(b"not hdf5" * 64)
    _err(capsys, ["review", scene, "--labels", junk], "junk.labels.h5", "not a readable label")
    short = tmp_path / "short.h5"
    with open_scene(scene) as s, SceneWriter(short) as w:
        for ts in s.timestamps[:3]:
            w.add_group(ts, {"flow": np.zeros((5, 3), np.float32), "label": np.zeros(5, np.int32)})
    _err(capsys, ["review", scene, "--pred", short], "short.h5", "prediction for 5 points")
    _err(capsys, ["review", scene, "--top", "0"], "--top")
    _err(capsys, ["review", scene, "--frames", "9:12"], "reaches beyond the")
    assert not list(tmp_path.glob("*.json"))


def test_commands_of_prediction_entries_run_the_model_that_made_them(sample, tmp_path, capsys):
    scene, labels = sample
    ego = tmp_path / "ego.h5"
    with open_scene(scene) as s, SceneWriter(ego, attrs={"checkpoint": "runs/a b/best.pt"}) as w:
        for pair in s.pairs():  # what infer writes, with the checkpoint it ran
            n = pair.frame0.num_points
            w.add_group(
                pair.frame0.timestamp_ns,
                {"flow": pair.ego_flow().astype(np.float32), "label": np.zeros(n, np.int32)},
            )
    out_json = tmp_path / "r.json"
    assert main(["review", str(scene), "--pred", str(ego), "--json", str(out_json)]) == 0
    out = capsys.readouterr().out
    rep = json.loads(out_json.read_text())
    by_source = {e["source"]: e["commands"] for e in rep["entries"]}
    assert {"labels", "pred"} <= set(by_source)
    for name in ("rerun", "viser"):
        assert "--checkpoint 'runs/a b/best.pt'" in by_source["pred"][name]
        assert "--checkpoint" not in by_source["labels"][name]
    assert "--checkpoint 'runs/a b/best.pt'" in out.split("open a frame")[1]
    # the table's rows: one per object, every entry in exactly one, worst first
    objects = rep["objects"]
    assert sorted(i for o in objects for i in o["entries"]) == list(range(len(rep["entries"])))
    assert [o["entries"][0] for o in objects] == sorted(o["entries"][0] for o in objects)
    assert frame_runs((2, 4, 5, 6)) == "2, 4–6" and frame_runs((3,)) == "3"


def test_review_compare_ranks_where_b_is_worse_and_opens_both_models(sample, tmp_path, capsys):
    scene, labels = sample
    zeros = lambda p: np.zeros(p.frame0.num_points)  # noqa: E731
    exact = _write_pred(scene, tmp_path / "exact.h5", lambda p: p.frame0.flow, zeros)
    ego = _write_pred(scene, tmp_path / "ego.h5", lambda p: p.ego_flow(), zeros)
    for path, ck in ((exact, "runs/a/best.pt"), (ego, "runs/b/best.pt")):
        with h5py.File(path, "a") as f:
            f.attrs["checkpoint"] = ck  # as infer records it
    before = {p: _digest(p) for p in (scene, labels, exact, ego)}
    out_json = tmp_path / "ab.json"
    argv = ["review", scene, "--pred", exact, "--compare", ego, "--json", out_json]
    assert main([str(a) for a in argv]) == 0
    out = capsys.readouterr().out
    assert f"A: {exact}; B: {ego}" in out
    rows = out.split(HEADER)[1].split("\n\nframes")[0].strip().splitlines()[1:]
    assert rows and all(" | worse | B-vs-A | " in r for r in rows)
    doc = json.loads(out_json.read_text())
    assert any(e["id"] > 0 for e in doc["entries"])  # the per-object check below bites
    with open_scene(scene) as s:
        for e in doc["entries"]:  # B (ego flow only) is worse by the object's residual flow
            pair = s.pair(e["frame"])
            inst = pair.frame0.instance_id
            residual = np.linalg.norm(pair.frame0.flow - pair.ego_flow(), axis=1)
            if e["id"] > 0:
                scored = (inst == e["id"]) & pair.frame0.valid_flow_mask()
                scored &= ~open_labels(labels, s).frame(e["frame"]).ground
                assert e["details"]["epe_a_m"] == pytest.approx(0.0, abs=1e-6)
                assert e["details"]["delta_m"] == pytest.approx(residual[scored].mean(), abs=6e-5)
    cmds = doc["entries"][0]["commands"]
    f = doc["entries"][0]["frame"]
    # one A/B recording of the two files reviewed, and the viewer with both checkpoints
    assert f"--frames {f}:{f + 1}" in cmds["rerun"]
    assert f"--pred {exact} --compare-pred {ego}" in cmds["rerun"]
    assert cmds["rerun"].endswith(
        f"--save review_frame_{f}_AB.rrd && rerun review_frame_{f}_AB.rrd"
    )
    assert "--checkpoint runs/a/best.pt --compare runs/b/best.pt" in cmds["viser"]
    # the other way round, B is better where A was worse: the same objects
    argv = ["review", scene, "--pred", ego, "--compare", exact, "--improved"]
    assert main([str(a) for a in argv]) == 0
    rows2 = capsys.readouterr().out.split(HEADER)[1].split("\n\nframes")[0].splitlines()[2:]
    assert len(rows2) == len(rows) and all(" | better | B-vs-A | " in r for r in rows2)
    assert {p: _digest(p) for p in before} == before
    _err(capsys, ["review", scene, "--compare", ego], "--compare", "needs --pred")
    _err(capsys, ["review", scene, "--pred", ego, "--improved"], "--improved", "--compare")
    short = tmp_path / "short.h5"
    with open_scene(scene) as s, SceneWriter(short) as w:
        for ts in s.timestamps[:3]:
            w.add_group(ts, {"flow": np.zeros((5, 3), np.float32), "label": np.zeros(5, np.int32)})
    _err(capsys, ["review", scene, "--pred", ego, "--compare", short], "short.h5", "5 points")
