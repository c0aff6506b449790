"""Learning curves: the moving average by hand, a picture from a run's metrics, and
clean refusals."""

import json
import subprocess
import sys

import numpy as np

from workbench.curves import read_metrics, smooth


def test_trailing_moving_average_by_hand():
    np.testing.assert_allclose(smooth(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1.0, 2.0, 4.0, 6.0])
    np.testing.assert_allclose(smooth(np.array([2.0, 4.0]), 10), [2.0, 3.0])


def _run(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    lines = [{"step": s, "total": 1.0 / s, "chamfer": 0.5 / s, "lr": 1e-3} for s in range(1, 21)]
    lines.insert(
        10,
        {
            "step": 10,
            "split": "val",
            **{f"val/{k}": 0.1 for k in ("three_way", "bs", "fs", "fd", "dynamic_iou", "pq", "f1")},
        },
    )
    (run / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    return run


def test_curves_png_from_a_run(tmp_path):
    run = _run(tmp_path)
    train, val = read_metrics(run)
    assert len(train) == 20 and [v["step"] for v in val] == [10]
    out = tmp_path / "curves.png"
    cmd = [sys.executable, "-m", "workbench.cli", "curves", str(run), "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_curves_refuse_bad_runs(tmp_path):
    out = tmp_path / "c.png"
    cmd = [sys.executable, "-m", "workbench.cli", "curves", str(tmp_path), "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 2 and "no metrics.jsonl" in r.stderr and "Traceback" not in r.stderr
    run = _run(tmp_path)
    (run / "metrics.jsonl").write_text('{"step": 1}\nnot json\n')
    cmd[4] = str(run)
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 2 and "line 2 is not JSON" in r.stderr
    assert not out.exists()
