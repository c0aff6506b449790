"""``semanticflow train --rerun``: loss curves as they happen, and every N steps the
model's prediction on a validation frame, logged on a ``step`` timeline.

The validation frame's data and pseudo-labels are computed once; each N-th step runs
the model on it (no gradients) and logs it through the same :class:`FrameLogger` as
``semanticflow log``, so scrubbing ``step`` shows the flow, instances and loss heatmaps
learning.
"""

from __future__ import annotations

import math
from pathlib import Path

from semanticflow_core.atomic import check_output_file
from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.window import label_frames
from semanticflow_core.data.scene import Scene
from semanticflow_core.errors import InputError
from semanticflow_core.inspect import ModelSetup, frame_state
from semanticflow_core.train.config import TrainConfig

from . import entities as E
from .config import LogConfig
from .logger import FrameLogger, log_static
from .setup import APP_ID, import_rerun

# Every layer but the GRU iterations: the live view shows one validation frame per update.
LIVE_LAYERS = "lidar,coarse,icp,flow,confusion,instances,slots,losses"
STEP = "step"


def training_blueprint():
    import_rerun()
    import rerun.blueprint as rrb

    from .blueprint import _eye

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                name="Validation frame",
                origin=E.WORLD,
                contents=[
                    f"+ {E.PC0}",
                    f"+ {E.FLOW_PRED}",
                    f"+ {E.FLOW_GT}",
                    f"+ {E.INSTANCES_PRED}",
                    f"+ {E.EGO}",
                ],
                eye_controls=_eye(rrb),
                background=(18, 18, 24),
            ),  # fmt: skip
            rrb.Vertical(
                rrb.TimeSeriesView(name="Training loss", origin=f"{E.TRAIN}/loss"),
                rrb.TimeSeriesView(name="Validation losses", origin=f"{E.METRICS}/loss"),
                rrb.TimeSeriesView(
                    name="Validation EPE (m)",
                    origin=f"{E.METRICS}/flow",
                    contents=["+ $origin/**", "- $origin/bucket/**"],
                ),
                rrb.TextDocumentView(name="Frame", origin=E.DOC),
            ),
            column_shares=[3, 2],
        ),
        rrb.SelectionPanel(expanded=False),
        rrb.TimePanel(state="collapsed", timeline=STEP),
        collapse_panels=False,
    )


def open_live_stream(sink: str | None):
    """The stream for ``--rerun [SINK]``: no SINK spawns a viewer, a ``.rrd`` path saves,
    a ``rerun+http://`` URL connects to a running viewer."""
    import os

    rr = import_rerun()
    if sink is None and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise InputError("--rerun", "no display to open a viewer on: give OUT.rrd or a "
                         "rerun+http:// URL")  # fmt: skip
    rec = rr.RecordingStream(f"{APP_ID}-train")
    bp = training_blueprint()
    if sink is None:
        rec.spawn(default_blueprint=bp)
    elif sink.startswith(("rerun://", "rerun+http://", "rerun+https://")):
        rec.connect_grpc(sink, default_blueprint=bp)
    elif sink.endswith(".rrd"):
        check_output_file(sink)
        Path(sink).parent.mkdir(parents=True, exist_ok=True)  # as for every other output
        rec.save(sink, default_blueprint=bp)
    else:
        raise InputError("--rerun", f"'{sink}' is neither a .rrd path nor a rerun+http:// URL")
    return rec


class LiveView:
    """Callbacks for :func:`semanticflow_core.train.loop.train`."""

    def __init__(
        self, rec, cfg: TrainConfig, scene: Path, frame: int, every: int, device: str = "cpu"
    ):
        if every < 1:
            raise InputError("--rerun-every", f"must be at least 1, got {every}")
        self.rec, self.cfg, self.every, self.device = rec, cfg, every, device
        with Scene(scene) as s:
            if not 0 <= frame < s.num_pairs:
                raise InputError(scene, f"validation frame {frame} has no successor "
                                 f"(the scene has {len(s)} frames)")  # fmt: skip
            self.pair = s.pair(frame)
            coarse: CoarseConfig = cfg.coarse
            labs = [lab for _, lab in label_frames(s, frame, frame + 2, coarse, context=2)]
        self.frame = frame
        self.labels, self.labels1 = labs
        self.logger = FrameLogger(rec, LogConfig(layers=LIVE_LAYERS))
        log_static(rec, {"train": cfg.to_dict(), "validation": {"scene": str(scene),
                                                                 "frame": frame}})  # fmt: skip
        self._total = cfg.steps

    def progress(self, step: int, total: int, logs: dict) -> None:
        rr = import_rerun()
        self.rec.set_time(STEP, sequence=step)
        for k, v in logs.items():
            if k not in ("step", "seconds") and math.isfinite(v):
                self.rec.log(f"{E.TRAIN}/loss/{k}", rr.Scalars(float(v)))
        if "seconds" in logs:
            self.rec.log(f"{E.TRAIN}/seconds_per_step", rr.Scalars(float(logs["seconds"])))

    def on_step(self, step: int, model) -> None:
        if step % self.every and step != self._total:
            return
        was_training = model.training
        model.eval()
        try:
            setup = ModelSetup(
                model, self.cfg.inference_crop_m, self.cfg.data.remove_ground, self.cfg.loss,
                self.device, self.cfg.seed,
            )  # fmt: skip
            state = frame_state(self.frame, self.pair, self.labels, self.labels1, setup)
        finally:
            model.train(was_training)
        self.rec.set_time(STEP, sequence=step)
        self.logger.log(state)
