"""Crash safety: a command killed with SIGKILL partway (no handler runs) leaves nothing
under its output's final name, and running it again completes; a killed ``train``
resumes to the same weights as a run never interrupted."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

REPO = Path(__file__).resolve().parents[2]
CKPT = REPO / "checkpoints" / "tiny.pt"
TRAIN = {"steps": 8, "batch_size": 1, "checkpoint_every": 2, "loss": {"dom_points": 256}}


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "workbench.cli", *map(str, args)]


def _kill_when(cmd: list[str], ready, timeout_s: float = 240) -> None:
    """Start ``cmd``; SIGKILL it as soon as ``ready()`` is true (polled every 5 ms)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + timeout_s
    try:
        while not ready():
            assert proc.poll() is None, "it finished before it could be killed partway"
            assert time.monotonic() < deadline, "never reached the point to kill it at"
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        proc.kill()


def _part(folder: Path, name: str):
    return lambda: any(folder.glob(f".{name}.*.part"))


@pytest.mark.parametrize("command", ["label", "infer", "log"])
def test_a_killed_command_leaves_no_output_and_reruns(command, sim_scene, tmp_path):
    scene = shutil.copy(sim_scene, tmp_path / "scene.h5")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out, args = {
        "label": (out_dir / "s.labels.h5", ["label", scene, "--out", out_dir / "s.labels.h5"]),
        "infer": (out_dir / "p.h5", ["infer", scene, "--checkpoint", CKPT, "--out",
                                     out_dir / "p.h5"]),
        "log": (out_dir / "s.rrd", ["log", scene, "--checkpoint", CKPT, "--save",
                                    out_dir / "s.rrd"]),
    }[command]  # fmt: skip
    if command == "log":  # the recording streams into OUT.partial: kill once it has data
        partial = out_dir / "s.rrd.partial"
        ready = lambda: partial.exists() and partial.stat().st_size > 0  # noqa: E731
    else:
        ready = _part(out_dir, out.name)
    _kill_when(_cli(*args), ready)
    assert not out.exists()  # nothing under the final name
    res = subprocess.run(_cli(*args), capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert out.exists()
    if command != "log":
        with h5py.File(out, "r") as f, h5py.File(scene, "r") as g:
            assert len(f.keys()) >= len(g.keys()) - 1  # every frame (or pair) of the scene


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=False)["model"]


def test_a_killed_training_resumes_to_the_uninterrupted_weights(sim_scene, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(sim_scene, data / "scene.h5")
    (tmp_path / "cfg.json").write_text(json.dumps(TRAIN))
    train = ["train", "--data", data, "--config", tmp_path / "cfg.json", "--out"]
    full = subprocess.run(_cli(*train, tmp_path / "full"), capture_output=True, text=True)
    assert full.returncode == 0, full.stderr

    run = tmp_path / "killed"
    metrics = run / "metrics.jsonl"

    def past_step_3() -> bool:
        return metrics.exists() and len(metrics.read_text().splitlines()) >= 3

    _kill_when(_cli(*train, run), past_step_3)
    for ckpt in run.glob("*.pt"):  # every checkpoint under its name is whole
        torch.load(ckpt, map_location="cpu", weights_only=False)
    res = subprocess.run(_cli(*train, run, "--resume"), capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    a, b = _weights(tmp_path / "full" / "last.pt"), _weights(run / "last.pt")
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a), "resumed weights differ"
    steps = [json.loads(x)["step"] for x in metrics.read_text().splitlines()]
    assert steps == sorted(set(steps)) and steps[-1] == 8  # the curve has no repeats
    assert np.isfinite([json.loads(x)["total"] for x in metrics.read_text().splitlines()]).all()


def _descendants(pid: int) -> set[int]:
    """The live processes under ``pid`` (by /proc's parent links), zombies left out."""
    parent: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # it exited while we looked
            continue
        if fields[0] != "Z":
            parent[int(stat.parent.name)] = int(fields[1])
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = {c for c, pp in parent.items() if pp == p}
        todo += list(kids - out)
        out |= kids
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux's /proc")
def test_a_killed_training_leaves_none_of_its_workers_alive(sim_scene, tmp_path):
    """SIGKILL reaches ``train`` alone: its DataLoader workers must die with it (they once
    lived on for half an hour, asleep on a lock inherited at the fork)."""
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(sim_scene, data / "scene.h5")
    cfg = {**TRAIN, "steps": 200, "workers": 2}
    (tmp_path / "cfg.json").write_text(json.dumps(cfg))
    metrics = tmp_path / "run" / "metrics.jsonl"
    cmd = _cli("train", "--data", data, "--config", tmp_path / "cfg.json", "--out",
               tmp_path / "run")  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while not (metrics.exists() and len(metrics.read_text().splitlines()) >= 2):
            assert proc.poll() is None and time.monotonic() < deadline, "never trained"
            time.sleep(0.01)
        children = _descendants(proc.pid)
        assert len(children) >= 2, "the run has no worker processes to test"
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
        deadline = time.monotonic() + 10
        while any(map(_alive, children)) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [c for c in children if _alive(c)], "workers outlived the killed train"
    finally:
        proc.kill()
        for c in _descendants(proc.pid) if proc.poll() is None else ():
            os.kill(c, signal.SIGKILL)


@pytest.mark.parametrize("source", ["av2", "kitti"])
def test_a_killed_convert_leaves_no_scene_and_reruns(source, request, tmp_path):
    src = request.getfixturevalue({"av2": "av2_log", "kitti": "kitti_seq"}[source])
    out = tmp_path / "out.h5"
    args = ["convert", source, src, out]
    _kill_when(_cli(*args), _part(tmp_path, out.name))
    assert not out.exists()  # killed while writing: nothing under the final name
    res = subprocess.run(_cli(*args), capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    with h5py.File(out, "r") as f:
        assert len(f.keys()) == {"av2": 2, "kitti": 30}[source]  # every sweep
