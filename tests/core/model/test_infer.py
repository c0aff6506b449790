"""Inference without poses takes F_ego from the coarse stage (Algorithm 2), not from ICP
over every point."""

import dataclasses

import h5py
import numpy as np
import pytest
import torch

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.ego import icp_ego_motion
from semanticflow_core.coarse.pipeline import label_scene
from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.errors import InputError
from semanticflow_core.geometry import inv_se3, transform_points
from semanticflow_core.model import MODEL_PRESETS, SemanticFlowNet
from semanticflow_core.model.infer import infer_scene, predict_pair


def _without_poses(src, dst, frames=3):
    with open_scene(src) as scene, SceneWriter(dst) as w:
        for i in range(frames):
            w.add(dataclasses.replace(scene.frame(i), pose=None))
    return dst


def test_inference_without_poses_uses_the_coarse_ego_motion(sim_scene, tmp_path):
    path = _without_poses(sim_scene, tmp_path / "noposes.h5")
    torch.manual_seed(0)
    model = SemanticFlowNet(MODEL_PRESETS["tiny"]).eval()  # zero flow head: F = F_ego
    cfg = CoarseConfig()
    with open_scene(path) as scene:
        with pytest.raises(InputError, match="no ego motion"):
            predict_pair(model, scene.pair(0), 32.0, True)
        want = [lab.ego_motion for lab in label_scene(scene, cfg)][:-1]
        infer_scene(model, scene, tmp_path / "pred.h5", 32.0, True, {}, coarse=cfg)
        frames = [scene.frame(i) for i in range(3)]
    with open_scene(sim_scene) as truth:
        true_motion = [truth.pair(i).ego_motion for i in range(2)]
    with h5py.File(tmp_path / "pred.h5", "r") as f:
        groups = [f[k] for k in sorted(f)]
        for i, g in enumerate(groups):
            # (open3d's threads make ICP differ in the last bits between runs)
            np.testing.assert_allclose(g["ego_motion"][()], want[i], atol=1e-9)
            p = frames[i].points
            np.testing.assert_allclose(g["flow"][()], transform_points(want[i], p) - p, atol=1e-5)
            # The coarse estimate is near the truth; ICP over every point is a different one.
            err = inv_se3(true_motion[i]) @ want[i]
            assert np.linalg.norm(err[:3, 3]) < 0.05
            every = icp_ego_motion(frames[i].points, frames[i + 1].points, cfg.ego).transform
            assert not np.allclose(every, want[i])


def test_refine_rigid_changes_only_moving_instances(sim_scene, tmp_path):
    from pathlib import Path

    from semanticflow_core.model.refine import RefineConfig
    from semanticflow_core.train.checkpoint import load_model

    ckpt = Path(__file__).resolve().parents[3] / "checkpoints" / "tiny.pt"
    model, cfg, _ = load_model(ckpt)
    with open_scene(sim_scene) as scene:
        infer_scene(model, scene, tmp_path / "raw.h5", cfg.data.range_m, True, {})
        infer_scene(
            model, scene, tmp_path / "rigid.h5", cfg.data.range_m, True, {}, refine=RefineConfig()
        )
    with h5py.File(tmp_path / "raw.h5") as a, h5py.File(tmp_path / "rigid.h5") as b:
        changed = 0
        for k in a:
            diff = np.linalg.norm(a[k]["flow"][()] - b[k]["flow"][()], axis=1) > 0
            inst = a[k]["instance"][()]
            np.testing.assert_array_equal(inst, b[k]["instance"][()])
            assert not diff[inst == 0].any()  # points in no moving instance keep theirs
            changed += int(diff.sum())
        assert changed > 0


