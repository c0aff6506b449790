"""The labels' sanity warnings where a user looks: the tune app above its figures, the
Viser viewer's metrics panel, and the tune app's computation."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.data import open_scene
from semanticflow_core.inspect import inspect_scene
from tests.core.coarse.test_sanity import _two_hz_scene

pytest.importorskip("streamlit")

REPO = Path(__file__).resolve().parents[2]
APP = REPO / "workbench" / "tune" / "app.py"


def test_the_tune_computation_carries_the_warnings(tmp_path, sim_scene):
    from workbench.tune import compute

    res = compute.evaluate(_two_hz_scene(tmp_path / "nus.h5"), 0, 3, CoarseConfig())
    assert res.warnings[0].startswith("the frame interval is 0.5 s (2 Hz)")
    assert any("ego vehicle's box in 3 of 3 frames" in w for w in res.warnings)
    assert compute.evaluate(sim_scene, 0, 2, CoarseConfig()).warnings == ()


def test_the_tune_app_shows_them(tmp_path, monkeypatch):
    from streamlit.testing.v1 import AppTest

    _two_hz_scene(tmp_path / "nus.h5")
    monkeypatch.setenv("SEMANTICFLOW_TUNE_DATA", str(tmp_path))
    at = AppTest.from_file(str(APP), default_timeout=120)
    at.run()
    assert not at.exception, at.exception
    shown = [w.value for w in at.warning if w.value.startswith("Label warning: ")]
    assert shown and "the frame interval is 0.5 s (2 Hz)" in shown[0]


def test_the_viewer_panel_shows_them(sim_scene):
    from workbench.viewer.app import _metrics_markdown

    with open_scene(sim_scene) as scene:
        (state,) = inspect_scene(scene, [0], CoarseConfig())
    assert "Label warning" not in _metrics_markdown(state)
    lab = dataclasses.replace(state.labels, dufo=np.ones_like(state.labels.dufo))
    text = _metrics_markdown(dataclasses.replace(state, labels=lab))
    assert text.startswith("**Label warning:** ψ marks 100% of the non-ground points dynamic")
    assert "| metric | value |" in text  # the table still follows
