"""Scenes in and out: ``simulate``, ``convert av2|kitti|points``, ``info`` and ``plot``."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from semanticflow_core.config import field_help
from semanticflow_core.errors import InputError

from .batch import add_ray_flag
from .common import Bar, add_drop_invalid, frames_text


def register(sub) -> None:
    from semanticflow_core.sim.config import LidarConfig, SimConfig
    from semanticflow_core.sim.variety import SENSORS, STREETS

    s = sub.add_parser("simulate", help="simulate LiDAR traffic scenes with exact ground truth")
    s.add_argument("out_dir", type=Path, help="folder for scene_000.h5, scene_001.h5, ...")
    s.add_argument("--scenes", type=int, default=1, help="number of scenes (default %(default)s)")
    s.add_argument(
        "--config",
        type=Path,
        help="a SimConfig as JSON (any field: density, counts, speeds); flags override it",
    )
    s.add_argument("--frames", type=int, help=field_help(SimConfig, "frames"))
    s.add_argument("--seed", type=int, help=field_help(SimConfig, "seed"))
    s.add_argument("--beams", type=int, help=field_help(LidarConfig, "beams"))
    s.add_argument("--azimuth-steps", type=int, help=field_help(LidarConfig, "azimuth_steps"))
    s.add_argument(
        "--sensor",
        choices=sorted(SENSORS),
        help="a named LiDAR close to a dataset's (default: the LidarConfig defaults, vlp32)",
    )
    s.add_argument(
        "--vary",
        action="store_true",
        help="draw each scene's sensor, noise, traffic density and speeds from its seed "
        "(training data)",
    )
    s.add_argument(
        "--street",
        choices=STREETS,
        default="plain",
        help="real: add curbs, see-through vegetation, hedges, signs and street furniture "
        "(all static) and a 1.6-2.0 m sensor height, drawn per scene "
        "(default %(default)s: the street as before)",
    )
    s.set_defaults(func=simulate)

    c = sub.add_parser("convert", help="convert a dataset log into a scene file")
    csub = c.add_subparsers(dest="dataset", required=True, metavar="DATASET")
    av2 = csub.add_parser(
        "av2", help="an Argoverse 2 sensor-dataset log, or a split folder of them"
    )
    av2.add_argument(
        "log_dir",
        type=Path,
        help="the log folder (with sensors/lidar/), or a split folder (train/, val/) of logs",
    )
    av2.add_argument(
        "out",
        type=Path,
        help="output scene file (.h5); for a split folder, an output folder (LOG_ID.h5 each)",
    )
    av2.add_argument("--jobs", type=int, default=1, help="convert this many logs in parallel")
    add_ray_flag(av2)
    av2.set_defaults(func=convert_av2)
    kitti = csub.add_parser("kitti", help="a KITTI odometry sequence (velodyne/*.bin, poses)")
    kitti.add_argument("seq_dir", type=Path, help="the sequence folder (with velodyne/)")
    kitti.add_argument("out", type=Path, help="output scene file (.h5)")
    kitti.add_argument("--poses", type=Path, help="cam0 poses (default: SEQ/../../poses/<SEQ>.txt)")
    kitti.add_argument("--calib", type=Path, help="calib.txt with Tr (default: SEQ/calib.txt)")
    kitti.add_argument(
        "--frames",
        metavar="A:B",
        help="convert only these sweeps (slice of the sorted sweeps, e.g. 0:20 to keep "
        "the rest for validation)",
    )
    kitti.set_defaults(func=convert_kitti, outputs=("out",))
    _register_points(csub)

    i = sub.add_parser("info", help="print a scene's summary and ground-truth statistics")
    i.add_argument("scene", type=Path)
    i.add_argument(
        "--metadata-only",
        action="store_true",
        help="do not read frames (no validation, no ground-truth statistics)",
    )
    add_drop_invalid(i)
    i.set_defaults(func=info)

    pl = sub.add_parser("plot", help="write a top-down picture of one frame and its flow")
    pl.add_argument("scene", type=Path)
    pl.add_argument("--frame", type=int, default=0, help="frame index (default %(default)s)")
    pl.add_argument("--out", type=Path, required=True, help="output .png")
    pl.add_argument("--extent", type=float, default=50.0, help="half width of the view (m)")
    pl.add_argument(
        "--pred",
        type=Path,
        help="predictions file (semanticflow infer): draw where its flow is wrong instead",
    )
    pl.add_argument(
        "--instances",
        action="store_true",
        help="with --pred: draw the true moving objects, the mask argmax and the predicted "
        "instances instead of the flow error",
    )
    add_drop_invalid(pl)
    pl.set_defaults(func=plot, outputs=("out",))


def simulate(args: argparse.Namespace) -> int:
    from semanticflow_core.sim import SimConfig, sensor, simulate_scenes

    if args.scenes < 1:
        raise InputError("--scenes", f"must be at least 1, got {args.scenes}")
    out = Path(args.out_dir)
    blocker = next((p for p in (out, *out.parents) if p.exists()), None)
    if blocker is not None and not blocker.is_dir():
        raise InputError(out, f"{blocker} is a file; simulate writes a folder of scenes")
    cfg = SimConfig.load(args.config) if args.config else SimConfig()
    if args.sensor:
        cfg = dataclasses.replace(cfg, lidar=sensor(args.sensor))
    top = {k: v for k, v in (("frames", args.frames), ("seed", args.seed)) if v is not None}
    lidar = {
        k: v
        for k, v in (("beams", args.beams), ("azimuth_steps", args.azimuth_steps))
        if v is not None
    }
    cfg = dataclasses.replace(cfg, **top, lidar=dataclasses.replace(cfg.lidar, **lidar))
    config_path = Path(args.out_dir) / "simulate_config.json"
    cfg.save(config_path)
    bar = Bar("simulate")
    try:
        paths = simulate_scenes(
            cfg,
            args.out_dir,
            args.scenes,
            progress=bar,
            on_skip=lambda p: print(f"kept {p} (already simulated with this config)"),
            vary=args.vary,
            street=args.street,
        )
    finally:
        bar.close()
    for p in paths:
        print(f"scene  {p}")
    print(f"config {config_path} (re-run with --config)")
    return 0


def convert_av2(args: argparse.Namespace) -> int:
    from semanticflow_core.atomic import check_output_file
    from semanticflow_core.data.av2 import convert_av2 as run

    if args.jobs < 1:
        raise InputError("--jobs", f"must be at least 1, got {args.jobs}")
    logs = _av2_split(args.log_dir)
    if logs is not None:
        return _convert_av2_split(logs, args.out, args.jobs, args.ray)
    if args.ray is not None:
        raise InputError("--ray", f"{args.log_dir} is one log; --ray takes a split folder of logs")
    check_output_file(args.out)
    bar = Bar("convert")
    try:
        n = run(args.log_dir, args.out, progress=bar)
    finally:
        bar.close()
    print(f"wrote {args.out} ({frames_text(n)})")
    return 0


def _av2_split(root: Path) -> list[Path] | None:
    """The logs of a split folder (sub-folders with sensors/lidar/), or None where ``root``
    is not one (a log itself, or not a folder: the single-log reader says what is wrong)."""
    if not root.is_dir() or (root / "sensors").is_dir():
        return None
    logs = sorted(p for p in root.iterdir() if (p / "sensors" / "lidar").is_dir())
    return logs or None


def convert_av2_log(log: Path, out: Path) -> tuple[Path, int]:
    """One log of a split (in a worker process): (output, frames written)."""
    from semanticflow_core.data.av2 import convert_av2 as run

    return out, run(log, out)


def _convert_av2_split(logs: list[Path], out_dir: Path, jobs: int, ray: str | None) -> int:
    from .batch import report_failures, run_batch

    if out_dir.suffix == ".h5" or out_dir.is_file():
        raise InputError(out_dir, "with a folder of logs the output must be a folder")
    todo = [(log, out_dir / f"{log.name}.h5") for log in logs]
    # A scene under its final name is whole (written to a temporary name, then renamed).
    work = [(log, out) for log, out in todo if not out.is_file()]
    out_dir.mkdir(parents=True, exist_ok=True)
    batch = run_batch(convert_av2_log, work, jobs, "convert", "log", ray)
    for out, n in batch.done:
        print(f"wrote {out} ({frames_text(n)})")
    skipped = len(todo) - len(work)
    ok = len(batch.done)
    print(f"{ok} of {len(logs)} logs converted now, {skipped} already done, into {out_dir}")
    return report_failures(batch, len(work), "logs")


def convert_kitti(args: argparse.Namespace) -> int:
    from semanticflow_core.data.kitti import convert_kitti as run

    bar = Bar("convert")
    try:
        n = run(
            args.seq_dir,
            args.out,
            poses=args.poses,
            calib=args.calib,
            progress=bar,
            frames=args.frames,
        )
    finally:
        bar.close()
    print(f"wrote {args.out} ({frames_text(n)})")
    return 0


def _register_points(csub) -> None:
    from semanticflow_core.data.points import PointsConfig
    from semanticflow_core.data.poses import POSE_FORMATS, TIMESTAMP_UNITS

    def h(name: str) -> str:  # without the defaults that say nothing
        text = field_help(PointsConfig, name)
        for empty in (" (default ())", " (default None)", " (default False)"):
            text = text.removesuffix(empty)
        return text

    p = csub.add_parser(
        "points", help="a folder of your own sweeps (.pcd, .ply, .npy, .npz, .bin) and poses"
    )
    p.add_argument("folder", type=Path, help="the folder of sweep files, one kind, name order")
    p.add_argument("out", type=Path, help="output scene file (.h5)")
    p.add_argument("--columns", metavar="x,y,z,...", help=h("columns"))
    p.add_argument("--bin-columns", type=int, default=4, metavar="N", help=h("bin_columns"))
    p.add_argument(
        "--poses",
        type=Path,
        help="one pose per sweep, in the frame --frame names (world<-sensor or world<-ego): "
        "a file, or a folder of one pose file per sweep (matched by name or natural order); "
        "without it the scene has no poses and ego motion is estimated",
    )
    p.add_argument("--pose-format", choices=POSE_FORMATS, default="auto", help=h("pose_format"))
    p.add_argument(
        "--timestamps",
        type=Path,
        help="one time per line, per sweep (default: the TUM pose file's, else --rate)",
    )
    p.add_argument(
        "--timestamp-unit", choices=TIMESTAMP_UNITS, default="s", help=h("timestamp_unit")
    )
    p.add_argument("--rate", type=float, default=10.0, metavar="HZ", help=h("rate_hz"))
    p.add_argument("--sensor-height", type=float, metavar="M", help=h("sensor_height_m"))
    p.add_argument(
        "--extrinsic", type=Path, help="a 4 x 4 (or 3 x 4) ego<-sensor matrix, row-major"
    )
    p.add_argument("--frame", choices=("sensor", "ego"), default="sensor", help=h("frame"))
    p.add_argument(
        "--ego-box",
        metavar="XMIN,XMAX,YMIN,YMAX",
        help=h("ego_box") + "; write --ego-box=-2,2,-1,1 when it starts with a minus",
    )
    p.add_argument("--drop-invalid", action="store_true", help=h("drop_invalid"))
    p.set_defaults(func=convert_points, outputs=("out",))


# a PointsConfig field -> the flag that sets it (its errors name the flag)
_POINTS_FLAGS = {
    "columns": "--columns",
    "bin_columns": "--bin-columns",
    "rate_hz": "--rate",
    "sensor_height_m": "--sensor-height",
    "ego_box": "--ego-box",
}


def _number_list(flag: str, text: str, count: int) -> tuple[float, ...]:
    parts = [t.strip() for t in text.split(",")]
    try:
        vals = tuple(float(t) for t in parts)
    except ValueError:
        raise InputError(
            flag, f"expected {count} numbers separated by commas, got {text!r}"
        ) from None
    if len(vals) != count:
        raise InputError(flag, f"expected {count} numbers separated by commas, got {len(vals)}")
    return vals


def convert_points(args: argparse.Namespace) -> int:
    from semanticflow_core.data.points import PointsConfig
    from semanticflow_core.data.points import convert_points as run

    cols = () if args.columns is None else tuple(c.strip() for c in args.columns.split(","))
    box = None
    if args.ego_box is not None:
        x0, x1, y0, y1 = _number_list("--ego-box", args.ego_box, 4)
        box = (x0, x1, y0, y1)
    try:
        cfg = PointsConfig(
            columns=cols,
            bin_columns=args.bin_columns,
            pose_format=args.pose_format,
            timestamp_unit=args.timestamp_unit,
            rate_hz=args.rate,
            sensor_height_m=args.sensor_height,
            frame=args.frame,
            ego_box=box,
            drop_invalid=args.drop_invalid,
        )
    except InputError as e:
        field = (e.source or "").removeprefix("PointsConfig.")
        if field in _POINTS_FLAGS:
            raise InputError(_POINTS_FLAGS[field], e.problem) from None
        raise
    bar = Bar("convert")
    try:
        rep = run(
            args.folder,
            args.out,
            cfg,
            poses=args.poses,
            timestamps=args.timestamps,
            extrinsic=args.extrinsic,
            progress=bar,
        )
    finally:
        bar.close()
    poses = f"poses {rep.pose_format}" if rep.pose_format else "no poses (ego motion is estimated)"
    dt = "" if rep.frames < 2 else f", median interval {rep.median_interval_s:.3f} s"
    print(
        f"wrote {args.out} ({rep.frames} frames, {rep.points} points; {poses}; "
        f"timestamps from {rep.timestamps_from}{dt})"
    )
    if cfg.ego_box is not None:
        kept = rep.points + rep.box_dropped
        share = 100.0 * rep.box_dropped / max(kept, 1)
        print(
            f"ego box: dropped {rep.box_dropped} of {kept} points ({share:.2f}%) "
            f"over {rep.frames} frames"
        )
    return 0


def format_summary(s) -> str:
    """``info``'s text of a :class:`SceneSummary`."""
    lines = [
        f"scene        {s.path}",
        f"source       {s.source}",
        f"frames       {s.frames} over {s.duration_s:.2f} s",
        f"points       min {s.points_min}  mean {s.points_mean:.0f}  max {s.points_max}",
        f"poses        {'yes' if s.has_poses else 'no (ego motion will be estimated)'}",
        f"ground mask  {'yes' if s.has_ground else 'no'}",
        f"sensor pose  {'yes' if s.has_sensor_pose else 'no (lidar at the ego origin)'}",
    ]
    g = s.gt
    if g is None:
        lines.append("ground truth none")
        return "\n".join(lines)
    pct = 100.0 / max(g.points, 1)
    lines += [
        f"ground truth {g.pairs} pairs, {g.points} points, {g.valid * pct:.1f}% valid",
        "",
        "| class                   | points | share |",
        "|-------------------------|-------:|------:|",
        f"| background static (BS)  | {g.background_static} | {g.background_static * pct:.2f}% |",
        f"| foreground static (FS)  | {g.foreground_static} | {g.foreground_static * pct:.2f}% |",
        f"| foreground dynamic (FD) | {g.foreground_dynamic} | {g.foreground_dynamic * pct:.2f}% |",
        f"| background dynamic      | {g.background_dynamic} | {g.background_dynamic * pct:.2f}% |",
        "",
        f"instances    {g.instances} ({g.dynamic_instances} moving), "
        f"fastest residual {g.max_speed_mps:.1f} m/s",
        "categories   " + ", ".join(f"{k.lower()} {v}" for k, v in g.category_points.items()),
    ]
    return "\n".join(lines)


