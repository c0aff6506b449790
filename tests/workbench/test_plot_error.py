"""``plot --pred``: the error picture of a predictions file, and its refusals."""

import h5py
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import to_hex

from semanticflow_core.data import open_scene
from semanticflow_core.eval.objects import dynamic_objects
from tests.pixels import count, rgb
from tests.workbench.test_cli import _one_line_error, run

MISSED, FOUND, EGO = "#1f77b4", "#2ca02c", "#ff00ff"  # workbench/plots.py error_png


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
    truth = tmp_path / "pred_gt.h5"
    _pred(truth, scene, lambda p: p.frame0.flow)
    right = tmp_path / "err_gt.png"
    assert run("plot", sim_scene, "--frame", 1, "--pred", truth, "--out", right).returncode == 0
    # The ego flow as prediction misses every moving point: the confusion panel (right
    # half) is full of "missed" blue (363 pixels measured), where the true flow leaves
    # only the legend's marker (37) and its EPE panel (left half) holds no such colour.
    ego_img, gt_img = rgb(out), rgb(right)
    assert count(ego_img, MISSED, (0.5, 1)) > 250 and count(gt_img, MISSED, (0.5, 1)) < 60
    assert count(ego_img, MISSED, (0, 0.5)) == 0
    assert count(ego_img, EGO, (0, 0.5)) > 40 and count(ego_img, EGO, (0.5, 1)) > 40  # ego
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
    # Three panels: the true moving objects, the label (all 0 here), the instances (none:
    # the file has no 'instance', so its label). Ids coloured by tab20: its strong colours
    # (even slots, but grey) differ from the grey of "none" (214 pixels measured).
    ids = np.unique(dynamic_objects(scene.pair(0)))
    colours = [to_hex(plt.get_cmap("tab20")(i % 20)) for i in ids[1:] if i % 20 in range(0, 13, 2)]
    img = rgb(out)
    panel = [sum(count(img, c, (k / 3, (k + 1) / 3)) for c in colours) for k in range(3)]
    assert len(colours) >= 4 and panel[0] > 150 and panel[1] == 0 and panel[2] == 0, panel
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
