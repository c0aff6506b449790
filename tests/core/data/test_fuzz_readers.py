"""Property-based tests of the scene reader: whatever a file holds, opening it, counting
its points, reading its frames and pairs, and summarising it (``info``) either work or
raise one :class:`InputError` naming the file; never another exception.

The examples this found are kept as regular tests in ``test_scene.py``.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis", reason="needs hypothesis (pip install -e '.[dev]')")
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from semanticflow_core.data import open_scene  # noqa: E402
from semanticflow_core.data.summary import summarize  # noqa: E402
from semanticflow_core.errors import InputError  # noqa: E402
from tests.conftest import fuzz  # noqa: E402

KEYS = ("lidar", "pose", "ground_mask", "intensity", "sensor_pose", "flow", "flow_is_valid",
        "flow_category_indices", "flow_instance_id", "ego_motion", "extra")  # fmt: skip
SPECIAL = (0.0, 1.0, -1.0, np.nan, np.inf, -np.inf, 1e30, -1e30, 3.4e38)


@st.composite
def arrays(draw, n: int):
    """A dataset's value: mostly the right length ``n``, any rank, dtype and values."""
    rank = draw(st.sampled_from([0, 1, 1, 2, 2, 3]))
    dims = [draw(st.sampled_from([n, n, 0, 1, 3, 4, n + 1])) for _ in range(rank)]
    if rank == 2 and draw(st.booleans()):
        dims[1] = draw(st.sampled_from([3, 4]))
    kind = draw(st.sampled_from(["f4", "f8", "i4", "u1", "?", "S"]))
    size = int(np.prod(dims)) if dims else 1
    if kind == "S":
        return np.bytes_(draw(st.binary(max_size=8)))
    vals = draw(st.lists(st.sampled_from(SPECIAL), min_size=size, max_size=size))
    with np.errstate(all="ignore"):
        return np.array(vals, dtype="f8").reshape(dims).astype(kind)


@st.composite
def scene_files(draw):
    frames = []
    for _ in range(draw(st.integers(1, 3))):
        n = draw(st.integers(1, 5))
        keys = draw(st.sets(st.sampled_from(KEYS), max_size=6))
        if draw(st.integers(0, 3)):  # mostly a plausible lidar, to reach the other checks
            pts = draw(st.lists(st.sampled_from(SPECIAL[:3]), min_size=3 * n, max_size=3 * n))
            data = {"lidar": np.array(pts, np.float32).reshape(n, 3)}
            keys.discard("lidar")
        else:
            data = {}
        data.update({k: draw(arrays(n)) for k in keys})
        frames.append(data)
    names = draw(st.sampled_from(["increasing", "equal", "decreasing", "junk"]))
    return frames, names


def _write(path, frames, names):
    stamps = {"increasing": [10 + i for i in range(len(frames))], "equal": [7] * len(frames),
              "decreasing": [99 - i for i in range(len(frames))]}  # fmt: skip
    with h5py.File(path, "w") as f:
        for i, data in enumerate(frames):
            name = f"x{i}" if names == "junk" else str(stamps[names][i])
            if name in f:
                continue  # equal timestamps: HDF5 keeps one group per name
            g = f.create_group(name)
            for k, v in data.items():
                g.create_dataset(k, data=v)


@fuzz(300)
@given(scene_files())
def test_any_scene_file_reads_or_fails_with_one_input_error(tmp_path, case):
    frames, names = case
    path = tmp_path / "fuzz.h5"
    _write(path, frames, names)
    try:
        with open_scene(path) as scene:
            for i in range(len(scene)):
                scene.num_points(i)
                frame = scene.frame(i)
                assert frame.points.shape == (frame.num_points, 3)
                assert np.isfinite(frame.points).all()
            if scene.num_pairs:
                for pair in scene.pairs():
                    if pair.ego_motion is not None:
                        assert np.isfinite(pair.ego_motion).all()
            summarize(scene)
    except InputError as e:
        assert str(path) in str(e), e


LABEL_KEYS = ("dufo", "cluster", "ground", "cluster_raw", "ego_motion", "ego_source",
              "icp_fitness", "icp_rmse")  # fmt: skip


@st.composite
def label_files(draw):
    frames = []
    for _ in range(draw(st.integers(1, 3))):
        n = draw(st.integers(1, 5))
        keys = draw(st.sets(st.sampled_from(LABEL_KEYS), max_size=8))
        if draw(st.integers(0, 3)):  # mostly plausible dufo and cluster
            data = {"dufo": np.zeros(n, np.uint8), "cluster": np.arange(n, dtype=np.int32)}
            keys -= {"dufo", "cluster"}
        else:
            data = {}
        data.update({k: draw(arrays(n)) for k in keys})
        frames.append((n, data))
    return frames


@fuzz(300)
@given(label_files())
def test_any_label_file_reads_or_fails_with_one_input_error(tmp_path, frames):
    from semanticflow_core.coarse.labels_file import KIND, open_labels

    path = tmp_path / "fuzz.labels.h5"
    with h5py.File(path, "w") as f:
        f.attrs["kind"] = KIND
        for i, (_, data) in enumerate(frames):
            g = f.create_group(str(10 + i))
            for k, v in data.items():
                g.create_dataset(k, data=v)
    try:
        labels = open_labels(path)
        for i, (n, _) in enumerate(frames):
            lab = labels.frame(i, expected_points=n)
            assert lab.dufo.shape == lab.cluster.shape == lab.ground.shape == (n,)
            assert lab.ego_motion is None or np.isfinite(lab.ego_motion).all()
    except InputError as e:
        assert str(path) in str(e), e


PRED_KEYS = ("flow", "label", "label_score", "instance", "instance_score", "extra")


@st.composite
def prediction_groups(draw):
    n = draw(st.integers(1, 5))
    keys = draw(st.sets(st.sampled_from(PRED_KEYS), max_size=6))
    if draw(st.integers(0, 3)):  # mostly a plausible flow and label
        data = {"flow": np.zeros((n, 3), np.float32), "label": np.zeros(n, np.int32)}
        keys -= {"flow", "label"}
    else:
        data = {}
    data.update({k: draw(arrays(n)) for k in keys})
    return n, data, draw(st.booleans())


@fuzz(300)
@given(prediction_groups())
def test_any_prediction_file_reads_or_fails_with_one_input_error(tmp_path, case):
    from semanticflow_core.eval.evaluate import read_prediction

    n, data, as_group = case
    path = tmp_path / "fuzz.pred.h5"
    with h5py.File(path, "w") as f:
        if as_group:
            g = f.create_group("10")
            for k, v in data.items():
                g.create_dataset(k, data=v)
        else:  # a dataset where the frame's group should be
            f.create_dataset("10", data=np.zeros(3))
    try:
        with h5py.File(path, "r") as f:
            flow, label, score = read_prediction(f, 10, n, path, 0)
        assert flow.shape == (n, 3) and label.shape == score.shape == (n,)
        assert np.isfinite(flow).all() and np.isfinite(score).all()
    except InputError as e:
        assert str(path) in str(e), e
