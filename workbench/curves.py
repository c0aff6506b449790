"""``semanticflow curves RUN [RUN ...] --out PNG``: learning curves from runs'
``metrics.jsonl`` — every training loss term (a moving average over ``--smooth`` steps)
and every validation metric against steps, one column per run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from semanticflow_core.atomic import atomic_path
from semanticflow_core.errors import InputError

_SKIP = {"step", "seconds", "lr", "split"}


def read_metrics(run: Path) -> tuple[list[dict], list[dict]]:
    """(training lines, validation lines) of ``run``'s ``metrics.jsonl``."""
    path = run / "metrics.jsonl"
    if not path.is_file():
        raise InputError(run, "no metrics.jsonl (not a training run folder)")
    rows = []
    for k, line in enumerate(path.read_text().splitlines(), start=1):
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            raise InputError(path, f"line {k} is not JSON") from None
    return [r for r in rows if r.get("split") != "val"], [
        r for r in rows if r.get("split") == "val"
    ]


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (the first points average what there is so far)."""
    c = np.cumsum(np.insert(values, 0, 0.0))
    n = np.minimum(np.arange(1, len(values) + 1), window)
    return (c[1:] - c[np.arange(1, len(values) + 1) - n]) / n


def curves_png(runs: list[Path], out: Path, window: int = 50) -> None:
    """:func:`curves_figure` written to ``out`` (atomically)."""
    import matplotlib.pyplot as plt

    fig = curves_figure(runs, window)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def curves_figure(runs: list[Path], window: int = 50):
    """One column per run: the training loss terms (``window``-step trailing mean, log
    scale) above, the validation EPEs, dynamic IoU and PQ below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = [(r, *read_metrics(r)) for r in runs]
    fig, axes = plt.subplots(2, len(runs), figsize=(6.5 * len(runs), 8), squeeze=False)
    for col, (run, train, val) in enumerate(data):
        ax = axes[0, col]
        steps = np.array([r["step"] for r in train])
        terms = [k for k in train[0] if k not in _SKIP] if train else []
        for k in terms:
            v = np.array([r.get(k, np.nan) for r in train], float)
            ax.plot(
                steps, smooth(np.nan_to_num(v), window), label=k, lw=1.2 if k == "total" else 0.9
            )
        ax.set_yscale("log")
        ax.set_title(f"{run.name}: training loss terms ({window}-step mean)")
        ax.set_xlabel("step")
        ax.legend(fontsize=7, ncol=3)
        ax = axes[1, col]
        if val:
            vs = [r["step"] for r in val]
            for k in ("val/three_way", "val/fd", "val/fs", "val/bs"):
                ax.plot(vs, [r[k] for r in val], marker="o", ms=3, label=k[4:] + " EPE (m)")
            ax.set_ylabel("EPE (m)")
            right = ax.twinx()
            for k, style in (("val/dynamic_iou", "--"), ("val/pq", ":")):
                right.plot(vs, [r[k] for r in val], style, color="k", label=k[4:])
            right.set_ylim(0, 1)
            right.set_ylabel("dynamic IoU, PQ")
            right.legend(loc="upper center", fontsize=7)
            ax.legend(loc="upper right", fontsize=7)
        ax.set_title(f"{run.name}: validation")
        ax.set_xlabel("step")
    fig.tight_layout()
    return fig
