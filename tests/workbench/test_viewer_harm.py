"""The Viser viewer on a scene with poses and no flow labels: points coloured by
‖F − F_ego‖, and the status panel giving the frame's harm scores (harm.py's figures)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semanticflow_core.data import open_scene
from semanticflow_core.eval.harm import pair_harm
from semanticflow_core.eval.motion import pair_motion
from semanticflow_core.inspect import load_setup
from semanticflow_core.sim import LidarConfig, SimConfig, simulate_scene
from tests.conftest import strip_flow_labels
from workbench import palette
from workbench.viewer import ViewerApp
from workbench.viewer.layers import RESIDUAL

pytest.importorskip("viser")

CKPT = Path(__file__).resolve().parents[2] / "checkpoints" / "tiny.pt"


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    """A light simulated scene, and the same without its flow labels (poses kept)."""
    tmp = tmp_path_factory.mktemp("view_harm")
    sim, bare = tmp / "sim.h5", tmp / "nogt.h5"
    simulate_scene(SimConfig(frames=3, seed=11, lidar=LidarConfig(azimuth_steps=450)), sim)
    strip_flow_labels(sim, bare)
    return sim, bare


def _luminance(rgb: np.ndarray) -> np.ndarray:
    return rgb.astype(np.float64) @ [0.2126, 0.7152, 0.0722]


def test_residual_colours_and_harm_status_without_flow_labels(scenes):
    _, bare = scenes
    with open_scene(bare) as scene, ViewerApp(bare, load_setup(CKPT), frame=0, context=1,
                                              port=0) as app:  # fmt: skip
        for i in (0, 1):
            app.frame_slider.value = i
            st, pair = app.state, scene.pair(i)
            f0 = pair.frame0
            assert st.index == i and not st.has_ground_truth
            assert RESIDUAL in app.colour_by.options and "EPE" not in app.colour_by.options
            d = np.linalg.norm(st.prediction.flow - pair.ego_flow(), axis=1).astype(np.float32)
            app.colour_by.value = RESIDUAL
            cols = app.handles["pc0"].colors
            np.testing.assert_allclose(st.residual, d, atol=1e-5)
            np.testing.assert_array_equal(cols, palette.residual_colours(st.residual))
            # brighter where F is further from F_ego: 0 dark, 0.3 m and more the brightest
            # (on known values: what the model predicts on this frame is the model's affair)
            lum = _luminance(palette.residual_colours(np.float32([0, 0.005, 0.15, 0.3, 0.9])))
            assert lum[0] <= lum[1] < lum[2] < lum[3] == lum[4]
            # the status panel: this frame's harm, as harm.py scores it
            h = pair_harm(f0.points, st.prediction.flow, pair.ego_flow(), f0.ground_mask,
                          st.labels.dufo, st.prediction.instance)  # fmt: skip
            text = app.status.content
            assert "**harm**" in text and f"{h.points} non-ground points" in text
            assert f"median {h.median_m:.3f} m, p90 {h.high_m:.3f} m" in text
            shares = " / ".join(f"{100 * h.share_above(t):.1f} %" for t in (0.05, 0.1, 0.2))
            assert f"above 0.05, 0.1, 0.2 m: {shares}" in text
            assert (
                f"ψ-static moved > 0.1 m: {100 * h.static.share:.1f} % of {h.static.points}" in text
            )
            assert f"predicted instances on ψ-static points: {len(h.instances)}" in text
            assert "| harm/median |" in app.metrics_panel.content
            # and the motion score, as eval/motion.py scores it with the same labels
            m = pair_motion(f0.points, pair.frame1.points, st.prediction.flow, pair.ego_flow(),
                            f0.ground_mask, pair.frame1.ground_mask, st.labels.cluster,
                            st.labels1.dufo, st.prediction.instance)  # fmt: skip
            assert f"**motion** ({len(m.objects)} dynamic objects" in text
            assert f"short of the fit: {100 * m.share_short:.1f} % of {m.points} points" in text
            assert "| motion/share_short |" in app.metrics_panel.content
        app.colour_by.value = "instance"


def test_with_flow_labels_the_colour_stays_and_the_status_has_no_harm(scenes):
    sim, _ = scenes
    with ViewerApp(sim, load_setup(CKPT), frame=0, context=1, port=0) as app:
        assert {RESIDUAL, "EPE"} <= set(app.colour_by.options)
        assert "**harm**" not in app.status.content
        app.colour_by.value = RESIDUAL
        np.testing.assert_array_equal(app.handles["pc0"].colors,
                                      palette.residual_colours(app.state.residual))  # fmt: skip
