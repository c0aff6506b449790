"""The CLI's subcommands: thin wrappers that call the core and print."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from tqdm import tqdm

from semanticflow_core.atomic import atomic_path
from semanticflow_core.data import open_scene
from semanticflow_core.data.summary import SceneSummary, summarize
from semanticflow_core.errors import InputError


class _Bar:
    """tqdm as a ``progress(done, total)`` callback for the core. A count that starts
    again at 1 opens a new bar, named after the next of ``stages`` when given (the coarse
    stage counts the frames once per pass)."""

    def __init__(self, desc: str, stages: tuple[str, ...] = ()):
        self.bar: tqdm | None = None
        self.desc = desc
        self.stages = stages
        self.opened = 0

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None or self.bar.total != total or done == 1:
            if self.bar is not None:
                self.bar.close()
            desc = self.desc
            if self.stages:
                desc += f" ({self.stages[min(self.opened, len(self.stages) - 1)]})"
            self.bar = tqdm(total=total, desc=desc, unit="frame", leave=False)
            self.opened += 1
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def load_json_config(cls, path: Path):
    """A config dataclass from a JSON file, with errors naming the file."""
    if not path.is_file():
        raise InputError(path, "no such file")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(path, f"not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise InputError(path, "expected a JSON object of config fields")
    try:
        return cls.from_dict(data, source=str(path))
    except InputError as e:
        if e.source == str(path):
            raise
        raise InputError(path, str(e)) from None
    except TypeError as e:
        raise InputError(path, f"bad config value ({e})") from None


def save_json_config(cfg, path: Path) -> None:
    """The resolved config beside an output, so the output can be re-run from it."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(cfg.to_dict(), indent=2, sort_keys=True) + "\n")


def simulate(args: argparse.Namespace) -> int:
    from semanticflow_core.sim import SimConfig, sensor, simulate_scenes

    if args.scenes < 1:
        raise InputError("--scenes", f"must be at least 1, got {args.scenes}")
    cfg = load_json_config(SimConfig, args.config) if args.config else SimConfig()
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
    save_json_config(cfg, config_path)
    bar = _Bar("simulate")
    try:
        paths = simulate_scenes(
            cfg,
            args.out_dir,
            args.scenes,
            progress=bar,
            on_skip=lambda p: print(f"kept {p} (already simulated with this config)"),
            vary=args.vary,
        )
    finally:
        bar.close()
    for p in paths:
        print(f"scene  {p}")
    print(f"config {config_path} (re-run with --config)")
    return 0


def convert_av2(args: argparse.Namespace) -> int:
    from semanticflow_core.data.av2 import convert_av2 as run

    bar = _Bar("convert")
    try:
        n = run(args.log_dir, args.out, progress=bar)
    finally:
        bar.close()
    print(f"wrote {args.out} ({n} frames)")
    return 0


def convert_kitti(args: argparse.Namespace) -> int:
    from semanticflow_core.data.kitti import convert_kitti as run

    bar = _Bar("convert")
    try:
        n = run(args.seq_dir, args.out, poses=args.poses, calib=args.calib, progress=bar)
    finally:
        bar.close()
    print(f"wrote {args.out} ({n} frames)")
    return 0


def format_summary(s: SceneSummary) -> str:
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
    with open_scene(args.scene) as scene:
        print(format_summary(summarize(scene, read_frames=not args.metadata_only)))
    return 0


def plot(args: argparse.Namespace) -> int:
    from .plots import error_png, instances_png, topdown_png

    with open_scene(args.scene) as scene:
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
            if pair.frame0.flow is None or pair.ego_motion is None:
                raise InputError(args.scene, f"frame {args.frame} has no ground-truth flow")
            ts, n = pair.frame0.timestamp_ns, pair.frame0.num_points
            try:
                with h5py.File(args.pred, "r") as f:
                    flow, instance, _ = read_prediction(f, ts, n, args.pred, args.frame)
                    label = _labels(f[str(ts)], args.pred, ts) if args.instances else None
            except OSError as e:
                raise InputError(args.pred, f"not a readable predictions file ({e})") from None
            title = f"{Path(args.scene).name}, frame {args.frame}: {Path(args.pred).name}"
            if args.instances:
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


