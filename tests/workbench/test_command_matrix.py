"""Every command against every kind of wrong input: exit 2 with one line that names the
input, no output file left, and every input byte-identical afterwards.

In-process (``main()``), so the matrix costs imports once; each row is one command with
its primary input replaced by a wrong one.
"""

from __future__ import annotations

import hashlib
import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.conftest import write_toy_scene
from workbench.cli import main

REPO = Path(__file__).resolve().parents[2]
CKPT = REPO / "checkpoints" / "tiny.pt"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, sim_scene):
    """The good inputs and one file of each wrong kind, in a folder of their own."""
    d = tmp_path_factory.mktemp("matrix_in")
    good = shutil.copy(sim_scene, d / "good.h5")
    other = write_toy_scene(d / "other.h5", frames=3)
    assert main(["label", str(other), "--out", str(d / "other.labels.h5")]) == 0
    half = good.read_bytes()[: good.stat().st_size // 2]
    (d / "truncated.h5").write_bytes(half)
    (d / "adir").mkdir()
    # the good scene (ground truth and all) with one broken frame, so every command
    # reaches the frame before it could refuse for another reason
    with h5py.File(shutil.copy(good, d / "nan.h5"), "r+") as f:
        first = sorted(f.keys(), key=int)[0]
        f[first]["lidar"][2] = np.nan
    with h5py.File(shutil.copy(good, d / "empty.h5"), "r+") as f:
        first = sorted(f.keys(), key=int)[0]
        del f[first]["lidar"]
        f[first].create_dataset("lidar", data=np.zeros((0, 3), np.float32))
    shutil.copy(CKPT, d / "tiny.pt")
    (d / "garbage.pt").write_bytes(b"not a checkpoint" * 10)
    return d


SCENE_KINDS = {  # wrong scene -> a word the one line must hold
    "missing.h5": "no such file",
    "adir": "adir",
    "truncated.h5": "not a readable HDF5",
    "other.labels.h5": "not a scene",
    "nan.h5": "NaN",
    "empty.h5": "empty frame",
}
CKPT_KINDS = {
    "missing.pt": "no such checkpoint",
    "adir": "a folder",
    "garbage.pt": "not a readable checkpoint",
    "good.h5": "not a readable checkpoint",
}
PRED_KINDS = {
    "missing.h5": "no such file",
    "adir": "adir",
    "truncated.h5": "not a readable HDF5",
    "good.h5": "not a group of predictions|lacks|no prediction",
}
LABEL_KINDS = {
    "missing.labels.h5": "no such label file",
    "adir": "a folder, not a label file",
    "good.h5": "a scene, not a label file",
    "other.labels.h5": "timestamps are not those of good.h5",
}


def _commands(d: Path, out: Path):
    """(name, argv builder, wrong kinds): the builder takes the wrong input's path."""
    g, ck = d / "good.h5", d / "tiny.pt"
    return [
        ("info", lambda x: ["info", x], SCENE_KINDS),
        ("plot", lambda x: ["plot", x, "--out", out / "p.png"], SCENE_KINDS),
        ("label", lambda x: ["label", x, "--out", out / "l.labels.h5"], SCENE_KINDS),
        ("infer", lambda x: ["infer", x, "--checkpoint", ck, "--out", out / "i.h5"], SCENE_KINDS),
        ("review", lambda x: ["review", x, "--json", out / "r.json"], SCENE_KINDS),
        ("log", lambda x: ["log", x, "--frames", "0:2", "--save", out / "l.rrd"], SCENE_KINDS),
        ("bench", lambda x: ["bench", "--data", x, "--methods", "ego", "--json", out / "b.json"],
         SCENE_KINDS),
        ("infer --checkpoint", lambda x: ["infer", g, "--checkpoint", x, "--out", out / "i.h5"],
         CKPT_KINDS),
        ("export-checkpoint", lambda x: ["export-checkpoint", x, out / "e.pt"], CKPT_KINDS),
        ("select", lambda x: ["select", x, "--val", g, "--out", out / "s.pt"], CKPT_KINDS),
        ("eval", lambda x: ["eval", x, "--gt", g, "--json", out / "e.json"], PRED_KINDS),
        ("review --pred", lambda x: ["review", g, "--pred", x, "--json", out / "r.json"],
         PRED_KINDS),
        ("review --labels", lambda x: ["review", g, "--labels", x, "--json", out / "r.json"],
         LABEL_KINDS),
        ("log --labels", lambda x: ["log", g, "--labels", x, "--save", out / "l.rrd"],
         LABEL_KINDS),
    ]  # fmt: skip


def _digests(d: Path) -> dict[str, str]:
    return {
        str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(d.rglob("*"))
        if p.is_file()
    }


def test_every_command_refuses_every_wrong_input_in_one_line(inputs, tmp_path, capsys):
    before = _digests(inputs)
    out = tmp_path / "out"
    out.mkdir()
    failures = []
    for name, argv, kinds in _commands(inputs, out):
        for wrong, needle in kinds.items():
            capsys.readouterr()
            code = main([str(a) for a in argv(inputs / wrong)])
            err = capsys.readouterr().err.strip().splitlines()
            lines = [ln for ln in err if not ln.startswith("semanticflow: warning:")]
            ok = (code == 2 and len(lines) == 1 and lines[0].startswith("semanticflow: error:")
                  and re.search(needle, lines[0]) and not any(out.iterdir()))  # fmt: skip
            if not ok:
                failures.append(
                    f"{name} <- {wrong}: exit {code}, {err}, left {list(out.iterdir())}"
                )
            for p in out.iterdir():
                p.unlink()
    assert not failures, "\n".join(failures)
    assert _digests(inputs) == before  # nothing the user gave was modified