def info(args: argparse.Namespace) -> int:
    from semanticflow_core.data import open_scene
    from semanticflow_core.data.summary import summarize

    with open_scene(args.scene, args.drop_invalid) as scene:
        print(format_summary(summarize(scene, read_frames=not args.metadata_only)))
    return 0


def plot(args: argparse.Namespace) -> int:
    from semanticflow_core.data import open_scene

    from ..plots import error_png, instances_png, topdown_png

    with open_scene(args.scene, args.drop_invalid) as scene:
        if args.instances and args.pred is None:
            raise InputError("--instances", "needs --pred PRED.h5")
        if args.pred is not None:
            if scene.num_pairs == 0:
                raise InputError(args.scene, "the scene has only one frame; a pair needs two")
            if not 0 <= args.frame < scene.num_pairs:  # predictions are per pair: not the last
                raise InputError(
                    args.scene, f"--frame must be in 0..{scene.num_pairs - 1} with --pred"
                )
            import h5py

            from semanticflow_core.eval.evaluate import read_prediction

            pair = scene.pair(args.frame)
            no_gt = pair.frame0.flow is None or pair.ego_motion is None
            if no_gt and not args.instances:  # the error plot needs it; --instances does not
                raise InputError(
                    args.scene,
                    f"frame {args.frame} has no ground-truth flow for the error plot "
                    "(--instances draws the predicted instances without it)",
                )
            ts, n = pair.frame0.timestamp_ns, pair.frame0.num_points
            try:
                with h5py.File(args.pred, "r") as f:
                    flow, instance, _ = read_prediction(f, ts, n, args.pred, args.frame)
                    label = _labels(f[str(ts)], args.pred, ts) if args.instances else None
            except OSError as e:
                raise InputError(args.pred, f"not a readable predictions file ({e})") from None
            title = f"{Path(args.scene).name}, frame {args.frame}: {Path(args.pred).name}"
            if args.instances and label is not None:
                instances_png(pair, label, instance, args.out, extent_m=args.extent, title=title)
            else:
                error_png(pair, flow, args.out, extent_m=args.extent, title=title)
            print(f"wrote {args.out}")
            return 0
        if not 0 <= args.frame < len(scene):
            raise InputError(args.scene, f"--frame must be in 0..{len(scene) - 1}")
        last = args.frame == len(scene) - 1  # the last sweep has no t+1: no flow arrows
        topdown_png(
            scene.frame(args.frame) if last else scene.pair(args.frame),
            args.out,
            extent_m=args.extent,
            title=f"{Path(args.scene).name}, frame {args.frame}" + (" (last)" if last else ""),
        )
    print(f"wrote {args.out}")
    return 0


def _labels(group, path: Path, ts: int):
    if "label" not in group:
        raise InputError(path, f"frame {ts} lacks 'label'")
    return group["label"][()]
