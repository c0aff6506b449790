"""Learning curves: the moving average by hand, a picture from a run's metrics, and
clean refusals."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.pixels import count, rgb
from workbench.curves import curves_figure, read_metrics, smooth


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
    # The total's curve, C0 blue, runs across the top panel; the bottom one has the
    # validation EPEs (C0 is three_way) at one step: its marker only.
    img = rgb(out)
    top, bottom = img[: len(img) // 2], img[len(img) // 2 :]
    assert count(top, "#1f77b4") > 300 and 10 < count(bottom, "#1f77b4") < 150


def test_curves_plot_the_smoothed_terms_and_the_validation(tmp_path):
    import matplotlib.pyplot as plt

    fig = curves_figure([_run(tmp_path)], window=4)
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    assert set(lines) == {"total", "chamfer"}  # lr and step are not loss terms
    s = np.arange(1, 21)
    np.testing.assert_allclose(lines["total"].get_xdata(), s)
    # window 4 by hand at step 4: (1 + 1/2 + 1/3 + 1/4) / 4
    assert lines["total"].get_ydata()[3] == pytest.approx((1 + 1 / 2 + 1 / 3 + 1 / 4) / 4)
    np.testing.assert_allclose(lines["chamfer"].get_ydata(), smooth(0.5 / s, 4))
    val = {
        ln.get_label(): (list(ln.get_xdata()), list(ln.get_ydata()))
        for ln in fig.axes[1].get_lines()
    }
    assert val["three_way EPE (m)"] == ([10], [0.1]) and len(val) == 4
    plt.close(fig)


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
