"""Whole datasets: ``label DIR`` and ``convert av2 SPLIT OUT_DIR``. A scene or log that
fails is one error line while the rest finish; the exit status is 2; a re-run skips what
finished and leaves it byte-identical."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from types import SimpleNamespace

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pytest

from semanticflow_core.coarse.labels_file import open_labels
from semanticflow_core.data import open_scene


def run(*args):
    """The command's exit status and output; bytes, since text mode turns the bar's \r
    into \n."""
    argv = [sys.executable, "-m", "workbench.cli", *map(str, args)]
    res = subprocess.run(argv, capture_output=True)
    return SimpleNamespace(
        returncode=res.returncode, stdout=res.stdout.decode(), stderr=res.stderr.decode()
    )


def _digest(p) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _errors(stderr: str) -> list[str]:
    shown = [seg.split("\r")[-1] for seg in stderr.split("\n")]  # as a terminal leaves them
    return [s for s in shown if s.strip()]


def test_label_a_folder_goes_on_past_a_bad_scene_and_resumes(sim_scene, tmp_path):
    d = tmp_path / "data"
    d.mkdir()
    for name in ("a.h5", "b.h5", "c.h5"):
        shutil.copy(sim_scene, d / name)
    with h5py.File(d / "b.h5", "a") as f:  # a NaN in the last frame: found while labelling
        g = f[sorted(f.keys(), key=int)[-1]]
        pts = g["lidar"][()]
        pts[3] = np.nan
        del g["lidar"]
        g["lidar"] = pts
    res = run("label", d)
    assert res.returncode == 2
    (line,) = _errors(res.stderr)
    assert line.startswith("semanticflow: error: ") and "b.h5 [frame 3" in line, line
    assert "1 of 3 scenes failed" in res.stdout
    assert (d / "a.labels.h5").is_file() and (d / "c.labels.h5").is_file()
    assert not (d / "b.labels.h5").exists()
    # the labels are the single-scene run's
    single = tmp_path / "single.labels.h5"
    assert run("label", d / "a.h5", "--out", single).returncode == 0
    with open_scene(d / "a.h5") as s:
        for i in range(len(s)):
            got = open_labels(d / "a.labels.h5", s).frame(i)
            want = open_labels(single, s).frame(i)
            assert np.array_equal(got.dufo, want.dufo) and np.array_equal(got.cluster, want.cluster)
    before = _digest(d / "a.labels.h5")
    again = run("label", d)  # resumes: the finished scenes are skipped, the bad one retried
    assert again.returncode == 2 and again.stdout.count("up to date") == 2
    assert _digest(d / "a.labels.h5") == before


POSE = ("qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")


def _av2_log(root, stamps, q=(1.0, 0, 0, 0, 0, 0, 0)):
    """A minimal AV2 sensor log: a few points per sweep and a pose for each."""
    rng = np.random.default_rng(len(stamps))
    (root / "sensors" / "lidar").mkdir(parents=True)
    for ts in stamps:
        pts = rng.uniform(-10, 10, (50, 4)).astype(np.float32)
        cols = {c: pa.array(pts[:, k]) for k, c in enumerate(("x", "y", "z", "intensity"))}
        feather.write_feather(pa.table(cols), root / "sensors" / "lidar" / f"{ts}.feather")
    cols = {"timestamp_ns": pa.array(stamps, pa.int64())}
    cols.update({c: pa.array([float(v)] * len(stamps)) for c, v in zip(POSE, q, strict=True)})
    feather.write_feather(pa.table(cols), root / "city_SE3_egovehicle.feather")


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_convert_a_split_folder_goes_on_past_a_bad_log_and_resumes(tmp_path, jobs):
    split = tmp_path / "val"
    _av2_log(split / "log_a", [100, 200, 300])
    _av2_log(split / "log_b", [100, 200])
    _av2_log(split / "log_c", [100, 200], q=(0.0,) * 7)  # no rotation: refused
    (split / "notes").mkdir()  # not a log: ignored
    out = tmp_path / "scenes"
    res = run("convert", "av2", split, out, "--jobs", jobs)
    assert res.returncode == 2, res.stderr
    (line,) = _errors(res.stderr)
    assert "log_c/city_SE3_egovehicle.feather" in line and "not a unit quaternion" in line
    assert "2 of 3 logs converted now, 0 already done" in res.stdout
    assert sorted(p.name for p in out.iterdir()) == ["log_a.h5", "log_b.h5"]  # no partial file
    with open_scene(out / "log_a.h5") as a, open_scene(out / "log_b.h5") as b:
        assert (len(a), len(b)) == (3, 2) and a.timestamps == [100, 200, 300]
    before = _digest(out / "log_a.h5")
    again = run("convert", "av2", split, out, "--jobs", jobs)
    assert again.returncode == 2 and "0 of 3 logs converted now, 2 already done" in again.stdout
    assert _digest(out / "log_a.h5") == before


def test_convert_a_split_folder_into_a_file_is_one_line(tmp_path):
    _av2_log(tmp_path / "val" / "log_a", [100, 200])
    res = run("convert", "av2", tmp_path / "val", tmp_path / "x.h5")
    assert res.returncode == 2 and "the output must be a folder" in res.stderr
    assert not (tmp_path / "x.h5").exists()


# ---------------------------------------------------------------- --ray (a local Ray)
def _datasets(path) -> dict:
    with h5py.File(path) as f:
        return {f"{k}/{d}": f[k][d][()] for k in f for d in f[k]}


def _attrs(path) -> dict:
    # A run changes only the stage timings and the scene file's identity (its copy's
    # modification time) and when it was marked; the content fingerprint stays.
    run_only = ("seconds_per_frame", "scene_identity", "scene_marked_ns")
    with h5py.File(path) as f:
        return {k: v for k, v in f.attrs.items() if k not in run_only}


def test_label_on_ray_gives_the_serial_labels(sim_scene, tmp_path):
    pytest.importorskip("ray")
    serial, on_ray = tmp_path / "serial", tmp_path / "ray"
    for d in (serial, on_ray):  # one scene: --ray still runs it as a task
        d.mkdir()
        shutil.copy(sim_scene, d / "a.h5")
    assert run("label", serial).returncode == 0
    res = run("label", on_ray, "--ray")
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("labelled:") == 1
    for name in ("a.labels.h5",):
        want, got = _datasets(serial / name), _datasets(on_ray / name)
        assert want.keys() == got.keys() and _attrs(serial / name) == _attrs(on_ray / name)
        for key, w in want.items():  # ego motion and ICP's figures included
            assert got[key].tobytes() == w.tobytes(), key


def test_convert_on_ray_writes_the_serial_scenes_byte_for_byte(tmp_path):
    pytest.importorskip("ray")
    split = tmp_path / "val"
    _av2_log(split / "log_a", [100, 200, 300])
    _av2_log(split / "log_b", [100, 200])
    assert run("convert", "av2", split, tmp_path / "serial").returncode == 0
    res = run("convert", "av2", split, tmp_path / "ray", "--ray")
    assert res.returncode == 0, res.stderr
    for name in ("log_a.h5", "log_b.h5"):
        assert _digest(tmp_path / "ray" / name) == _digest(tmp_path / "serial" / name)


@pytest.mark.parametrize(
    "address, words",
    [
        ("127.0.0.1:1", "cannot reach the Ray head at 127.0.0.1:1"),
        ("nonsense", "is not a Ray head's host:port"),
    ],  # fmt: skip
)
def test_an_unreachable_or_malformed_ray_address_is_one_line(sim_scene, tmp_path, address, words):
    pytest.importorskip("ray")
    for name in ("a.h5", "b.h5"):
        shutil.copy(sim_scene, tmp_path / name)
    res = run("label", tmp_path, "--ray", address)
    assert res.returncode == 2
    (line,) = _errors(res.stderr)
    assert line.startswith("semanticflow: error: --ray: ") and words in line, line
    assert not list(tmp_path.glob("*.labels.h5"))


def die_on_bad(name: str) -> str:
    """A job whose worker process dies (as one killed for memory would) on 'bad'."""
    import os

    if name == "bad":
        os._exit(3)
    return name


@pytest.mark.parametrize("backend", ["processes", "ray"])
def test_a_job_that_kills_its_worker_is_one_line(backend):
    # by its package name, which the workers (started in the repository) can import
    from tests.workbench.test_dataset_cli import die_on_bad
    from workbench.cli.batch import LOCAL, report_failures, run_batch

    if backend == "ray":
        pytest.importorskip("ray")
    jobs = [("good",), ("bad",)]
    res = run_batch(die_on_bad, jobs, 2, "test", "job", LOCAL if backend == "ray" else None)
    want = "its worker process died" if backend == "processes" else "its Ray worker failed"
    assert f"bad: {want}" in " ".join(res.failed), res.failed
    if backend == "ray":  # Ray's tasks are apart: the other one finishes
        assert res.done == ["good"] and len(res.failed) == 1
    assert report_failures(res, 2, "jobs") == 2
