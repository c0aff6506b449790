"""Known answers for the label sidecar: write_labels then LabelsFile.frame gives back every
field exactly, invalid rows hold the documented fills, and a bad file is named in its error.

Each test builds its own tiny scene and labels by hand (no label_scene), so it is fast and
every value it checks is one it chose."""

import hashlib

import h5py
import numpy as np
import pytest

from semanticflow_core import __version__
from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.labels_file import (
    KIND,
    open_labels,
    scene_fingerprint,
    write_labels,
)
from semanticflow_core.coarse.pipeline import FrameLabels
from semanticflow_core.data import open_scene
from semanticflow_core.data.scene import SceneWriter
from semanticflow_core.errors import InputError
from tests.conftest import write_toy_scene

N = 10  # points per toy frame
STAMPS = [0, 100_000_000, 200_000_000]  # write_toy_scene's timestamps


def _labels(n: int = N) -> list[FrameLabels]:
    """Three frames of hand-made labels, every field distinct from its default."""
    out = []
    for k, ts in enumerate(STAMPS):
        last = k == len(STAMPS) - 1
        em = np.eye(4)
        em[:3, 3] = [0.5 + k, -0.25, 0.125]
        out.append(
            FrameLabels(
                timestamp_ns=ts,
                ground=(np.arange(n) % 3 == k % 3),
                dufo=(np.arange(n) % 2 == k % 2).astype(np.uint8),
                cluster_raw=(np.arange(n) % 4 + k).astype(np.int32),
                cluster=(np.arange(n) % 5).astype(np.int32),
                ego_motion=None if last else em,
                ego_source="" if last else ("icp", "previous")[k],
                icp_fitness=float("nan") if last else 0.75 - 0.25 * k,
                icp_rmse=float("nan") if last else 0.0125 * (k + 1),
                seconds={"ground": 1.0 + k, "icp": 2.0 * k},
            )
        )
    return out


@pytest.fixture
def toy(tmp_path):
    return open_scene(write_toy_scene(tmp_path / "toy.h5", frames=3, n=N))


def test_every_field_and_attribute_round_trips(toy, tmp_path):
    path = tmp_path / "toy.labels.h5"
    labs = _labels()
    means = write_labels(path, toy, labs, CoarseConfig())
    # (1 + 2 + 3) / 3 and (0 + 2 + 4) / 3
    assert means == {"ground": 2.0, "icp": 2.0}
    f = open_labels(path, toy)
    assert f.timestamps == STAMPS
    assert f.attrs["version"] == __version__
    assert f.attrs["kind"] == KIND == "semanticflow-coarse-labels"
    assert f.attrs["scene"] == "toy.h5"
    assert f.attrs["config_digest"] == CoarseConfig().digest()
    assert f.attrs["scene_fingerprint"] == scene_fingerprint(toy)
    for i, want in enumerate(labs):
        got = f.frame(i, expected_points=N)
        assert got.timestamp_ns == STAMPS[i]
        for key, dtype in (
            ("ground", np.bool_),
            ("dufo", np.uint8),
            ("cluster", np.int32),
            ("cluster_raw", np.int32),
        ):
            a = getattr(got, key)
            assert a.dtype == dtype, key
            np.testing.assert_array_equal(a, getattr(want, key), err_msg=key)
        assert got.ego_source == want.ego_source
        if want.ego_motion is None:
            assert got.ego_motion is None
            assert np.isnan(got.icp_fitness) and np.isnan(got.icp_rmse)
        else:
            np.testing.assert_array_equal(got.ego_motion, want.ego_motion)
            assert got.icp_fitness == want.icp_fitness
            assert got.icp_rmse == want.icp_rmse
    # the hand-made values, not only "what was written"
    assert f.frame(1).icp_fitness == 0.5 and f.frame(1).icp_rmse == 0.025
    assert f.frame(0).ground.tolist()[:4] == [True, False, False, True]


def _edit(path, frame: int, key: str, change) -> None:
    """Change dataset ``key`` of frame ``frame`` of a scene file in place."""
    with h5py.File(path, "r+") as h:
        ds = h[str(STAMPS[frame])][key]
        value = ds[()]
        change(value)
        ds[...] = value


def test_scene_fingerprint_is_sha256_of_stamps_and_frame_hashes(toy):
    # by hand from the file: blake2b-128 over each dataset's name, dtype, shape and bytes,
    # in key order (the toy's datasets are stored in the dtypes the reader gives)
    with h5py.File(toy.path, "r") as h:
        digests = []
        for ts in STAMPS:
            d = hashlib.blake2b(digest_size=16)
            for key in sorted(h[str(ts)]):
                a = np.ascontiguousarray(h[str(ts)][key][()])
                d.update(f"{key}:{a.dtype.str}:{a.shape};".encode())
                d.update(a.data)
            digests.append(d.hexdigest())
    assert [toy.frame_digest(i) for i in range(3)] == digests
    assert len(set(digests)) == 3
    text = "".join(f"{ts}:{d};" for ts, d in zip(STAMPS, digests, strict=True))
    assert scene_fingerprint(toy) == hashlib.sha256(text.encode()).hexdigest()[:16]


