"""The predictions reader: each way a predictions file can be wrong is one InputError
naming the file and the frame (the cases the fuzzer in tests/core/data found first)."""

import h5py
import numpy as np
import pytest

from semanticflow_core.errors import InputError
from semanticflow_core.eval.evaluate import read_prediction

N = 4


def _read(tmp_path, build):
    path = tmp_path / "p.h5"
    with h5py.File(path, "w") as f:
        build(f)
    with h5py.File(path, "r") as f:
        return read_prediction(f, 10, N, path, 0)


def _group(**data):
    def build(f):
        g = f.create_group("10")
        for k, v in data.items():
            g.create_dataset(k, data=v)

    return build


def test_a_good_frame_reads_and_scores_default_to_one(tmp_path):
    flow = np.arange(3 * N, dtype=np.float32).reshape(N, 3)
    got, label, score = _read(tmp_path, _group(flow=flow, label=np.arange(N)))
    np.testing.assert_array_equal(got, flow)
    assert label.tolist() == [0, 1, 2, 3] and score.tolist() == [1.0] * N


@pytest.mark.parametrize(
    "build, message",
    [
        (lambda f: None, r"no prediction for frame 0, t=10"),
        (lambda f: f.create_dataset("10", data=np.zeros(3)), "is not a group of predictions"),
        (_group(label=np.zeros(N)), "lacks 'flow'"),
        (_group(flow=np.full((N, 3), np.nan, np.float32), label=np.zeros(N)),
         "4 predicted flows are NaN or Inf"),
        (_group(flow=np.zeros((N, 3)), label=np.full(N, 0.5)), "'label' must hold whole numbers"),
        (_group(flow=np.zeros((N, 3)), label=np.zeros(N), label_score=np.full(N, np.inf)),
         "label_score has NaN or Inf"),
        (_group(flow=np.zeros((N + 1, 3)), label=np.zeros(N + 1)), "another scene"),
        (_group(flow=np.float32(1), label=np.zeros(N)), "prediction for 0 points"),
    ],
)  # fmt: skip
def test_bad_frames_are_one_input_error(tmp_path, build, message):
    with pytest.raises(InputError, match=message) as e:
        _read(tmp_path, build)
    assert str(tmp_path / "p.h5") in str(e.value)
