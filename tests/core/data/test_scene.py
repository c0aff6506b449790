import hashlib
import tracemalloc

import h5py
import numpy as np
import pytest

from semanticflow_core.data import SceneWriter, open_scene
from semanticflow_core.errors import InputError
from tests.conftest import toy_frame, write_toy_scene


def test_round_trip(tmp_path):
    f0 = toy_frame(1000, 64, seed=1, intensity=np.arange(64, dtype=np.float32))
    f1 = toy_frame(2000, 70, seed=2)
    em = np.eye(4)
    em[0, 3] = 0.5
    with SceneWriter(tmp_path / "s.h5", attrs={"note": "hi", "cfg": {"a": 1}}) as w:
        w.add(f0, ego_motion=em)
        w.add(f1)
    with open_scene(tmp_path / "s.h5") as s:
        assert s.timestamps == [1000, 2000] and s.num_pairs == 1
        assert s.attrs["note"] == "hi" and s.attrs["cfg"] == '{"a": 1}'
        pair = s.pair(0)
        np.testing.assert_array_equal(pair.frame0.points, f0.points)
        np.testing.assert_array_equal(pair.frame0.intensity, f0.intensity)
        np.testing.assert_array_equal(pair.ego_motion, em)  # stored beats pose-derived
        assert pair.frame1.num_points == 70 and s.num_points(1) == 70


def test_opens_an_opensceneflow_layout_written_by_plain_h5py(tmp_path):
    """Keys and dtypes as OpenSceneFlow's preprocessing writes them, nothing of ours."""
    path = tmp_path / "osf.h5"
    n = 30
    with h5py.File(path, "w") as f:
        for k, ts in enumerate(["315966265259836000", "315966265360032000"]):
            g = f.create_group(ts)
            g.create_dataset("lidar", data=np.full((n, 3), k, np.float32))
            g.create_dataset("pose", data=np.eye(4))
            g.create_dataset("ground_mask", data=np.zeros(n, bool))
            g.create_dataset("flow", data=np.ones((n, 3), np.float32))
            g.create_dataset("flow_is_valid", data=np.ones(n, bool))
            g.create_dataset("flow_category_indices", data=np.full(n, 19, np.uint8))
            g.create_dataset("flow_instance_id", data=np.arange(n, dtype=np.int64))
            g.create_dataset("ego_motion", data=np.eye(4))
            g.create_dataset("lidar_id", data=np.zeros(n, np.uint8))  # an extra key
    s = open_scene(path)
    f = s.pair(0).frame0
    assert f.category.dtype == np.uint8 and (f.category == 19).all()
    assert f.instance_id.dtype == np.int32 and f.instance_id[-1] == n - 1
    assert f.flow_valid.all() and f.timestamp_ns == 315966265259836000


def test_scene_without_poses_has_no_ego_motion(tmp_path):
    with SceneWriter(tmp_path / "np.h5") as w:
        w.add(toy_frame(1, pose=None))
        w.add(toy_frame(2, pose=None))
    pair = open_scene(tmp_path / "np.h5").pair(0)
    assert pair.frame0.pose is None and pair.ego_motion is None


def test_same_frames_give_byte_identical_files(tmp_path):
    a = write_toy_scene(tmp_path / "a.h5")
    b = write_toy_scene(tmp_path / "b.h5")
    assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()


def test_reading_one_pair_does_not_load_the_scene(tmp_path):
    n = 20_000  # 150 frames of 20k points: about 100 MB of arrays in the file
    path = tmp_path / "long.h5"
    with SceneWriter(path, compression=None) as w:
        for i in range(150):
            w.add(toy_frame(i + 1, n, seed=i % 3), ego_motion=np.eye(4))
    pair_bytes = 2 * n * (12 + 12 + 1 + 1 + 1 + 4)
    tracemalloc.start()
    with open_scene(path) as s:
        pair = s.pair(75)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert pair.frame0.num_points == n
    assert peak < 3 * pair_bytes, (peak, pair_bytes)


def test_failed_write_leaves_nothing_and_keeps_the_old_file(tmp_path):
    path = write_toy_scene(tmp_path / "s.h5")
    before = path.read_bytes()
    with pytest.raises(RuntimeError), SceneWriter(path) as w:
        w.add(toy_frame(5))
        raise RuntimeError("crash mid-write")
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["s.h5"]  # no .part left behind