@pytest.mark.parametrize(
    ("key", "change"),
    [
        ("lidar", lambda a: a.__setitem__((4, 0), a[4, 0] + 0.5)),  # one point, 0.5 m
        ("lidar", lambda a: a.__setitem__((9, 2), np.nextafter(a[9, 2], np.inf))),  # one ulp
        ("pose", lambda a: a.__setitem__((0, 3), a[0, 3] + 1e-9)),
        ("ego_motion", lambda a: a.__setitem__((1, 3), 0.01)),
        ("flow", lambda a: a.__setitem__((0, 1), 1.0)),
    ],
    ids=["point-0.5m", "point-1ulp", "pose-1nm", "ego-motion", "flow"],
)
def test_any_change_of_a_frame_makes_the_labels_stale(tmp_path, key, change):
    from semanticflow_core.coarse.labels_file import STALE, UP_TO_DATE, labels_status

    path = write_toy_scene(tmp_path / "toy.h5", frames=3, n=N)
    labels = tmp_path / "toy.labels.h5"
    cfg = CoarseConfig()
    with open_scene(path) as scene:
        write_labels(labels, scene, _labels(), cfg)
        before = scene_fingerprint(scene)
    with open_scene(path) as scene:
        assert labels_status(labels, scene, cfg) == UP_TO_DATE
        assert scene_fingerprint(scene) == before  # the hash of a fresh read is the same
    _edit(path, 1, key, change)
    with open_scene(path) as scene:
        assert scene_fingerprint(scene) != before
        assert labels_status(labels, scene, cfg) == STALE
        with pytest.warns(UserWarning, match="stale: toy.h5 changed since"):
            open_labels(labels, scene)


def test_the_same_content_in_another_file_has_the_same_fingerprint(tmp_path):
    a = write_toy_scene(tmp_path / "a.h5", frames=3, n=50)  # > 16 rows: gzip-compressed
    b = tmp_path / "b.h5"
    with open_scene(a) as scene, SceneWriter(b, compression=None) as w:  # other bytes on disk
        for i in range(3):
            w.add(scene.frame(i), ego_motion=scene.ego_motion(i))
    with open_scene(a) as sa, open_scene(b) as sb:
        assert a.read_bytes() != b.read_bytes()
        assert scene_fingerprint(sa) == scene_fingerprint(sb)


def test_a_frame_refused_for_its_nan_points_still_has_a_hash(tmp_path):
    path = write_toy_scene(tmp_path / "toy.h5", frames=3, n=N)
    _edit(path, 0, "lidar", lambda a: a.__setitem__((2, 1), np.nan))
    with open_scene(path) as scene:
        with pytest.raises(InputError, match="invalid"):
            scene.frame(0)
        assert len(scene.frame_digest(0)) == 32


def test_invalid_rows_hold_zero_and_are_dropped_again_on_reading(tmp_path):
    path = write_toy_scene(tmp_path / "dirty.h5", frames=3, n=N)
    bad = {0: [2, 7], 2: [0]}  # frame -> rows made NaN
    with h5py.File(path, "r+") as h:
        for i, rows in bad.items():
            pts = h[str(STAMPS[i])]["lidar"][()]
            pts[rows] = np.nan
            h[str(STAMPS[i])]["lidar"][...] = pts
    with pytest.warns(UserWarning, match="dropped 3 invalid points"):
        scene = open_scene(path, drop_invalid=True)
    kept = [N - len(bad.get(i, [])) for i in range(3)]
    labs = _labels()
    labs = [
        FrameLabels(
            timestamp_ns=lab.timestamp_ns,
            ground=np.ones(kept[i], bool),
            dufo=np.ones(kept[i], np.uint8),
            cluster_raw=np.full(kept[i], 7, np.int32),
            cluster=np.arange(1, kept[i] + 1, dtype=np.int32),
            ego_motion=lab.ego_motion,
            ego_source=lab.ego_source,
            icp_fitness=lab.icp_fitness,
            icp_rmse=lab.icp_rmse,
        )
        for i, lab in enumerate(labs)
    ]
    out = tmp_path / "dirty.labels.h5"
    write_labels(out, scene, labs, CoarseConfig())
    with h5py.File(out, "r") as h:
        g = h[str(STAMPS[0])]
        assert g["point_valid"][()].tolist() == [i not in (2, 7) for i in range(N)]
        # the module's docstring: invalid rows hold ψ 0 and cluster 0 (ground False)
        assert g["cluster"][()].tolist() == [1, 2, 0, 3, 4, 5, 6, 0, 7, 8]
        assert g["cluster_raw"][()].tolist() == [7, 7, 0, 7, 7, 7, 7, 0, 7, 7]
        assert g["dufo"][()].tolist() == [1, 1, 0, 1, 1, 1, 1, 0, 1, 1]
        assert g["ground"][()].tolist() == [i not in (2, 7) for i in range(N)]
        assert "point_valid" not in h[str(STAMPS[1])]  # a clean frame stays as it was
    f = open_labels(out, scene)
    for i in range(3):
        got = f.frame(i, expected_points=kept[i])
        assert got.cluster.tolist() == list(range(1, kept[i] + 1))
        assert got.dufo.tolist() == [1] * kept[i]
        assert got.ground.all() and len(got.ground) == kept[i]
        assert got.cluster_raw.tolist() == [7] * kept[i]


