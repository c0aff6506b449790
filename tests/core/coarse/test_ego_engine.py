"""The ego-motion engines (``EgoConfig.engine``): known answers and determinism."""

import subprocess
import sys

import numpy as np
import pytest

from semanticflow_core.coarse.config import EgoConfig
from semanticflow_core.coarse.ego import icp_ego_motion
from semanticflow_core.coarse.icp import point_to_plane_icp
from semanticflow_core.data import open_scene
from semanticflow_core.errors import InputError
from semanticflow_core.eval.ego import ego_motion_error
from semanticflow_core.geometry import make_se3, rot_zyx, transform_points

TRUTH = make_se3(rot_zyx(0.02, 0.004, -0.003), np.array([0.8, 0.05, 0.02]))


@pytest.fixture(scope="module")
def pair(sim_scene):
    """The static points of a simulated sweep and the same points moved by ``TRUTH``."""
    f = open_scene(sim_scene).frame(0)
    static = f.points[f.instance_id == 0]
    return static, transform_points(TRUTH, static)


@pytest.mark.parametrize("engine", ["small_gicp", "own"])
@pytest.mark.parametrize("seeded", [False, True])
def test_engine_recovers_a_known_rigid_motion(pair, engine, seeded):
    src, dst = pair
    seed = make_se3(rot_zyx(0.015, 0.0, 0.0), np.array([0.6, 0.0, 0.0])) if seeded else None
    est = icp_ego_motion(src, dst, EgoConfig(engine=engine), init=seed)
    t, r = ego_motion_error(est.transform, TRUTH)
    assert est.source == "icp" and est.fitness > 0.5
    assert t <= 0.02 and r <= 0.1  # issue 29's bar, every pair
    assert t < 0.005 and r < 0.02  # measured: under 1 mm and 0.005° either way


def test_engines_agree_on_a_real_like_pair(sim_scene):
    # Two consecutive simulated sweeps (not the same points moved): the engines land
    # within a few millimetres of each other and of the truth.
    scene = open_scene(sim_scene)
    p = scene.pair(1)
    src = p.frame0.points[p.frame0.instance_id == 0]
    dst = p.frame1.points[p.frame1.instance_id == 0]
    out = {}
    for engine in ("small_gicp", "own"):
        out[engine] = icp_ego_motion(src, dst, EgoConfig(engine=engine)).transform
        t, r = ego_motion_error(out[engine], p.ego_motion)
        assert t <= 0.02 and r <= 0.1, engine
    t, r = ego_motion_error(out["small_gicp"], out["own"])
    assert t < 0.005 and r < 0.02


def test_one_thread_repeats_to_the_bit(pair):
    src, dst = pair
    cfg = EgoConfig(threads=1)
    assert cfg.engine == "small_gicp"  # the default
    a = icp_ego_motion(src, dst, cfg)
    b = icp_ego_motion(src, dst, cfg)
    assert a.transform.tobytes() == b.transform.tobytes()
    assert (a.fitness, a.rmse) == (b.fitness, b.rmse)


def test_one_thread_repeats_to_the_bit_in_another_process(pair, tmp_path):
    src, dst = pair
    np.save(tmp_path / "src.npy", src)
    np.save(tmp_path / "dst.npy", dst)
    code = (
        "import sys, numpy as np; "
        "from semanticflow_core.coarse.config import EgoConfig; "
        "from semanticflow_core.coarse.ego import icp_ego_motion; "
        "d = sys.argv[1]; "
        "e = icp_ego_motion(np.load(d + '/src.npy'), np.load(d + '/dst.npy'), EgoConfig()); "
        "sys.stdout.write(e.transform.tobytes().hex())"
    )
    here = icp_ego_motion(src, dst, EgoConfig()).transform.tobytes().hex()
    there = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, check=True
    ).stdout
    assert there == here


def test_more_threads_give_the_same_motion_to_far_below_a_millimetre(pair):
    src, dst = pair
    one = icp_ego_motion(src, dst, EgoConfig(threads=1)).transform
    two = icp_ego_motion(src, dst, EgoConfig(threads=2)).transform
    t, r = ego_motion_error(two, one)
    assert t < 1e-6 and r < 1e-5


def test_workers_do_not_change_the_kd_tree_answers(pair):
    # The finest level's queries split over threads: scipy answers each point alone.
    src, dst = pair
    normals = np.tile([0.0, 0.0, 1.0], (len(dst), 1))
    args = (src[::7].astype(np.float64), dst.astype(np.float64), normals, np.eye(4), 1.0)
    a = point_to_plane_icp(*args, 0.3, 5, 1e-6, workers=1)
    b = point_to_plane_icp(*args, 0.3, 5, 1e-6, workers=2)
    assert a.transform.tobytes() == b.transform.tobytes()


def test_step_rule_ends_a_level_sooner_within_its_tolerance(pair):
    src, dst = pair
    full = icp_ego_motion(src, dst, EgoConfig(engine="own"))
    early = icp_ego_motion(src, dst, EgoConfig(engine="own", step_converged=1e-4))
    t, r = ego_motion_error(early.transform, full.transform)
    assert t < 0.002 and r < 0.01


def test_unknown_engine_is_refused():
    with pytest.raises(InputError, match="must be one of small_gicp, own"):
        EgoConfig(engine="kiss_icp")
    with pytest.raises(InputError, match="EgoConfig.threads"):
        EgoConfig(threads=0)


def test_small_gicp_does_not_walk_off_to_the_rings_with_every_point(tmp_path):
    # Seed 9103's road pitches the ego by 0.2-0.3° a frame. With every point and every
    # target, our three levels walk off the true motion to align the far rings (0.15-0.29°;
    # the coarse levels' wide kernels match ring to ring). small_gicp's GICP, then our
    # finest level, stays on it (measured 0.015°); the 40 m limit and the surface test
    # keep both within 0.03°.
    from semanticflow_core.sim import SimConfig, simulate_scene

    path = tmp_path / "s.h5"
    simulate_scene(SimConfig(frames=3, seed=9103), path)
    scene = open_scene(path)
    pair, nxt = scene.pair(1), scene.frame(2)
    src = pair.frame0.points[pair.frame0.instance_id == 0]
    dst = nxt.points[nxt.instance_id == 0]
    every = dict(max_range_m=1000.0, min_planarity=0.0, source_every=1)
    err = {}
    for engine in ("own", "small_gicp"):
        for name, cfg in (("every", EgoConfig(engine=engine, **every)), ("default", None)):
            cfg = cfg or EgoConfig(engine=engine)
            est = icp_ego_motion(src, dst, cfg, init=pair.ego_motion)
            err[engine, name] = ego_motion_error(est.transform, pair.ego_motion)
    assert err["own", "every"][1] > 0.15
    assert err["small_gicp", "every"][1] < 0.03
    for engine in ("own", "small_gicp"):
        t, r = err[engine, "default"]
        assert r < 0.03 and t < 0.005, engine
