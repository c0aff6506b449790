"""``semanticflow log``: step through a scene and log every stage to Rerun."""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import warnings
from contextlib import ExitStack
from pathlib import Path

from semanticflow_core.config import field_choices, field_help

from ..rerun_log.config import LAYER_GROUPS, LogConfig, parse_layers
from .common import (
    Bar,
    add_coarse_flags,
    add_drop_invalid,
    coarse_config,
    frames_text,
    rerun_exe,
)


def register(sub) -> None:
    from ..rerun_log.setup import add_args

    p = sub.add_parser(
        "log",
        help="log a scene's stages (data, coarse, model, losses, metrics) to Rerun",
        description="Runs the coarse stage (and the model with --checkpoint) over the frames "
        "with a Trace and logs everything to Rerun: --save OUT.rrd, --spawn, --serve or "
        "--connect.",
    )
    p.add_argument("scene", type=Path)
    p.add_argument("--checkpoint", type=Path, help="a trained model: log its flow, GRU "
                   "iterations, instances and loss heatmaps")  # fmt: skip
    p.add_argument("--pred", type=Path, help="model A from its predictions file (of infer) "
                   "instead of --checkpoint: no GRU iterations or loss heatmaps")  # fmt: skip
    p.add_argument("--compare", type=Path, metavar="B.pt", help="model B's checkpoint: log its "
                   "layers under world/ego/compare and the per-point delta B − A")  # fmt: skip
    p.add_argument("--compare-pred", type=Path, metavar="B.h5",
                   help="model B from its predictions file (instead of --compare)")  # fmt: skip
    p.add_argument("--preset", help="refuse a checkpoint from another preset")
    p.add_argument("--labels", type=Path, help="read the pseudo-labels from this sidecar "
                   "instead of computing them (no ψ sources or ICP residuals then)")  # fmt: skip
    p.add_argument("--frames", help="A:B, the frames to log (default: all)")
    add_coarse_flags(p, presets=False)
    p.add_argument("--context", type=int, default=3, help="frames labelled on each side of "
                   "the range for DUFOMap and consensus (default %(default)s)")  # fmt: skip
    p.add_argument("--arrow-every", type=int, help=field_help(LogConfig, "arrow_every"))
    p.add_argument("--arrows", choices=field_choices(LogConfig, "arrows"),
                   help=field_help(LogConfig, "arrows"))  # fmt: skip
    p.add_argument("--layers", help=field_help(LogConfig, "layers") + " (docs/rerun.md)")
    p.add_argument("--no-gru", action="store_true", help="skip the GRU iterations")
    p.add_argument("--no-losses", action="store_true", help="skip the loss heatmaps")
    p.add_argument("--device", default="cpu")
    add_args(p)
    add_drop_invalid(p)
    p.set_defaults(func=run)


def log_config(args: argparse.Namespace) -> LogConfig:
    over = {}
    if args.arrow_every is not None:
        over["arrow_every"] = args.arrow_every
    if args.arrows:
        over["arrows"] = args.arrows
    groups = parse_layers(args.layers or LogConfig().layers)
    if args.no_gru:
        groups -= {"gru", "gru_labels"}
    if args.no_losses:
        groups -= {"losses"}
    over["layers"] = ",".join(g for g in LAYER_GROUPS if g in groups) or "none"
    return dataclasses.replace(LogConfig(), **over)


def run(args: argparse.Namespace) -> int:
    from ..rerun_log.setup import Sink

    sink = Sink.of(args)
    count = log_scene(
        args.scene,
        sink,
        frames=args.frames,
        checkpoint=args.checkpoint,
        preset=args.preset,
        pred=args.pred,
        compare=args.compare,
        compare_pred=args.compare_pred,
        labels=args.labels,
        coarse=coarse_config(args.config),
        context=args.context,
        cfg=log_config(args),
        device=args.device,
        drop_invalid=args.drop_invalid,
    )
    where = f"wrote {sink.save}" if sink.save else "logged"
    print(f"semanticflow: {where}: {frames_text(count)} of {args.scene.name}")
    if sink.save:
        print(f"open it with: {rerun_exe()} {sink.save}")
    return 0