def _hand_file(path, **datasets):
    with h5py.File(path, "w") as h:
        h.attrs["kind"] = KIND
        g = h.create_group("5")
        for k, v in datasets.items():
            g.create_dataset(k, data=v)
    return open_labels(path)


def test_a_minimal_file_gets_the_documented_defaults(tmp_path):
    f = _hand_file(
        tmp_path / "min.labels.h5",
        dufo=np.array([1, 0, 1], np.uint8),
        cluster=np.array([2, 0, 1], np.int32),
    )
    lab = f.frame(0, expected_points=3)
    assert lab.ground.tolist() == [False, False, False]
    assert lab.cluster_raw.tolist() == [2, 0, 1]  # defaults to the clusters
    assert lab.ego_motion is None and lab.ego_source == ""
    assert np.isnan(lab.icp_fitness) and np.isnan(lab.icp_rmse)


def test_a_stored_fitness_and_rmse_are_read(tmp_path):
    f = _hand_file(
        tmp_path / "fit.labels.h5",
        dufo=np.zeros(2, np.uint8),
        cluster=np.zeros(2, np.int32),
        icp_fitness=np.float64(0.625),
        icp_rmse=np.float64(0.03125),
        ego_source=np.bytes_("pose"),
    )
    lab = f.frame(0)
    assert (lab.icp_fitness, lab.icp_rmse, lab.ego_source) == (0.625, 0.03125, "pose")


@pytest.mark.parametrize(
    "key, msg",
    [
        ("cluster", "'cluster' has 2 rows but there are 3 points"),
        ("cluster_raw", "'cluster_raw' has 2 rows but there are 3 points"),
        ("point_valid", "'point_valid' has 2 rows but there are 3 points"),
    ],
)
def test_a_wrong_length_dataset_is_named_with_its_file_and_frame(tmp_path, key, msg):
    data = {
        "dufo": np.zeros(3, np.uint8),
        "cluster": np.zeros(3, np.int32),
        key: np.zeros(2, bool if key == "point_valid" else np.int32),
    }
    path = tmp_path / "bad.labels.h5"
    f = _hand_file(path, **data)
    with pytest.raises(InputError) as e:
        f.frame(0)
    assert e.value.problem == msg
    assert e.value.source == f"{path} [frame 0, t=5]"


def test_an_unchanged_scene_file_is_up_to_date_without_reading_a_frame(tmp_path, monkeypatch):
    """The fast path: the sidecar records the scene file's size and modification time;
    while they hold, no frame is read. Touched (same content, new time), the content
    fingerprint decides; a frame changed, the labels are stale."""
    import os

    from semanticflow_core.coarse.labels_file import STALE, UP_TO_DATE, labels_status
    from semanticflow_core.data.scene import Scene

    path = write_toy_scene(tmp_path / "toy.h5", frames=3, n=N)
    hour_ago = os.stat(path).st_mtime_ns - 3600 * 10**9
    os.utime(path, ns=(hour_ago, hour_ago))  # older than RACY_NS when the labels are made
    labels, cfg = tmp_path / "toy.labels.h5", CoarseConfig()
    with open_scene(path) as scene:
        write_labels(labels, scene, _labels(), cfg)
    reads = []
    digest = Scene.frame_digest
    monkeypatch.setattr(Scene, "frame_digest", lambda s, i: reads.append(i) or digest(s, i))
    with open_scene(path) as scene:
        assert labels_status(labels, scene, cfg) == UP_TO_DATE and reads == []
    os.utime(path, ns=(hour_ago + 10**9, hour_ago + 10**9))  # touched, content the same
    with open_scene(path) as scene:
        assert labels_status(labels, scene, cfg) == UP_TO_DATE and reads == [0, 1, 2]
    _edit(path, 1, "lidar", lambda a: a.__setitem__((4, 0), a[4, 0] + 0.5))
    with open_scene(path) as scene:
        assert labels_status(labels, scene, cfg) == STALE
