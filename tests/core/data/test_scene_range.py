"""`SceneRange.pairs`: a range of n frames gives n - 1 pairs; one frame gives none."""

import pytest

from semanticflow_core.data import open_scene
from semanticflow_core.data.scene_range import SceneRange
from semanticflow_core.errors import InputError
from tests.conftest import write_toy_scene


def test_pairs_of_a_range(tmp_path):
    with open_scene(write_toy_scene(tmp_path / "s.h5", frames=4, n=10)) as s:
        two = list(SceneRange(s, 1, 3).pairs())
        assert [(p.frame0.timestamp_ns, p.frame1.timestamp_ns) for p in two] == [
            (100_000_000, 200_000_000)
        ]
        three = list(SceneRange(s, 1, 4).pairs())
        assert [p.frame1.timestamp_ns for p in three] == [200_000_000, 300_000_000]
        with pytest.raises(InputError, match="the frame range has only one frame"):
            list(SceneRange(s, 2, 3).pairs())
