"""The coarse ψ on the real KITTI sweeps of ../shared: frame 0 must not be half dynamic.

The ratio test once searched t+1's non-ground points only. Frame 0's ground mask is
smaller than frame 1's (48.4 % of the points against 52.0 %), so frame 0's low static
points, whose neighbours frame 1 counts as ground, found none near them: 12 % of its
non-ground points failed the test, and the vote spread that to 49 %. A teacher that
marks a parked street half dynamic teaches the network to move it."""

import numpy as np

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.dynamic import in_range, ratio_values
from semanticflow_core.coarse.ground import ground_mask
from semanticflow_core.coarse.pipeline import label_scene
from semanticflow_core.data import open_scene
from semanticflow_core.data.kitti import convert_kitti
from tests.conftest import kitti_first_sweeps


def test_kitti_frame_0_is_not_taught_as_dynamic(kitti_seq, tmp_path):
    out = tmp_path / "k.h5"
    convert_kitti(kitti_first_sweeps(kitti_seq, tmp_path / "k"), out)
    cfg = CoarseConfig()
    with open_scene(out) as scene:
        pair = scene.pair(0)
        g0, g1 = ground_mask(pair.frame0, cfg.ground), ground_mask(pair.frame1, cfg.ground)
        ng = pair.frame0.points[~g0]
        keep = in_range(ng, cfg.dynamic)
        tau = cfg.dynamic.ratio_tau
        alone = ratio_values(ng, pair.ego_motion, pair.frame1.points[~g1]) > tau
        every = ratio_values(ng, pair.ego_motion, pair.frame1.points) > tau
        # the mechanism: against t+1's non-ground points alone, 12 % fail; against all, 4 %
        assert (alone & keep).mean() > 0.10 and (every & keep).mean() < 0.06
        labels = list(label_scene(scene, cfg))
    shares = [lab.dufo[~lab.ground].mean() for lab in labels]
    # every frame, frame 0 included, below 2 % dynamic (measured 1.1, 0.9, 1.1 %; 49 % before)
    assert max(shares) < 0.02, shares
    assert np.isfinite(shares).all()
