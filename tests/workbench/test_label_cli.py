"""``semanticflow label``: the sidecar, the cache, the report, parallel jobs, bad input."""

import hashlib
import json
import shutil

import pytest

from semanticflow_core.coarse.labels_file import open_labels
from semanticflow_core.data import open_scene
from tests.workbench.test_cli import _one_line_error, run
from workbench.cli import main


def _digest(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_label_writes_a_sidecar_then_does_nothing(sim_scene, tmp_path, capsys):
    scene = tmp_path / "s.h5"
    shutil.copy(sim_scene, scene)
    before = _digest(scene)
    assert main(["label", str(scene), "--report", "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    sidecar = tmp_path / "s.labels.h5"
    assert f"labelled: {sidecar}" in out and "ms/frame" in out
    assert "| ψ dynamic IoU |" in out and "| ego rotation error, max (°) |" in out
    report = json.loads((tmp_path / "r.json").read_text())
    (entry,) = report["scenes"].values()
    assert entry["frames"] == open_scene(scene).num_pairs and entry["psi_iou"] > 0.5
    assert _digest(scene) == before  # the input is never modified
    stamp = sidecar.stat().st_mtime_ns
    assert main(["label", str(scene)]) == 0
    assert "nothing to do" in capsys.readouterr().out
    assert sidecar.stat().st_mtime_ns == stamp
    assert open_labels(sidecar).attrs["scene"] == "s.h5"


def test_label_config_file_changes_the_digest(sim_scene, tmp_path, capsys):
    scene = tmp_path / "s.h5"
    shutil.copy(sim_scene, scene)
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"cluster": {"eps_m": 1.2}}))
    out = tmp_path / "x.labels.h5"
    assert main(["label", str(scene), "--config", str(cfg), "--out", str(out)]) == 0
    saved = json.loads(open_labels(out).attrs["config"])
    assert saved["cluster"]["eps_m"] == 1.2
    assert main(["label", str(scene), "--out", str(out)]) == 0
    assert "labelled" in capsys.readouterr().out  # another config: labelled again


def test_parallel_jobs_over_two_scenes(sim_scene, tmp_path):
    for name in ("a.h5", "b.h5"):
        shutil.copy(sim_scene, tmp_path / name)
    res = run(
        "label", tmp_path / "a.h5", tmp_path / "b.h5", "--jobs", "2", "--out", tmp_path / "labels"
    )
    assert res.returncode == 0, res.stderr
    a = open_labels(tmp_path / "labels" / "a.labels.h5").frame(1).dufo
    b = open_labels(tmp_path / "labels" / "b.labels.h5").frame(1).dufo
    assert (a == b).all() and a.sum() > 0  # same scene, same labels, from two processes


def test_label_bad_input(sim_scene, tmp_path):
    scene = tmp_path / "s.h5"
    shutil.copy(sim_scene, scene)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"cluster": {"eps_m": 0}}))
    _one_line_error(run("label", scene, "--config", bad), "bad.json", "eps_m: must be > 0.0")
    bad.write_text(json.dumps({"cluster": {"min_samples": 0}}))
    _one_line_error(run("label", scene, "--config", bad), "min_samples: must be >= 1")
    _one_line_error(run("label", tmp_path / "none.h5"), "none.h5", "no such file")
    _one_line_error(run("label", scene, "--jobs", "0"), "--jobs")
    assert not (tmp_path / "s.labels.h5").exists()


def test_label_a_scene_with_nan_points(tmp_path):
    import h5py
    import numpy as np

    path = tmp_path / "nan.h5"
    with h5py.File(path, "w") as f:
        for ts in ("1", "2"):
            pts = np.random.default_rng(0).uniform(-10, 10, (100, 3)).astype(np.float32)
            pts[5] = np.nan
            f.create_group(ts).create_dataset("lidar", data=pts)
    _one_line_error(run("label", path), "nan.h5 [frame 0, t=1]", "NaN")
    assert not (tmp_path / "nan.labels.h5").exists()


