"""``semanticflow review DIR``: faults injected into the label sidecars of a two-scene
simulated dataset each come back as one track with the right frames, in the top 10;
triage marks survive a re-run; the relabel queue, the overview and the one-line errors."""

from __future__ import annotations

import csv
import dataclasses
import json
import sqlite3

import h5py
import numpy as np
import pytest

from semanticflow_core import categories
from semanticflow_core.data import open_scene
from semanticflow_core.eval.flow import META_CLASSES
from semanticflow_core.eval.objects import dynamic_objects
from semanticflow_core.review.tracks import track_id
from semanticflow_core.sim import simulate_scene
from tests.conftest import SMALL_SIM
from workbench.cli import main

FRAMES = 9  # pairs 0..7
CARS = set(META_CLASSES["CAR"])


def _objects(scene_path):
    """Per pair i: {instance: (scored points, moving, is a car)} (scored: not ground in
    the sidecar, valid flow), and the sidecar's ground masks."""
    out = []
    with open_scene(scene_path) as s, h5py.File(scene_path.with_suffix(".labels.h5")) as lab:
        for i in range(len(s) - 1):
            pair = s.pair(i)
            f = pair.frame0
            ground = lab[str(f.timestamp_ns)]["ground"][()].astype(bool)
            scored = ~ground & f.valid_flow_mask()
            moving = dynamic_objects(pair) > 0
            here = {}
            for inst in np.unique(f.instance_id[scored]).tolist():
                if inst == 0:
                    continue
                m = scored & (f.instance_id == inst)
                cat = categories.name_of(int(np.bincount(f.category[m]).argmax()))
                here[inst] = (int(m.sum()), bool(moving[m].mean() > 0.5), cat in CARS)
            out.append(here)
    return out


def _pick(objs, frames, moving, used, n=1):
    """The ``n`` largest cars (moving or not) with ≥ 100 scored points in every frame."""
    ok = []
    for inst in objs[frames[0]]:
        rows = [objs[i].get(inst) for i in frames]
        if inst in used or any(r is None or r[0] < 100 or r[1] != moving or not r[2]
                               for r in rows):  # fmt: skip
            continue
        ok.append((min(r[0] for r in rows), inst))
    picked = [inst for _, inst in sorted(ok, reverse=True)[:n]]
    assert len(picked) == n, f"no {n} fitting cars in frames {frames}: {ok}"
    used.update(picked)
    return picked


