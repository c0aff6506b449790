"""Property-based tests of the two dataset folders ``convert`` reads: an Argoverse 2 sensor
log and a KITTI odometry sequence. Whatever the folder holds (missing, extra or mistyped
columns and files, NaN/Inf/huge values, empty and truncated files, junk names, too few
poses or times), converting it either writes a scene whose every frame reads back finite,
or raises one :class:`InputError` naming a file of the folder, and leaves no output.

The examples this found are kept as regular tests at the end.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis", reason="needs hypothesis (pip install -e '.[dev]')")
import pyarrow as pa  # noqa: E402
import pyarrow.feather as feather  # noqa: E402
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from semanticflow_core.data import open_scene  # noqa: E402
from semanticflow_core.data.av2 import _CUBOID_COLS, _POSE_COLS, convert_av2  # noqa: E402
from semanticflow_core.data.kitti import convert_kitti  # noqa: E402
from semanticflow_core.errors import InputError  # noqa: E402
from tests.conftest import fuzz  # noqa: E402

SPECIAL = (0.0, 1.0, -1.0, 5.0, np.nan, np.inf, -np.inf, 1e30, -1e30)
POSE = tuple(_POSE_COLS)
IDENTITY = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
# Mostly intact files, so that most examples get past the first file to the next check.
RARELY = st.sampled_from([False] * 19 + [True])  # not st.integers: it favours the bounds
BYTES = ("as written",) * 12 + ("truncated", "garbage", "empty")


@st.composite
def column(draw, n: int, plausible: tuple[float, ...] = (0.0, 1.0, -1.0, 5.0)):
    """A feather column of ``n`` values: mostly plausible floats, else any dtype or value."""
    kind = draw(st.sampled_from(["f4", "f4", "f8", "f2", "i8", "str"]))
    pool = plausible if draw(st.integers(0, 2)) else SPECIAL
    vals = draw(st.lists(st.sampled_from(pool), min_size=n, max_size=n))
    if kind == "str":
        return pa.array([str(v) for v in vals])
    with np.errstate(all="ignore"):
        return pa.array(np.array(vals, "f8").astype(kind))


@st.composite
def table(draw, n: int, names: tuple[str, ...], rows=None):
    """Columns ``names`` (one may be dropped), ``rows`` given as fixed columns."""
    cols = dict(rows or {})
    drop = draw(st.sampled_from([None] * (3 * len(names)) + list(names)))
    for c in names:
        if c != drop and c not in cols:
            cols[c] = draw(column(n))
    return cols, draw(st.sampled_from(BYTES))


@st.composite
def av2_logs(draw):
    stamps = sorted(draw(st.sets(st.integers(1, 10**12), min_size=1, max_size=3)))
    sweeps = {
        ts: draw(table(draw(st.integers(0, 6)), ("x", "y", "z", "intensity"))) for ts in stamps
    }
    posed = draw(st.sampled_from(["all", "all", "some", "none"]))
    pose_ts = stamps if posed == "all" else stamps[: len(stamps) // 2] if posed == "some" else []
    n = len(pose_ts)
    if draw(st.integers(0, 2)):  # mostly valid identity poses, to reach the sweeps
        fixed = {c: pa.array([v] * n, pa.float64()) for c, v in zip(POSE, IDENTITY, strict=True)}
    else:
        fixed = {}
    poses = draw(
        table(n, ("timestamp_ns", *POSE), {"timestamp_ns": pa.array(pose_ts, pa.int64()), **fixed})
    )
    calib = None
    if draw(st.booleans()):
        calib = draw(table(1, ("sensor_name", *POSE), {"sensor_name": pa.array(["up_lidar"])}))
    ann = None
    if draw(st.booleans()):
        k = draw(st.integers(0, 3))
        ann = draw(
            table(
                k,
                tuple(_CUBOID_COLS),
                {
                    "timestamp_ns": pa.array(
                        [stamps[i % len(stamps)] for i in range(k)], pa.int64()
                    ),
                    "track_uuid": pa.array([f"t{i % 2}" for i in range(k)]),
                    "category": pa.array(["REGULAR_VEHICLE"] * k),
                },
            )
        )
    junk_name = draw(RARELY)
    return sweeps, poses, calib, ann, junk_name


def _write_table(path, spec) -> None:
    cols, how = spec
    path.parent.mkdir(parents=True, exist_ok=True)
    feather.write_feather(pa.table(cols), path)
    raw = path.read_bytes()
    if how == "truncated":
        path.write_bytes(raw[: len(raw) // 2])
    elif how == "garbage":
        path.write_bytes(b"\x00garbage" * 8)
    elif how == "empty":
        path.write_bytes(b"")


def _write_av2(root, case) -> None:
    sweeps, poses, calib, ann, junk_name = case
    for ts, spec in sweeps.items():
        _write_table(root / "sensors" / "lidar" / f"{ts}.feather", spec)
    if junk_name:
        _write_table(root / "sensors" / "lidar" / "sweep.feather", next(iter(sweeps.values())))
    _write_table(root / "city_SE3_egovehicle.feather", poses)
    if calib is not None:
        _write_table(root / "calibration" / "egovehicle_SE3_sensor.feather", calib)
    if ann is not None:
        _write_table(root / "annotations.feather", ann)


def _converts_or_one_error(convert, src, out, within) -> None:
    out.unlink(missing_ok=True)
    try:
        n = convert(src, out)
    except InputError as e:
        assert e.source is not None and e.source.startswith(str(within)), e
        assert not out.exists() and not list(out.parent.glob(f".{out.name}.*"))
        return
    with open_scene(out) as scene:
        assert len(scene) == n
        for i in range(len(scene)):
            frame = scene.frame(i)
            assert np.isfinite(frame.points).all() and np.isfinite(frame.pose).all()


@fuzz(200)
@given(av2_logs())
def test_any_av2_log_converts_or_fails_with_one_input_error(tmp_path, case):
    root = tmp_path / "log"
    shutil.rmtree(root, ignore_errors=True)
    _write_av2(root, case)
    _converts_or_one_error(convert_av2, root, tmp_path / "out.h5", root)


def _text(draw, rows: int, values=SPECIAL) -> str:
    """``rows`` lines of 12 numbers: mostly an identity 3 x 4, else anything."""
    eye = " ".join(map(str, np.eye(4)[:3].ravel()))
    kind = draw(st.sampled_from(["eye"] * 8 + ["values", "short", "text"]))
    if kind == "eye":
        return "".join(f"{eye}\n" for _ in range(rows))
    if kind == "values":
        lines = [
            " ".join(map(str, draw(st.lists(st.sampled_from(values), min_size=12, max_size=12))))
            for _ in range(rows)
        ]
        return "".join(f"{ln}\n" for ln in lines)
    if kind == "short":
        return "".join("1 0 0\n" for _ in range(rows))
    return draw(st.text(max_size=30))


@st.composite
def kitti_sequences(draw):
    n = draw(st.integers(1, 3))
    sweeps = []
    for _ in range(n):
        how = draw(st.sampled_from(["points", "points", "points", "values", "ragged", "empty"]))
        k = draw(st.integers(1, 6))
        if how == "points":
            sweeps.append(
                np.random.default_rng(k).uniform(-20, 20, (k, 4)).astype(np.float32).tobytes()
            )
        elif how == "values":
            vals = draw(st.lists(st.sampled_from(SPECIAL), min_size=4 * k, max_size=4 * k))
            with np.errstate(all="ignore"):
                sweeps.append(np.array(vals, "f8").astype(np.float32).tobytes())
        elif how == "ragged":
            sweeps.append(b"\x01" * draw(st.integers(1, 15)))
        else:
            sweeps.append(b"")
    calib = draw(st.sampled_from(["Tr"] * 6 + ["Tr_velo_to_cam", "no Tr", "absent"]))
    tr = _text(draw, 1)
    poses = (
        None
        if draw(st.integers(0, 9)) == 0
        else _text(draw, draw(st.sampled_from([n, n, n, n - 1, n + 1])))
    )
    times = draw(
        st.sampled_from([None, None, "increasing", "equal", "decreasing", "short", "text"])
    )
    junk_name = draw(RARELY)
    return sweeps, calib, tr, poses, times, junk_name


def _write_kitti(root, case):
    sweeps, calib, tr, poses, times, junk_name = case
    seq = root / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    for i, raw in enumerate(sweeps):
        (seq / "velodyne" / f"{i:06d}.bin").write_bytes(raw)
    if junk_name:
        (seq / "velodyne" / "sweep.bin").write_bytes(sweeps[0])
    if calib != "absent":
        key = "Tr" if calib == "no Tr" else calib
        body = tr if calib != "no Tr" else ""
        (seq / "calib.txt").write_text(f"P0: 1 0 0 0 0 1 0 0 0 0 1 0\n{key}: {body}")
    if poses is not None:
        (root / "poses").mkdir()
        (root / "poses" / "00.txt").write_text(poses)
    n = len(sweeps)
    sec = {
        "increasing": [0.1 * i for i in range(n)],
        "equal": [0.0] * n,
        "decreasing": [-0.1 * i for i in range(n)],
        "short": [0.1 * i for i in range(n - 1)],
    }
    if times == "text":
        (seq / "times.txt").write_text("0.0\nabc\n")
    elif times is not None:
        (seq / "times.txt").write_text("".join(f"{s}\n" for s in sec[times]))
    return seq


@fuzz(200)
@given(kitti_sequences())
def test_any_kitti_sequence_converts_or_fails_with_one_input_error(tmp_path, case):
    root = tmp_path / "kitti"
    shutil.rmtree(root, ignore_errors=True)
    seq = _write_kitti(root, case)
    _converts_or_one_error(convert_kitti, seq, tmp_path / "out.h5", root)


# The examples the fuzzer found. Before their fixes: a KITTI `Tr:` with nothing after it
# and a times.txt that stands still were tracebacks (IndexError, ValueError); a zero or NaN
# AV2 quaternion printed numpy's divide warning and blamed the sweep, not the poses file.


def _av2_case(q: tuple[float, ...]):
    sweep = {c: pa.array([1.0, 2.0], pa.float32()) for c in ("x", "y", "z", "intensity")}
    poses = {"timestamp_ns": pa.array([5], pa.int64())}
    poses.update({c: pa.array([v], pa.float64()) for c, v in zip(POSE, q, strict=True)})
    return {5: (sweep, "as written")}, (poses, "as written"), None, None, False


def test_an_av2_pose_that_is_no_rotation_is_one_error(tmp_path):
    _write_av2(tmp_path / "ok", _av2_case(IDENTITY))
    assert convert_av2(tmp_path / "ok", tmp_path / "ok.h5") == 1
    for name, q in {"zero": (0.0,) * 7, "nan": (np.nan, *IDENTITY[1:])}.items():
        _write_av2(tmp_path / name, _av2_case(q))
        with pytest.raises(InputError, match="row 0: not a unit quaternion") as e:
            convert_av2(tmp_path / name, tmp_path / f"{name}.h5")
        assert e.value.source == str(tmp_path / name / "city_SE3_egovehicle.feather")
        assert not (tmp_path / f"{name}.h5").exists()


def test_a_kitti_tr_line_without_numbers_and_times_that_stand_still_are_one_error(tmp_path):
    eye = " ".join(map(str, np.eye(4)[:3].ravel())) + "\n"
    sweeps = [np.ones((2, 4), np.float32).tobytes()] * 2
    ok = _write_kitti(tmp_path / "ok", (sweeps, "Tr", eye, eye * 2, "increasing", False))
    assert convert_kitti(ok, tmp_path / "ok.h5") == 2
    empty_tr = _write_kitti(tmp_path / "tr", (sweeps, "Tr", "", eye * 2, None, False))
    with pytest.raises(InputError, match="its Tr line is not 12 numbers"):
        convert_kitti(empty_tr, tmp_path / "tr.h5")
    still = _write_kitti(tmp_path / "still", (sweeps, "Tr", eye, eye * 2, "equal", False))
    with pytest.raises(InputError, match="the time of sweep 1 is not after the last"):
        convert_kitti(still, tmp_path / "still.h5")
    assert sorted(p.name for p in tmp_path.glob("*.h5")) == ["ok.h5"]


def test_a_kitti_point_at_1e30_m_is_an_error_that_names_its_sweep(tmp_path):
    # found by the property test: a finite but corrupt coordinate passed the sweep's own
    # check, and the scene writer's refusal named the output file instead
    eye = " ".join(map(str, np.eye(4)[:3].ravel())) + "\n"
    far = np.ones((2, 4), np.float32)
    far[1, 0] = 1e30
    sweeps = [np.ones((2, 4), np.float32).tobytes(), far.tobytes()]
    seq = _write_kitti(tmp_path / "far", (sweeps, "Tr", eye, eye * 2, "increasing", False))
    with pytest.raises(InputError, match="1 points lie beyond 100000 m") as e:
        convert_kitti(seq, tmp_path / "far.h5")
    assert e.value.source == str(seq / "velodyne" / "000001.bin")
    assert not (tmp_path / "far.h5").exists()