def demo(args: argparse.Namespace) -> int:
    """The main job on a folder of scenes: each scene's summary and ground-truth statistics,
    a top-down picture, and the coarse pseudo-labels with their quality report."""
    from semanticflow_core.coarse.config import CoarseConfig
    from semanticflow_core.coarse.labels_file import open_labels
    from semanticflow_core.coarse.report import quality_report
    from semanticflow_core.data import scene_files

    from .label import format_report, label_one
    from .log_cmd import record
    from .plots import topdown_png

    if not Path(args.data).is_dir():
        raise InputError(args.data, "no scene files (*.h5) here; run 'make sample-logs'")
    try:
        scenes = scene_files(args.data)
    except InputError:
        raise InputError(args.data, "no scene files (*.h5) here; run 'make sample-logs'") from None
    cfg = CoarseConfig()
    for path in scenes:
        with open_scene(path) as scene:
            print(format_summary(summarize(scene)))
            if scene.num_pairs:
                k = scene.num_pairs // 2
                png = Path(args.out) / f"{path.stem}_topdown.png"
                topdown_png(scene.pair(k), png, title=f"{path.name}, frame {k}")
                print(f"picture      {png}")
        labels = Path(args.out) / f"{path.stem}.labels.h5"
        status, _, seconds = label_one(path, labels, cfg, force=False, show_progress=True)
        print(f"pseudo-labels {labels} ({status})")
        with open_scene(path) as scene:
            rep = quality_report(scene, open_labels(labels, scene))
        if rep is not None:
            print("\ncoarse pseudo-labels against ground truth:\n")
            print(format_report(rep.summary()))
        if args.checkpoint is not None:
            print("\n" + flow_table(path, args.checkpoint))
        print()
    rrds = [str(Path(args.out) / f"{p.stem}.rrd") for p in scenes]
    for path, rrd in zip(scenes, rrds, strict=True):
        ckpt = ["--checkpoint", str(args.checkpoint)] if args.checkpoint else []
        record([str(path), "--save", rrd, *ckpt])
    print(f"\nstep through every stage in Rerun: {rerun_exe()} {' '.join(rrds)}")
    return 0


def rerun_exe() -> str:
    """How to call the viewer: ``rerun`` when it is on PATH, else beside this Python
    (``make demo`` runs from .venv without activating it)."""
    import shutil
    import sys

    beside = Path(sys.executable).parent / "rerun"
    if shutil.which("rerun") or not beside.exists():
        return "rerun"
    try:
        return str(beside.relative_to(Path.cwd()))
    except ValueError:
        return str(beside)


def flow_table(scene_path: Path, checkpoint: Path) -> str:
    """3-way EPE of the trained model beside the ego-motion-only flow, as markdown."""
    from semanticflow_core.eval.scoring import ego_only, score_scene
    from semanticflow_core.model.infer import predict_pair
    from semanticflow_core.train.checkpoint import load_model

    model, cfg, state = load_model(checkpoint)

    def model_flow(pair):
        return predict_pair(model, pair, cfg.data.range_m, cfg.data.remove_ground).flow

    rows = []
    with open_scene(scene_path) as scene:
        for name, fn in (
            (f"SemanticFlow {cfg.preset} (step {state['step']})", model_flow),
            ("ego motion only", ego_only),
        ):
            s = score_scene(scene, fn).summary()
            rows.append(
                f"| {name} | {s['bs']:.4f} | {s['fs']:.4f} | {s['fd']:.4f} | {s['three_way']:.4f} |"
            )
    head = [
        "3-way EPE (m), 70 m box, ground excluded:",
        "",
        "| flow | BS | FS | FD | 3-way |",
        "|---|---:|---:|---:|---:|",
    ]
    return "\n".join(head + rows)