def log_scene(
    scene_path: Path,
    sink,
    *,
    frames: str | None = None,
    checkpoint: Path | None = None,
    preset: str | None = None,
    labels: Path | None = None,
    coarse=None,
    context: int = 3,
    cfg: LogConfig | None = None,
    device: str = "cpu",
    pred: Path | None = None,
    compare: Path | None = None,
    compare_pred: Path | None = None,
    drop_invalid: bool = False,
) -> int:
    """Log ``frames`` (``A:B``, default all) of a scene into ``sink`` (a
    :class:`~workbench.rerun_log.setup.Sink`); the number of frames logged. Model A is
    ``checkpoint`` or the predictions file ``pred``; with model B (``compare`` or
    ``compare_pred``) the recording is an A/B one (Compare tab, ``world/ego/compare``)."""
    # Imported here: torch and the model would slow every other command's start.
    from semanticflow_core.coarse.config import CoarseConfig
    from semanticflow_core.coarse.labels_file import open_labels
    from semanticflow_core.data import open_scene
    from semanticflow_core.data.scene_range import parse_frames
    from semanticflow_core.inspect import inspect_scene, load_setup
    from semanticflow_core.inspect.compare import compare_state

    from ..rerun_log.blueprint import default_blueprint
    from ..rerun_log.logger import FrameLogger, log_static
    from ..rerun_log.setup import check_sink, close_stream, import_rerun, open_stream

    import_rerun()  # the install hint first, when rerun is missing
    check_sink(sink)
    cfg = cfg or LogConfig()
    coarse = coarse or CoarseConfig()
    _check_models(checkpoint, pred, compare, compare_pred)
    with open_scene(scene_path, drop_invalid) as scene, ExitStack() as files:
        # Everything that can be wrong with the inputs is found before a file is opened.
        selected = parse_frames(frames, len(scene))
        wanted = [i for i in selected if i + 1 < len(scene)]
        lab = open_labels(labels, scene) if labels else None
        for line in lab.warnings if lab else ():  # what `label` found over the scene
            warnings.warn(f"{labels}: {line}", stacklevel=1)
        model = load_setup(checkpoint, device, preset) if checkpoint else None
        model_b = load_setup(compare, device, preset) if compare else None
        read_a = _reader(files, pred, scene, wanted)
        read_b = _reader(files, compare_pred, scene, wanted)
        configs = {"coarse": coarse.to_dict(), "log": cfg.to_dict()}
        if lab is not None:
            configs["coarse (labels file)"] = lab.attrs.get("config", {})
        if model is not None:
            configs["checkpoint"] = {"path": str(checkpoint), "crop_m": model.crop_m,
                                     "remove_ground": model.remove_ground}  # fmt: skip
        if pred:
            configs["predictions"] = {"path": str(pred)}
        ab = model_b is not None or read_b is not None
        if ab:
            configs["compare (B)"] = {"path": str(compare or compare_pred)}
        states = inspect_scene(scene, selected, coarse, model, lab, context,
                               progress=Bar("log"), predictions=read_a)  # fmt: skip
        first = next(states)  # validates the range before a recording is opened
        # no flow labels, a model and poses (a real sequence): the harm layout
        bp = default_blueprint(compare=ab, harm=first.harm is not None, losses=bool(first.losses))
        rec = open_stream(sink, bp)
        ok = False
        try:
            log_static(rec, configs)
            logger = FrameLogger(rec, cfg, configs)
            count = 0
            for state in itertools.chain([first], states):
                b = None
                if ab:
                    pb = read_b(state.index, state.pair) if read_b else None
                    b = compare_state(state, model_b, pb)
                logger.log(state, b)
                count += 1
            ok = True
        finally:
            close_stream(rec, sink, ok)
    return count


def _check_models(checkpoint, pred, compare, compare_pred) -> None:
    """One source per model, and B only beside an A."""
    from semanticflow_core.errors import InputError

    if checkpoint and pred:
        raise InputError("--pred", "model A is --checkpoint or --pred, not both")
    if compare and compare_pred:
        raise InputError("--compare-pred", "model B is --compare or --compare-pred, not both")
    if (compare or compare_pred) and not (checkpoint or pred):
        flag = "--compare" if compare else "--compare-pred"
        raise InputError(flag, "needs model A: --checkpoint A.pt or --pred A.h5")


def _reader(files: ExitStack, path: Path | None, scene, wanted: list[int]):
    """``(index, pair) -> Prediction`` from the predictions file ``path``, opened (and
    checked against the ``wanted`` frames of ``scene``) into ``files``; None without one."""
    if path is None:
        return None
    from semanticflow_core.eval.evaluate import open_predictions
    from semanticflow_core.inspect.predictions import file_prediction

    from .review_commands import check_predictions_scene

    check_predictions_scene(path, scene, wanted)  # another scene's: name both
    f = files.enter_context(open_predictions(path, scene, wanted))
    return lambda i, pair: file_prediction(f, pair, path, i)
