"""Sanity warnings on labels, by hand: each check's measurement on a frame built for it,
each warning's line and threshold edge, and the lines ``label`` keeps in the sidecar and
prints."""

import dataclasses
import math

import h5py
import numpy as np
import pytest

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.labels_file import open_labels, write_labels
from semanticflow_core.coarse.pipeline import FrameLabels
from semanticflow_core.coarse.sanity import (
    FrameSanity,
    SanityConfig,
    frame_sanity,
    frame_warnings,
    scene_warnings,
)
from semanticflow_core.data import open_scene
from semanticflow_core.data.scene import SceneWriter
from tests.conftest import toy_frame


def _labels(dufo, ground, source="icp", fitness=0.8, ts=0):
    n = len(dufo)
    z = np.zeros(n, np.int32)
    return FrameLabels(
        ts, np.asarray(ground, bool), np.asarray(dufo, np.uint8), z, z, np.eye(4), source,
        fitness, 0.01,
    )  # fmt: skip


def test_frame_sanity_measures_by_hand():
    # 6 points: 2 ground (both dynamic: not counted), 4 non-ground of which 1 dynamic
    dufo = [1, 1, 1, 0, 0, 0]
    ground = [True, True, False, False, False, False]
    pts = np.array(
        [[0, 0, 0], [2.5, 1.25, 0], [-2.5, -1.25, 1], [2.51, 0, 1], [0, -1.26, 1], [10, 3, 1]],
        np.float32,
    )  # points 0-2 in the box (its edges count), 3 and 4 just outside
    got = frame_sanity(4, pts, _labels(dufo, ground))
    assert got == FrameSanity(4, 0.25, 3, 0.8)
    # ICP's fitness only where ICP estimated the motion
    assert math.isnan(frame_sanity(4, pts, _labels(dufo, ground, source="pose")).icp_fitness)
    assert math.isnan(frame_sanity(0, pts[:2], _labels(dufo[:2], ground[:2])).dynamic_share)


def _f(i, share=0.05, box=0, fit=0.8):
    return FrameSanity(i, share, box, fit)


TEN_HZ = [k * 100_000_000 for k in range(5)]


def test_a_healthy_scene_has_no_warning():
    frames = [_f(i) for i in range(5)]
    assert scene_warnings(TEN_HZ, frames) == []
    # the thresholds themselves pass: more than, under
    edge = SanityConfig()
    at_edge = [_f(0, edge.max_dynamic_share, edge.max_ego_box_points, edge.min_icp_fitness)]
    assert scene_warnings(TEN_HZ[:1], at_edge) == []


def test_each_check_gives_its_line():
    two_hz = [k * 500_000_000 for k in range(5)]
    (line,) = scene_warnings(two_hz, [_f(i) for i in range(5)])
    assert line.startswith("the frame interval is 0.5 s (2 Hz), far from the 0.1 s")
    frames = [_f(0, share=0.69), _f(1), _f(2, share=0.51), _f(3), _f(4)]
    (line,) = scene_warnings(TEN_HZ, frames)  # not named again as outliers
    assert "over 50% of the non-ground points dynamic in 2 of 5 frames" in line
    assert "(frames 0, 2; worst frame 0: 69%)" in line
    # KITTI frame 0 before its fix: 49 % against a median of 1 %
    frames = [_f(0, share=0.49)] + [_f(i, share=0.01 * i) for i in range(1, 5)]
    (line,) = scene_warnings(TEN_HZ, frames)
    assert line.startswith("ψ marks far more of the non-ground points dynamic in 1 of 5")
    assert "than the scene's median of 3.0% (frames 0; worst frame 0: 49%)" in line
    # the simulator's busy street: 36-49 % everywhere is traffic, not a bug
    busy = [_f(i, share=s) for i, s in enumerate([0.36, 0.38, 0.41, 0.45, 0.49])]
    assert scene_warnings(TEN_HZ, busy) == []
    # 3x the median but under the floor: quiet scenes vary
    quiet = [_f(0, share=0.12)] + [_f(i, share=0.02) for i in range(1, 5)]
    assert scene_warnings(TEN_HZ, quiet) == []
    frames = [_f(i, box=8512 if i == 3 else 0) for i in range(5)]
    (line,) = scene_warnings(TEN_HZ, frames)
    assert "in 1 of 5 frames (up to 8,512 in frame 3)" in line and "--ego-box" in line
    frames = [_f(0, fit=0.12), _f(1, fit=float("nan")), _f(2), _f(3), _f(4)]
    (line,) = scene_warnings(TEN_HZ, frames)
    assert "under 0.3 in 1 of 5 frames (frames 0; 0.12 in frame 0)" in line
    everything = scene_warnings(two_hz, [_f(0, 0.9, 9000, 0.1), _f(1, 0.01), _f(2, 0.01)])
    assert len(everything) == 4  # the 90 % frame is named once, by the absolute check


def test_a_stricter_config_moves_the_threshold():
    frames = [_f(0, share=0.2)]
    assert scene_warnings(TEN_HZ[:1], frames) == []
    assert len(scene_warnings(TEN_HZ[:1], frames, SanityConfig(max_dynamic_share=0.1))) == 1
    quiet = [_f(0, share=0.12)] + [_f(i, share=0.02) for i in range(1, 5)]
    assert len(scene_warnings(TEN_HZ, quiet, SanityConfig(outlier_min_share=0.1))) == 1