def test_writer_rejects_bad_frames(tmp_path):
    bad = toy_frame(1)
    bad.points[0, 0] = np.nan
    with pytest.raises(InputError, match="NaN"), SceneWriter(tmp_path / "x.h5") as w:
        w.add(bad)
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda p: None, "no such file"),
        (lambda p: p.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100), "not a readable HDF5"),
        (lambda p: p.write_bytes(np.random.default_rng(0).bytes(4096)), "not a readable HDF5"),
        (lambda p: h5py.File(p, "w").close(), "no frames"),
    ],
)
def test_bad_files(tmp_path, make, message):
    path = tmp_path / "bad.h5"
    make(path)
    with pytest.raises(InputError, match=message) as e:
        open_scene(path)
    assert str(path) in str(e.value)


def test_truncated_file(tmp_path):
    good = write_toy_scene(tmp_path / "good.h5", n=5000)
    cut = tmp_path / "cut.h5"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(InputError, match="cut.h5: not a readable HDF5"):
        open_scene(cut)


def _raw(path, groups):
    with h5py.File(path, "w") as f:
        for name, data in groups.items():
            g = f.create_group(name)
            for k, v in data.items():
                g.create_dataset(k, data=v)
    return path


def test_bad_frames_name_file_and_frame(tmp_path):
    nan = np.zeros((4, 3), np.float32)
    nan[1] = np.nan
    cases = {
        "nan": ({"10": {"lidar": nan}}, r"nan.h5 \[frame 0, t=10\]: 1 points have NaN"),
        "empty": ({"10": {"lidar": np.zeros((0, 3), np.float32)}}, "empty frame"),
        "length": (
            {"10": {"lidar": np.zeros((4, 3)), "flow_is_valid": np.ones(3, bool)}},
            "'flow_valid' has 3 rows but there are 4 points",
        ),
        "nolidar": ({"10": {"pose": np.eye(4)}}, "missing the 'lidar' dataset"),
        "shape": ({"10": {"lidar": np.zeros((4, 4))}}, r"shape \(N, 3\)"),
        # found by fuzzing (tests/core/data/test_fuzz_readers.py): each was a traceback
        "scalar": (
            {"10": {"lidar": np.float32(3.0)}},
            r"points must have shape \(N, 3\), got \(\)",
        ),
        "bytes": ({"10": {"lidar": b"abc"}}, "cannot read 'lidar'"),
        "huge": (
            {"10": {"lidar": np.full((4, 3), 1e30, np.float32)}},
            "4 points lie beyond 100000 m",
        ),
        "scalar_mask": (
            {"10": {"lidar": np.zeros((4, 3)), "ground_mask": np.bool_(True)}},
            r"'ground_mask' must have shape \(N,\), got \(\)",
        ),
        "nan_category": (
            {"10": {"lidar": np.zeros((4, 3)), "flow_category_indices": np.full(4, np.nan)}},
            r"'flow_category_indices' must hold whole numbers in 0..255 \(4 values do not\)",
        ),
        "wide_category": (
            {"10": {"lidar": np.zeros((4, 3)), "flow_category_indices": np.full(4, 300)}},
            "whole numbers in 0..255",
        ),
        "flat_flow": (
            {"10": {"lidar": np.zeros((4, 3)), "flow": np.zeros(12, np.float32)}},
            r"'flow' must have shape \(N, 3\), got \(12,\)",
        ),
    }
    for name, (groups, message) in cases.items():
        s = open_scene(_raw(tmp_path / f"{name}.h5", groups))
        with pytest.raises(InputError, match=message):
            s.frame(0)
    for name in ("scalar", "bytes"):  # counted without reading, as `info` does
        with pytest.raises(InputError, match=rf"{name}.h5 \[frame 0, t=10\]: points must"):
            open_scene(tmp_path / f"{name}.h5").num_points(0)
    ego = _raw(tmp_path / "ego.h5", {
        "10": {"lidar": np.zeros((4, 3)), "ego_motion": np.zeros((3, 3))},
        "20": {"lidar": np.zeros((4, 3))},
    })  # fmt: skip
    with pytest.raises(InputError, match=r"ego.h5 \[frame 0, t=10\]: ego_motion must be"):
        open_scene(ego).pair(0)
    with pytest.raises(InputError, match="'abc' is not a nanosecond timestamp"):
        open_scene(_raw(tmp_path / "names.h5", {"abc": {"lidar": np.zeros((2, 3))}}))


def test_one_frame_scene_has_no_pairs(tmp_path):
    s = open_scene(write_toy_scene(tmp_path / "one.h5", frames=1))
    assert len(s) == 1 and s.num_pairs == 0 and s.frame(0).num_points == 100
    with pytest.raises(InputError, match="only one frame; a pair needs two"):
        s.pair(0)