def _edit(scene_path, frames, fn):
    """Apply ``fn(dufo, cluster, instance_id, points)`` (in place) to the sidecar's frames."""
    with open_scene(scene_path) as s, h5py.File(scene_path.with_suffix(".labels.h5"), "r+") as f:
        for i in frames:
            fr = s.frame(i)
            g = f[str(fr.timestamp_ns)]
            dufo, cluster = g["dufo"][()], g["cluster"][()]
            fn(dufo, cluster, fr.instance_id, fr.points)
            g["dufo"][...] = dufo
            g["cluster"][...] = cluster


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Two 9-frame scenes, labelled, with four faults in their sidecars; returns (folder,
    the expected tracks as (scene, kind, key, first, last))."""
    d = tmp_path_factory.mktemp("review_ds")
    for k in range(2):
        simulate_scene(dataclasses.replace(SMALL_SIM, frames=FRAMES, seed=11 + k), d / f"s{k}.h5")
    assert main(["label", str(d)]) == 0
    s0, s1 = d / "s0.h5", d / "s1.h5"
    o0, o1 = _objects(s0), _objects(s1)
    used0, used1 = set(), set()
    # scene 0: a moving car's ψ removed in frames 3–6; a parked car marked dynamic in 1–5
    (miss,) = _pick(o0, range(3, 7), True, used0)
    (parked,) = _pick(o0, range(1, 6), False, used0)

    def remove(dufo, cluster, inst, _):
        dufo[inst == miss] = 0
        cluster[inst == miss] = 0

    def park(dufo, cluster, inst, _):
        dufo[inst == parked] = 1
        cluster[inst == parked] = cluster.max() + 1

    _edit(s0, range(3, 7), remove)
    _edit(s0, range(1, 6), park)
    # scene 1: two moving cars merged into one cluster in 2–5; a moving car split in 4–7
    a, b = _pick(o1, range(2, 6), True, used1, n=2)
    (split,) = _pick(o1, range(4, 8), True, used1)

    def merge(dufo, cluster, inst, _):
        both = (inst == a) | (inst == b)
        dufo[both] = 1
        cluster[both] = cluster.max() + 1

    def halve(dufo, cluster, inst, pts):
        m = inst == split
        left = m & (pts[:, 0] < np.median(pts[m, 0]))
        dufo[m] = 1
        top = cluster.max()
        cluster[m], cluster[left] = top + 1, top + 2

    _edit(s1, range(2, 6), merge)
    _edit(s1, range(4, 8), halve)
    lo, hi = sorted((a, b))
    expected = [
        ("s0.h5", "missed", f"labels/gt:{miss}", 3, 6),
        ("s0.h5", "false_dynamic", f"labels/gt:{parked}", 1, 5),
        ("s1.h5", "merged", f"labels/gt:{lo}+{hi}", 2, 5),
        ("s1.h5", "split", f"labels/gt:{split}", 4, 7),
    ]
    return d, expected


def _review(d, tmp_path, *extra):
    out = tmp_path / "r.json"
    assert main(["review", str(d), "--json", str(out), *map(str, extra)]) == 0
    return json.loads(out.read_text())


def test_injected_faults_are_one_track_each_in_the_top_10(dataset, tmp_path, capsys):
    d, expected = dataset
    doc = _review(d, tmp_path)
    tracks = doc["tracks"]
    top = [(t["scene"], t["kind"], t["track"]) for t in tracks[:10]]
    for scene, kind, key, first, last in expected:
        mine = [t for t in tracks if (t["scene"], t["kind"], t["track"]) == (scene, kind, key)]
        assert len(mine) == 1, (key, mine)  # one track, not one row per frame
        t = mine[0]
        assert (t["first"], t["last"]) == (first, last), (key, t["frames"])
        assert t["frames"] == list(range(first, last + 1))
        assert (scene, kind, key) in top, (key, top)
        assert t["id"] == track_id(scene, kind, key, first)
        assert first <= t["worst_frame"] <= last
        f = t["worst_frame"]
        assert t["commands"]["rerun"].startswith(
            f"semanticflow log {d / scene} --frames {f}:{f + 1} --layers all --labels "
            f"{d / scene.replace('.h5', '.labels.h5')}"
        )
        assert t["commands"]["viser"].startswith(f"semanticflow view {d / scene} --frame {f}")
    out = capsys.readouterr().out
    assert "review of 2 scenes: 16 frames (16 with ground truth)" in out
    assert "by range: 0–15 m" in out and "| kind | category | range | speed |" in out
    parked = next(t for t in tracks if t["kind"] == "false_dynamic" and t["track"] ==
                  expected[1][2])  # fmt: skip
    assert parked["category"] == "regular vehicle" and parked["speed_mps"] < 0.5


def test_triage_marks_hide_survive_a_rerun_and_export(dataset, tmp_path, capsys):
    d, expected = dataset
    db = tmp_path / "t.sqlite"
    doc = _review(d, tmp_path, "--db", db)
    ids = [t["id"] for t in doc["tracks"]]
    missed = next(t for t in doc["tracks"] if t["track"] == expected[0][2])
    assert main(["review", "--db", str(db), "--mark", missed["id"], "label-bug", "--note",
                 "relabel the car"]) == 0  # fmt: skip
    assert main(["review", "--db", str(db), "--mark", ids[-1], "ok"]) == 0
    capsys.readouterr()
    again = _review(d, tmp_path, "--db", db)  # the same files: the same ids, marks kept
    assert [t["id"] for t in again["tracks"]] == ids
    mark = next(t["mark"] for t in again["tracks"] if t["id"] == missed["id"])
    assert mark["mark"] == "label-bug" and mark["note"] == "relabel the car" and mark["who"]
    out = capsys.readouterr().out
    assert missed["id"] not in out.split("open the worst frame")[0]  # hidden by default
    assert "(2 marked, hidden)" in out
    queue = tmp_path / "q.csv"
    assert main(["review", str(d), "--db", str(db), "--all", "--export", str(queue)]) == 0
    out = capsys.readouterr().out
    assert f"| {missed['id']} |" in out and "| label-bug |" in out
    rows = list(csv.DictReader(queue.open()))
    assert rows == [
        {"scene": str(d / "s0.h5"), "frames": "3-6", "track": expected[0][2], "kind": "missed",
         "note": "relabel the car", "id": missed["id"], "who": mark["who"], "at_utc": mark["at"]}
    ]  # fmt: skip
    with sqlite3.connect(db) as c:
        assert c.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_overview_plot_and_errors(dataset, tmp_path, capsys):
    d, _ = dataset
    png = tmp_path / "ov.png"
    db = tmp_path / "p.sqlite"
    _review(d, tmp_path, "--db", db, "--plot", png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png.unlink()
    assert main(["review", "--db", str(db), "--plot", str(png)]) == 0  # from the database
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()

    def err(argv, *needles):
        assert main([str(a) for a in argv]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert lines and lines[-1].startswith("semanticflow: error: "), lines
        for n in needles:
            assert n in lines[-1]

    err(["review", "--db", db, "--mark", "feedfeedfeed", "ok"], "no track 'feedfeedfeed'")
    err(["review", "--db", db, "--mark", "x", "wrong"], "must be one of label-bug")
    err(["review", "--mark", "x", "ok"], "give the dataset folder")
    err(["review", d, "--pred-dir", tmp_path / "nowhere"], "no such folder")


def test_a_failing_scene_does_not_stop_the_rest(dataset, tmp_path, capsys):
    d, _ = dataset
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for name in ("s0.h5", "s0.labels.h5"):
        (mixed / name).symlink_to(d / name)
    (mixed / "s1.h5").symlink_to(d / "s1.h5")
    with h5py.File(mixed / "s1.pred.h5", "w") as f:  # predictions of no frame beside s1
        f.attrs["kind"] = "semanticflow-predictions"
    out_json = tmp_path / "m.json"
    assert main(["review", str(mixed), "--json", str(out_json)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    (line,) = [ln for ln in err if ln.startswith("semanticflow: error: ")]
    assert line.startswith(
        f"semanticflow: error: {mixed / 's1.pred.h5'}: no prediction (flow and label) for frame 0"
    ), err
    doc = json.loads(out_json.read_text())
    assert {t["scene"] for t in doc["tracks"]} == {"s0.h5"}