def _two_hz_scene(path, n=400):
    """Three frames at 2 Hz, with 600 points in the ego box (a car's own returns)."""
    with SceneWriter(path) as w:
        for i in range(3):
            f = toy_frame(i * 500_000_000, n, seed=i)
            rng = np.random.default_rng(i)
            own = rng.uniform([-2, -1, 0.5], [2, 1, 1.5], (600, 3)).astype(np.float32)
            pts = np.concatenate([f.points, own])
            w.add(
                toy_frame(
                    i * 500_000_000, len(pts), seed=i, points=pts, ground_mask=pts[:, 2] < -10
                ),
                ego_motion=np.eye(4),
            )
    return path


def test_write_labels_keeps_the_warnings_in_the_sidecar(tmp_path):
    scene = open_scene(_two_hz_scene(tmp_path / "s.h5"))
    labels = []
    for i, ts in enumerate(scene.timestamps):
        n = scene.num_points(i)
        labels.append(_labels(np.ones(n), np.zeros(n), ts=ts))  # everything dynamic
    write_labels(tmp_path / "s.labels.h5", scene, labels, CoarseConfig())
    lines = open_labels(tmp_path / "s.labels.h5").warnings
    assert len(lines) == 4
    assert lines[0].startswith("the frame interval is 0.5 s")
    assert "100%" in lines[1] and "3 of 3 frames" in lines[1]
    assert "up to 6" in lines[2] and "ego vehicle's box" in lines[2]
    # and the data's conventions (data/conventions.py): this toy's points have no ground
    # near z = 0
    assert lines[3].startswith("the ground lies at z = ") and "--sensor-height" in lines[3]


def test_an_older_sidecar_has_no_warnings(tmp_path):
    scene = open_scene(_two_hz_scene(tmp_path / "s.h5"))
    n = [scene.num_points(i) for i in range(3)]
    labels = [
        _labels(np.zeros(k), np.zeros(k), ts=t) for k, t in zip(n, scene.timestamps, strict=True)
    ]
    write_labels(tmp_path / "s.labels.h5", scene, labels, CoarseConfig())
    with h5py.File(tmp_path / "s.labels.h5", "r+") as f:
        del f.attrs["warnings"]
    assert open_labels(tmp_path / "s.labels.h5").warnings == []


def test_label_prints_the_warnings(tmp_path, capsys):
    from workbench.cli import main

    path = _two_hz_scene(tmp_path / "nus.h5")
    assert main(["label", str(path)]) == 0
    sidecar = tmp_path / "nus.labels.h5"
    mine = f"semanticflow: warning: {sidecar}: "
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith(mine)]
    assert err[0] == (
        f"semanticflow: warning: {sidecar}: the frame interval is 0.5 s (2 Hz), far from the "
        "0.1 s the model was trained on: every motion it sees is scaled by as much"
    )
    assert any("ego vehicle's box in 3 of 3 frames" in ln for ln in err)
    # an up-to-date sidecar says them again
    assert main(["label", str(path)]) == 0
    again = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith(mine)]
    assert again == err


@pytest.mark.parametrize("bad", [{"max_dynamic_share": 0.0}, {"max_ego_box_points": -1}])
def test_nonsense_thresholds_are_refused(bad):
    from semanticflow_core.errors import InputError

    with pytest.raises(InputError, match="SanityConfig"):
        SanityConfig(**bad)


def test_frame_warnings_name_the_frame_s_own_figures():
    assert frame_warnings(_f(0), 0.1) == []
    lines = frame_warnings(_f(3, share=0.59, box=612, fit=0.12), 0.5)
    assert lines == [
        "0.5 s to the next frame, far from the 0.1 s the model knows",
        "ψ marks 59% of the non-ground points dynamic (over 50%): the labels are likely wrong",
        "612 points in the ego vehicle's box (over 500): its own returns?",
        "ICP's inlier share is 0.12 (under 0.3): the ego motion is suspect",
    ]
    assert frame_warnings(_f(3, share=0.59)) == [lines[1]]  # the last frame: no interval


def test_the_rerun_frame_document_shows_them(sim_scene):
    from semanticflow_core.coarse.config import CoarseConfig as C
    from semanticflow_core.inspect import inspect_scene
    from workbench.rerun_log.logger import frame_markdown

    with open_scene(sim_scene) as scene:
        (state,) = inspect_scene(scene, [0], C())
    assert state.warnings == []
    assert "Label warning" not in frame_markdown(state)
    strict = frame_sanity(0, state.pair.frame0.points, state.labels)
    assert 0.3 < strict.dynamic_share < 0.5  # the simulated street's traffic: no warning
    all_dynamic = dataclasses.replace(state.labels, dufo=np.ones_like(state.labels.dufo))
    state = dataclasses.replace(state, labels=all_dynamic)
    doc = frame_markdown(state)
    assert "**Label warning:** ψ marks 100% of the non-ground points dynamic" in doc