def test_a_sidecar_caught_by_a_glob_is_skipped_with_one_note(sim_scene, tmp_path):
    # `label DIR/scene_*.h5` run a second time also matches scene_000.labels.h5
    scene = tmp_path / "scene_000.h5"
    shutil.copy(sim_scene, scene)
    assert main(["label", str(scene)]) == 0
    sidecar = tmp_path / "scene_000.labels.h5"
    other = tmp_path / "scene_001.h5"
    shutil.copy(sim_scene, other)
    res = run("label", scene, sidecar, other, "--jobs", "2")
    assert res.returncode == 0, res.stderr
    notes = [ln for ln in res.stderr.splitlines() if "note:" in ln]
    assert notes == [
        "semanticflow: note: skipped 1 label sidecar, not scenes (scene_000.labels.h5)"
    ]
    assert f"up to date: {sidecar}" in res.stdout
    assert f"labelled: {tmp_path / 'scene_001.labels.h5'}" in res.stdout


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_bad_scene_in_a_parallel_run_is_one_line_not_a_broken_pool(sim_scene, tmp_path, jobs):
    # jobs 1: the error comes while the scene's own bar is drawn, in this process
    import pickle
    import subprocess
    import sys

    import h5py
    import numpy as np

    from semanticflow_core.errors import InputError

    e = pickle.loads(pickle.dumps(InputError("s.h5", "bad")))  # how a worker hands it back
    assert (e.source, e.problem, str(e)) == ("s.h5", "bad", "s.h5: bad")
    good, bad = tmp_path / "good.h5", tmp_path / "bad.h5"
    shutil.copy(sim_scene, good)
    shutil.copy(sim_scene, bad)
    with h5py.File(bad, "a") as f:  # a NaN in the last frame: found only while labelling
        g = f[sorted(f.keys(), key=int)[-1]]
        pts = g["lidar"][()]
        pts[3] = np.nan
        del g["lidar"]
        g["lidar"] = pts
    argv = [sys.executable, "-m", "workbench.cli", "label", str(good), str(bad), "--jobs", jobs]
    res = subprocess.run(argv, capture_output=True)  # bytes: text mode turns \r into \n
    err = res.stderr.decode()
    assert res.returncode == 2 and "Traceback" not in err
    # what a terminal shows: each line as its last carriage return leaves it
    shown = [seg.split("\r")[-1] for seg in err.split("\n")]
    lines = [s for s in shown if s.strip()]
    assert len(lines) == 1, repr(err)  # the bar was cleared: the error stands alone
    line = lines[0]
    assert line.startswith("semanticflow: error: ") and "bad.h5 [frame" in line, line
    assert not (tmp_path / "bad.labels.h5").exists()


def test_the_progress_bar_counts_frames_once_per_pass(sim_scene, tmp_path, monkeypatch):
    import subprocess
    import sys

    import tqdm

    from semanticflow_core.coarse.config import CoarseConfig
    from semanticflow_core.coarse.pipeline import label_scene
    from workbench.cli.common import Bar

    with open_scene(sim_scene) as s:
        n = len(s)
        calls = []
        list(label_scene(s, CoarseConfig(), progress=lambda d, t: calls.append((d, t))))
    assert calls == [(i, n) for i in range(1, n + 1)] * 2  # not 1..2n against 2n

    # What the bars count, not what tqdm happens to draw: a fast machine finishes a pass
    # inside tqdm's redraw interval and never draws its last count.
    bars = []

    class Recorder:
        def __init__(self, total, initial, desc, unit, leave):
            self.total, self.n, self.desc = total, initial, desc
            bars.append(self)

        def update(self, k):
            self.n += k

        def close(self):
            pass

    monkeypatch.setattr(tqdm, "tqdm", Recorder)
    bar = Bar("label s.h5", ("pass 1/2", "pass 2/2"))  # as label.py makes it
    for done, total in calls:
        bar(done, total)
    assert [(b.desc, b.total, b.n) for b in bars] == [
        ("label s.h5 (pass 1/2)", n, n),
        ("label s.h5 (pass 2/2)", n, n),
    ]
    scene = tmp_path / "s.h5"
    shutil.copy(sim_scene, scene)
    res = subprocess.run([sys.executable, "-m", "workbench.cli", "label", str(scene)],
                         capture_output=True)  # fmt: skip
    err = res.stderr.decode()
    # tqdm draws every bar when it opens, whatever the machine's speed
    assert res.returncode == 0 and "(pass 1/2)" in err and "(pass 2/2)" in err
    assert f"/{2 * n} " not in err