def test_written_instances_group_the_mask_heads_foreground(sim_scene, tmp_path):
    from pathlib import Path

    from semanticflow_core.model.instances import InstanceConfig, instances_of
    from semanticflow_core.train.checkpoint import load_model

    ckpt = Path(__file__).resolve().parents[3] / "checkpoints" / "tiny.pt"
    model, cfg, _ = load_model(ckpt)
    with open_scene(sim_scene) as scene:
        infer_scene(model, scene, tmp_path / "p.h5", cfg.data.range_m, True, {})
        pair = next(iter(scene.pairs()))
        p = predict_pair(model, pair, cfg.data.range_m, True)
        with h5py.File(tmp_path / "p.h5") as f:
            g = f[str(pair.frame0.timestamp_ns)]
            inst, flow, score = g["instance"][()], g["flow"][()], g["instance_score"][()]
    assert inst.max() >= 1  # the scene's moving cars
    # Foreground is L_BF's p_fg = 1 - sigmoid(m0) > 0.5 on the points the network saw.
    p_fg = 1 - torch.sigmoid(p.output.logits[:, 0]).numpy()
    fg = np.zeros(len(inst), bool)
    fg[p.seen] = p_fg > 0.5
    assert not inst[~fg].any() and not inst[pair.frame0.ground_mask].any()
    np.testing.assert_array_equal(inst, instances_of(pair.frame0.points, flow, fg, pair.dt_s))
    assert (np.bincount(inst)[1:] >= InstanceConfig().min_points).all()
    # An instance's score is the mean p_fg of its points.
    k = inst == 1
    full = np.zeros(len(inst), np.float32)
    full[p.seen] = p_fg
    np.testing.assert_allclose(score[k], full[k].mean(), rtol=1e-5)


def _shifted(pair, dz):
    """The pair with every point dz higher in its ego frame, poses to match."""
    from semanticflow_core.data.frame import FramePair
    from semanticflow_core.geometry import make_se3

    up = make_se3(np.eye(3), np.array([0.0, 0.0, dz]))  # shifted ego <- ego
    f = [
        dataclasses.replace(
            fr,
            points=(fr.points + np.float32([0, 0, dz])).astype(np.float32),
            pose=fr.pose @ inv_se3(up),
        )
        for fr in (pair.frame0, pair.frame1)
    ]
    return FramePair.from_frames(*f)


@pytest.mark.parametrize("ref", ["ground", "ego"])
def test_a_vertically_shifted_pair_gets_the_same_flow(sim_scene, ref):
    """Heights from the ground: the same street 2 m lower or 1.7 m higher in the ego frame
    (the real AV2 pair's ground is 1.67 m off its origin) gets the same flow within 1 cm;
    measured from the ego origin (checkpoints made before height_ref), it does not."""
    torch.manual_seed(0)
    net = SemanticFlowNet(dataclasses.replace(MODEL_PRESETS["tiny"], height_ref=ref)).eval()
    for p in net.flow_head.parameters():  # an untrained head would give F_ego everywhere
        torch.nn.init.normal_(p, std=0.2)
    from semanticflow_core.coarse.ground import ground_mask
    from semanticflow_core.data.frame import FramePair

    with open_scene(sim_scene) as scene:
        pair = scene.pair(0)
    # a stored ground mask, as AV2 scenes have (the grid fallback's own is shift-invariant
    # up to float rounding at its 0.25 m edge)
    fixed = [
        dataclasses.replace(f, ground_mask=ground_mask(f, CoarseConfig().ground))
        for f in (pair.frame0, pair.frame1)
    ]
    pair = FramePair.from_frames(*fixed)
    base = predict_pair(net, pair, 32.0, True)
    worst = 0.0
    for dz in (-2.0, 1.7):
        moved = predict_pair(net, _shifted(pair, dz), 32.0, True)
        assert np.array_equal(moved.seen, base.seen)  # the scene's ground mask, unshifted
        worst = max(worst, float(np.abs(moved.flow - base.flow).max()))
    if ref == "ground":
        assert worst < 0.01
    else:
        assert worst > 0.02  # the flow depended on the frame's height
