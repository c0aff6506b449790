"""The CLI: help, version, the commands on real files, and one-line errors."""

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from semanticflow_core import __version__
from semanticflow_core.data import open_scene
from tests.conftest import strip_flow_labels, toy_frame, write_toy_scene
from tests.pixels import count, rgb
from workbench.cli import main


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "workbench.cli", *map(str, args)], capture_output=True, text=True
    )


def test_help_and_version():
    out = run("--help")
    assert out.returncode == 0
    for cmd in ("simulate", "convert", "info", "plot", "demo"):
        assert cmd in out.stdout
    out = run("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"semanticflow {__version__}"


def test_info_prints_counts_from_the_file(tmp_path, capsys):
    path = tmp_path / "s.h5"
    write_toy_scene(path, frames=3, n=100)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "frames       3 over 0.20 s" in out
    assert "points       min 100  mean 100  max 100" in out
    assert "ground truth 2 pairs, 200 points, 100.0% valid" in out
    # Zero flow with identity ego motion: every point is background static.
    assert "| background static (BS)  | 200 | 100.00% |" in out


def test_simulate_then_plot(tmp_path, capsys):
    out_dir = tmp_path / "sim"
    assert (
        main(
            [
                "simulate",
                str(out_dir),
                "--scenes",
                "2",
                "--frames",
                "2",
                "--seed",
                "3",
                "--azimuth-steps",
                "360",
            ]
        )
        == 0
    )
    paths = sorted(out_dir.glob("*.h5"))
    assert [p.name for p in paths] == ["scene_000.h5", "scene_001.h5"]
    a, b = (open_scene(p).frame(0).points for p in paths)
    assert a.shape != b.shape or not np.array_equal(a, b)  # scenes differ
    png = tmp_path / "top.png"
    assert main(["plot", str(paths[0]), "--frame", "0", "--out", str(png)]) == 0
    img = rgb(png)
    # Measured: 401 pixels of car blue, 134 of the ego's magenta (marker and legend),
    # 15,084 of ground grey, 2,227 of structure grey.
    assert count(img, "#1f77b4") > 300 and count(img, "#ff00ff") > 100
    assert count(img, "#d0d0d0") > 10000 and count(img, "#555555") > 1500
    import matplotlib.image

    h, w, _ = matplotlib.image.imread(png).shape
    assert (h, w) == (990, 990)
    # the last sweep has no t+1 but is a sweep like the others: drawn, without arrows
    last = tmp_path / "last.png"
    assert main(["plot", str(paths[0]), "--frame", "1", "--out", str(last)]) == 0
    assert matplotlib.image.imread(last).shape[:2] == (990, 990)
    # black is text, axes and the arrows: 7,466 pixels with arrows, 4,836 without
    assert count(rgb(last), "#000000") < count(img, "#000000") - 1500
    assert main(["plot", str(paths[0]), "--frame", "2", "--out", str(last)]) == 2


def test_convert_av2(av2_log, tmp_path):
    out = tmp_path / "av2.h5"
    res = run("convert", "av2", av2_log, out)
    assert res.returncode == 0, res.stderr
    assert "(2 frames)" in res.stdout
    assert open_scene(out).frame(0).num_points == 99229


def _one_line_error(res, *needles):
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("semanticflow: error: "), res.stderr
    assert "Traceback" not in res.stderr
    for n in needles:
        assert n in lines[0]


def test_the_small_mistakes_of_a_first_trial(sim_scene, tmp_path):
    """Issue 37's list, each with its known answer."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    _one_line_error(run("simulate", a_file, "--frames", "2"), "is a file", "folder of scenes")
    assert a_file.read_text() == "x"
    _one_line_error(run("eval", tmp_path, "--gt", sim_scene), "is a folder, not a file")
    _one_line_error(run("review", sim_scene, "--pred", tmp_path), "is a folder, not a file")
    _one_line_error(
        run("eval", sim_scene, "--gt", sim_scene, "--min-gt-points", "-5"),
        "--min-gt-points", "must be 0 or more, got -5",
    )  # fmt: skip
    # log --save makes a missing folder, as every other output does
    out = tmp_path / "new" / "deeper" / "s.rrd"
    res = run("log", sim_scene, "--frames", "0", "--context", "0", "--save", out)
    assert res.returncode == 0, res.stderr
    assert out.is_file() and "1 frame of" in res.stdout
    # errors name the flag the user typed, not the config field behind it
    log = ["log", sim_scene, "--frames", "0", "--save", tmp_path / "x.rrd"]
    _one_line_error(run(*log, "--context", "-1"), "--context: must be 0 or more, got -1")
    _one_line_error(run(*log, "--arrow-every", "-3"), "--arrow-every: must be >= 1, got -3")
    # label --out onto another scene's sidecar is refused, the sidecar left as it was
    other = write_toy_scene(tmp_path / "other.h5", frames=3)
    assert run("label", other).returncode == 0
    theirs = tmp_path / "other.labels.h5"
    before = theirs.read_bytes()
    _one_line_error(run("label", sim_scene, "--out", theirs), "is the label file of another")
    assert theirs.read_bytes() == before
    # eval of one scene's prediction against another names both (as log does)
    ckpt = Path(__file__).resolve().parents[2] / "checkpoints" / "tiny.pt"
    bare = strip_flow_labels(sim_scene, tmp_path / "bare.h5")
    pred = tmp_path / "bare.pred.h5"
    assert run("infer", bare, "--checkpoint", ckpt, "--out", pred).returncode == 0
    _one_line_error(run("eval", pred, "--gt", other), "the prediction of bare.h5, not of other.h5")
    # plot --instances needs no flow labels; the error plot does, and says so
    png = tmp_path / "i.png"
    res = run("plot", bare, "--frame", "0", "--pred", pred, "--instances", "--out", png)
    assert res.returncode == 0 and png.is_file(), res.stderr
    _one_line_error(run("plot", bare, "--frame", "0", "--pred", pred, "--out", tmp_path / "e.png"),
                    "no ground-truth flow for the error plot")  # fmt: skip


def test_user_errors_are_one_line(tmp_path):
    _one_line_error(run("info", tmp_path / "missing.h5"), "missing.h5", "no such file")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"garbage" * 100)
    _one_line_error(run("info", junk), "junk.h5", "not a readable HDF5")
    nan = tmp_path / "nan.h5"
    with h5py.File(nan, "w") as f:
        f.create_group("1").create_dataset("lidar", data=np.full((3, 3), np.nan, np.float32))
        f.create_group("2").create_dataset("lidar", data=np.zeros((3, 3), np.float32))
    _one_line_error(run("info", nan), "nan.h5 [frame 0, t=1]", "NaN")
    one = write_toy_scene(tmp_path / "one.h5", frames=1)
    _one_line_error(run("plot", one, "--frame", "1", "--out", tmp_path / "x.png"), "0..0")
    assert not (tmp_path / "x.png").exists()
    _one_line_error(run("convert", "av2", tmp_path, tmp_path / "o.h5"), "not an AV2 sensor log")
    assert not (tmp_path / "o.h5").exists()
    _one_line_error(run("simulate", tmp_path / "s", "--frames", "0"), "frames")
    _one_line_error(run("demo", tmp_path / "empty"), "no scene files")
    # the named sensors are the flag's choices, so its help lists them and a typo stops
    # before anything is written
    res = run("simulate", tmp_path / "typo", "--sensor", "hdl")
    assert res.returncode == 2 and "invalid choice: 'hdl'" in res.stderr, res.stderr
    assert "'kitti'" in res.stderr and not (tmp_path / "typo").exists()


def test_inputs_are_never_modified(tmp_path):
    path = write_toy_scene(tmp_path / "s.h5")
    before = path.read_bytes()
    main(["info", str(path)])
    main(["plot", str(path), "--out", str(tmp_path / "p.png")])
    assert path.read_bytes() == before


@pytest.mark.parametrize("frames", [2])
def test_demo_writes_a_picture_per_scene(tmp_path, capsys, frames):
    data = tmp_path / "logs"
    data.mkdir()
    with __import__("semanticflow_core.data", fromlist=["SceneWriter"]).SceneWriter(
        data / "a.h5"
    ) as w:
        for i in range(frames):
            w.add(toy_frame(i + 1, 200, seed=i), ego_motion=np.eye(4))
    assert main(["demo", str(data), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "a_topdown.png").exists()
    assert "ground truth 1 pairs, 200 points" in capsys.readouterr().out


def test_simulate_from_a_config_file_resumes_and_saves_the_config(tmp_path, capsys):
    import json

    cfg = tmp_path / "sim.json"
    cfg.write_text(
        json.dumps(
            {"frames": 2, "world": {"cyclists": 0, "turning_cars": 0}, "lidar": {"beams": 16}}
        )
    )
    out = tmp_path / "out"
    assert main(["simulate", str(out), "--config", str(cfg), "--azimuth-steps", "360"]) == 0
    saved = json.loads((out / "simulate_config.json").read_text())
    assert saved["frames"] == 2 and saved["lidar"]["beams"] == 16
    assert saved["lidar"]["azimuth_steps"] == 360 and saved["world"]["cyclists"] == 0
    f = open_scene(out / "scene_000.h5").frame(0)
    assert f.num_points <= 16 * 360
    stamp = (out / "scene_000.h5").stat().st_mtime_ns
    capsys.readouterr()
    # Re-running from the saved config keeps the finished scene and adds the new one.
    assert (
        main(["simulate", str(out), "--config", str(out / "simulate_config.json"), "--scenes", "2"])
        == 0
    )
    assert "kept" in capsys.readouterr().out
    assert (out / "scene_000.h5").stat().st_mtime_ns == stamp
    assert (out / "scene_001.h5").exists()


def test_bad_config_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"frames": "many"}')
    _one_line_error(
        run("simulate", tmp_path / "o", "--config", bad),
        "bad.json",
        "SimConfig.frames: must be int",
    )
    bad.write_text("{not json")
    _one_line_error(run("simulate", tmp_path / "o", "--config", bad), "not valid JSON")
    # found by tests/core/test_fuzz_config.py: a null section loaded, then crashed later
    bad.write_text('{"lidar": null}')
    _one_line_error(
        run("simulate", tmp_path / "o", "--config", bad),
        "bad.json",
        "SimConfig.lidar: must be an object of LidarConfig fields, got None",
    )
    assert not (tmp_path / "o").exists()


def test_a_warning_never_lands_on_a_progress_bar_s_line(capsys):
    """`--drop-invalid`'s warning once continued the bar's line; the bar is now cleared
    (a carriage return and blanks), the warning written, the bar drawn again below."""
    from tqdm import tqdm

    from workbench.cli import _one_line_warning

    bar = tqdm(total=3, desc="label", file=sys.stderr, mininterval=0)
    bar.update(1)
    _one_line_warning("dropped 3 invalid points", UserWarning, "x.py", 1)
    bar.close()
    err = capsys.readouterr().err
    before = err.split("semanticflow: warning: dropped 3 invalid points\n")[0]
    assert before == "" or before.endswith(("\r", "\n")), repr(before[-60:])
    assert "1/3" in before  # the bar was drawn before the warning
