"""``plot --pred``: the error picture of a predictions file, and its refusals."""

import h5py
import numpy as np

from semanticflow_core.data import open_scene
from tests.workbench.test_cli import _one_line_error, run


def _pred(path, scene, flow_of):
    with h5py.File(path, "w") as f:
        for pair in scene.pairs():
            g = f.create_group(str(pair.frame0.timestamp_ns))
            g["flow"] = flow_of(pair)
            g["label"] = np.zeros(pair.frame0.num_points, np.int32)


def test_error_picture_and_refusals(sim_scene, tmp_path):
    scene = open_scene(sim_scene)
    good = tmp_path / "pred.h5"
    _pred(good, scene, lambda p: p.ego_flow())
    out = tmp_path / "err.png"
    res = run("plot", sim_scene, "--frame", 1, "--pred", good, "--out", out)
    assert res.returncode == 0, res.stderr
    assert out.read_bytes()[:4] == b"\x89PNG"
    bad = tmp_path / "short.h5"
    _pred(bad, scene, lambda p: p.ego_flow()[:10])
    _one_line_error(
        run("plot", sim_scene, "--pred", bad, "--out", tmp_path / "x.png"),
        "predictions of another scene?",
    )
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5")
    _one_line_error(
        run("plot", sim_scene, "--pred", junk, "--out", tmp_path / "y.png"),
        "not a readable predictions file",
    )
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "y.png").exists()


def test_instances_picture(sim_scene, tmp_path):
    scene = open_scene(sim_scene)
    pred = tmp_path / "pred.h5"
    _pred(pred, scene, lambda p: p.frame0.flow)
    out = tmp_path / "inst.png"
    res = run("plot", sim_scene, "--frame", 0, "--pred", pred, "--instances", "--out", out)
    assert res.returncode == 0, res.stderr
    assert out.read_bytes()[:4] == b"\x89PNG"
    _one_line_error(
        run("plot", sim_scene, "--instances", "--out", tmp_path / "z.png"), "needs --pred"
    )
    assert not (tmp_path / "z.png").exists()


def test_every_category_in_the_legend_has_a_colour_of_its_own():
    from semanticflow_core.categories import AV2_CATEGORIES, INDEX
    from workbench.plots import _COLOURS, category_colour

    def colour(name):
        return _COLOURS.get(name) or category_colour(INDEX[name])

    # these three shared the "other" green before
    assert len({colour(n) for n in ("BOLLARD", "CONSTRUCTION_CONE", "MOTORCYCLE")}) == 3
    unlisted = [n for n in AV2_CATEGORIES if n not in _COLOURS]
    assert len({colour(n) for n in unlisted}) == len(unlisted)
