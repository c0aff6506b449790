"""Instances of the foreground, grouped by distance and flow: known groupings by hand."""

import numpy as np
import pytest

from semanticflow_core.errors import InputError
from semanticflow_core.model.instances import InstanceConfig, instance_scores, instances_of


def _block(rng, x, y, n=80):
    """n points in a 2 x 1 x 1 m block with its corner at (x, y, 0): about 0.3 m apart, so
    one block is one connected piece at the default link distance."""
    return rng.uniform(0, 1, (n, 3)) * [2.0, 1.0, 1.0] + [x, y, 0.0]


def test_two_cars_far_apart_are_two_instances_and_the_background_none():
    rng = np.random.default_rng(0)
    wall, car_a, car_b = _block(rng, 0, 5, 200), _block(rng, 0, 0), _block(rng, 10, 0)
    pts = np.concatenate([wall, car_a, car_b])
    flow = np.tile([1.0, 0.0, 0.0], (len(pts), 1))
    fg = np.r_[np.zeros(200, bool), np.ones(160, bool)]
    inst = instances_of(pts, flow, fg, 0.1)
    np.testing.assert_array_equal(inst[:200], 0)  # the wall is background, 3 m away or not
    np.testing.assert_array_equal(inst[200:280], 1)  # numbered by their first point
    np.testing.assert_array_equal(inst[280:], 2)


def test_side_by_side_cars_split_only_when_their_flows_differ():
    rng = np.random.default_rng(1)
    pts = np.concatenate([_block(rng, 0, 0), _block(rng, 0, 1.5)])  # 0.5 m apart
    fg = np.ones(len(pts), bool)
    same = np.tile([1.0, 0.0, 0.0], (len(pts), 1))
    assert set(instances_of(pts, same, fg, 0.1)) == {1}
    # Oncoming traffic: the flows differ by 2 m in 0.1 s, above 3 m/s x 0.1 s.
    opposite = same.copy()
    opposite[80:] *= -1
    inst = instances_of(pts, opposite, fg, 0.1)
    assert len(set(inst[:80])) == 1 and len(set(inst[80:])) == 1 and inst[0] != inst[80]
    # 0.25 m in 0.1 s (2.5 m/s) is below the limit, 0.25 m in 0.05 s (5 m/s) above it.
    near = same.copy()
    near[80:] += [0.25, 0.0, 0.0]
    assert set(instances_of(pts, near, fg, 0.1)) == {1}
    assert set(instances_of(pts, near, fg, 0.05)) == {1, 2}


def _grid_block(x, y):
    """A 2 x 1 x 1 m block of points 0.25 m apart, corner (x, y, 0): each 0.5 m cube of it
    holds points centred in the cube, so the cube centres are known exactly."""
    g = np.arange(0.125, 2.0, 0.25)
    xs, ys, zs = np.meshgrid(g, g[:4], g[:4], indexing="ij")
    return np.stack([xs.ravel() + x, ys.ravel() + y, zs.ravel()], 1)


@pytest.mark.parametrize("y, near", [(5.0, True), (30.0, False)])
def test_the_link_grows_with_range(y, near):
    # Two blocks 1 m apart moving alike: their facing cubes' centres are 1.5 m apart, within
    # the fixed 2 m link. With the link at 0.1 m per metre of range, between 1 and 2 m, it
    # is 1 m at 5-6 m from the sensor (two instances) and 2 m at 30 m (one).
    pts = np.concatenate([_grid_block(0.0, y), _grid_block(3.0, y)])
    flow = np.tile([1.0, 0.0, 0.0], (len(pts), 1))
    fg = np.ones(len(pts), bool)
    assert set(instances_of(pts, flow, fg, 0.1)) == {1}
    cfg = InstanceConfig(link_per_m=0.1, link_min_m=1.0)
    inst = instances_of(pts, flow, fg, 0.1, cfg)
    expected = np.repeat([1, 2], 128) if near else np.ones(256)
    np.testing.assert_array_equal(inst, expected)


def test_small_groups_are_dropped():
    rng = np.random.default_rng(2)
    pts = np.concatenate([_block(rng, 0, 0, 60), _block(rng, 20, 0, 49)])
    flow = np.zeros_like(pts)
    fg = np.ones(len(pts), bool)
    np.testing.assert_array_equal(
        instances_of(pts, flow, fg, 0.1), np.r_[np.ones(60), 0 * pts[60:, 0]]
    )
    fg[:11] = False  # 49 foreground points left in the first block: too few
    assert not instances_of(pts, flow, fg, 0.1).any()
    assert set(instances_of(pts, flow, fg, 0.1, InstanceConfig(min_points=10))) == {0, 1, 2}


def test_instance_scores_are_the_mean_foreground_probability():
    inst = np.array([0, 1, 1, 2, 0])
    fg = np.array([0.2, 0.9, 0.5, 0.4, 0.0], np.float32)
    np.testing.assert_allclose(instance_scores(inst, fg), [0.8, 0.7, 0.7, 0.4, 1.0], atol=1e-6)


def test_nonsense_config_is_refused():
    with pytest.raises(InputError, match="link_m"):
        InstanceConfig(link_m=0.0)
    with pytest.raises(InputError, match="max_speed_diff_mps"):
        InstanceConfig(max_speed_diff_mps=0.0)
