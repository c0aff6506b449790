"""Logging a :class:`FrameState` to Rerun: one ``log_<layer>`` function per layer of the
entity tree (:mod:`.entities`), wired by :class:`FrameLogger`.

Each frame is sent as soon as it is computed and nothing of it is kept, so logging a
150-frame scene holds one frame at a time (the trajectory's poses excepted).
"""

from __future__ import annotations

import json
import math

import numpy as np

from semanticflow_core.geometry import inv_se3, transform_points
from semanticflow_core.inspect import FrameState
from semanticflow_core.inspect.compare import EPE_DELTA, ab_delta

from .. import palette
from ..frame_geometry import display_motion, pc1_in_t
from . import entities as E
from .config import LogConfig, parse_layers
from .layers import (
    PSI_NAMES,
    arrow_selection,
    arrow_vectors,
    ids_in,
    psi_sources,
    residual_classes,
    residual_legend,
    scored,
)

# ICP residuals above 10 cm are outliers in any scene: a fixed scale compares frames.
ICP_RESIDUAL_MAX_M = 0.1


def _same(path: str) -> str:
    return path


def _rr():
    from .setup import import_rerun

    return import_rerun()


def log_static(rec, configs: dict[str, dict]) -> None:
    """World axes, the fixed annotation contexts, and the run's configs (static)."""
    rr = _rr()
    rec.log(E.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(E.DYNAMIC, _context({k: (v, palette.DYNAMIC_SOURCES[k]) for k, v in PSI_NAMES.items()}),
            static=True)  # fmt: skip
    rec.log(E.FLOW_CONFUSION, _context(palette.CONFUSION), static=True)
    rec.log(E.FLOW_RESIDUAL, _context(residual_legend()), static=True)
    text = "\n\n".join(
        f"### {name}\n```json\n{json.dumps(cfg, indent=1, sort_keys=True)}\n```"
        for name, cfg in configs.items()
    )
    rec.log(E.CONFIG_DOC, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)


def _context(classes: dict[int, tuple[str, tuple[int, int, int]]]):
    rr = _rr()
    return rr.AnnotationContext(
        [rr.AnnotationInfo(id=int(i), label=name, color=colour) for i, (name, colour) in
         classes.items()]
    )  # fmt: skip


def track_labels(state: FrameState) -> dict[int, tuple[str, tuple[int, int, int]]]:
    """Per track id in the frame: "track 7 · 9.1 m/s · 12°" (its points' mean motion
    beyond the ego's, over the pair's interval, and its heading in the ego frame, 0° =
    ahead, 90° = left) and its fixed colour."""
    pred, pair = state.prediction, state.pair
    assert pred is not None and pred.track is not None
    pts = pair.frame0.points.astype(np.float64)
    residual = pts + pred.flow - transform_points(pred.ego_motion, pts)
    out = {}
    for k in ids_in(pred.track):
        d = residual[pred.track == k].mean(0)
        speed = float(np.linalg.norm(d[:2])) / pair.dt_s
        heading = float(np.degrees(np.arctan2(d[1], d[0])))
        out[k] = (f"track {k} · {speed:.1f} m/s · {heading:.0f}°", palette.instance_colour(k))
    return out


def _instance_context(ids: list[int], what: str):
    return _context({0: ("none", palette.BACKGROUND)} | {
        i: (f"{what} {i}", palette.instance_colour(i)) for i in ids})  # fmt: skip


class FrameLogger:
    """Logs frame states in order to one recording stream."""

    def __init__(self, rec, cfg: LogConfig | None = None, configs: dict[str, dict] | None = None):
        self.rec = rec
        self.cfg = cfg or LogConfig()
        self.groups = parse_layers(self.cfg.layers)
        self.configs = configs or {}  # shown in every frame's document
        self._track: list[np.ndarray] = []
        self._last: tuple[int, np.ndarray, np.ndarray] | None = None  # index, pose, motion

    def pose(self, state: FrameState) -> np.ndarray:
        """World ← ego of frame t: the scene's pose, else chained from the estimated
        ego motions of the frames logged before (identity at the first)."""
        p = state.pair.frame0.pose
        if p is not None:
            return np.asarray(p, np.float64)
        if self._last is not None and self._last[0] == state.index - 1:
            return self._last[1] @ inv_se3(self._last[2])
        return np.eye(4)

    def set_time(self, state: FrameState, k: int = 0) -> None:
        self.rec.set_time(E.FRAME, sequence=state.index)
        self.rec.set_time(E.SENSOR_TIME, timestamp=np.datetime64(state.timestamp_ns, "ns"))
        self.rec.set_time(E.GRU_ITER, sequence=E.gru_time(state.index, k))

    def log(self, state: FrameState, compare: FrameState | None = None) -> None:
        """Log frame ``state``; with ``compare`` (model B's state of the same frame, A
        being ``state``'s), B's layers under ``world/ego/compare`` and the delta too."""
        self.set_time(state)
        pose = self.pose(state)
        self.log_ego(state, pose)
        if "lidar" in self.groups:
            self.log_lidar(state)
        self.log_coarse(state)
        if state.prediction is not None:
            self.log_flow(state)
            self.log_residual(state)
            self.log_instances(state)
            if "losses" in self.groups:
                self.log_losses(state)
            self.log_gru(state)
            self.set_time(state)
        if compare is not None:
            self.log_compare(state, compare)
        if state.has_ground_truth:
            self.log_gt(state)
        self.log_metrics(state)
        self.log_doc(state)
        self._last = (state.index, pose, display_motion(state)[0])
        # Wait for the sink, so a frame's arrays are written (and freed) before the next
        # is computed: the SDK's queue cannot grow, and logging's cost is measured whole.
        self.rec.flush()

    # -- layers ----------------------------------------------------------------------------
    def _points(
        self, path: str, positions, colours=None, class_ids=None, radius=None, context=None,
        **values,
    ):  # fmt: skip
        rr = _rr()
        r = rr.Radius.ui_points(radius or self.cfg.point_radius_px)
        extra = [rr.AnyValues(**values)] if values else []
        if context is not None:  # in the same row as the points it colours
            extra.append(context)
        self.rec.log(
            path,
            rr.Points3D(np.asarray(positions, np.float32), colors=colours, class_ids=class_ids,
                        radii=r),
            *extra,
        )  # fmt: skip

    def _arrows(self, path: str, origins, vectors, colour) -> None:
        rr = _rr()
        self.rec.log(
            path,
            rr.Arrows3D(origins=origins, vectors=vectors, colors=colour,
                        radii=self.cfg.arrow_radius_m),
        )  # fmt: skip

    def log_ego(self, state: FrameState, pose: np.ndarray) -> None:
        rr = _rr()
        self.rec.log(E.EGO, rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]))
        self._track.append(pose[:3, 3].astype(np.float32))
        self.rec.log(
            E.TRAJECTORY,
            rr.LineStrips3D([np.stack(self._track)], colors=[palette.TRAJECTORY], radii=0.08),
        )

    def log_lidar(self, state: FrameState) -> None:
        """Frame t's points off the ground (pc0) and on it (ground): no point is sent
        twice, and together they are the sweep. t+1 without its ground (pc1), when its
        labels are known: t's ground already shows where the road is."""
        f0 = state.pair.frame0
        g = state.labels.ground.astype(bool)
        self._points(E.PC0, f0.points[~g], [palette.FRAME0])
        pc1 = pc1_in_t(state)
        if state.labels1 is not None and len(state.labels1.ground) == len(pc1):
            pc1 = pc1[~state.labels1.ground.astype(bool)]
        self._points(E.PC1, pc1, [palette.FRAME1])
        self._points(E.GROUND, f0.points[g], [palette.GROUND])

    def log_coarse(self, state: FrameState) -> None:
        if "coarse" in self.groups:
            pts = state.pair.frame0.points
            src = psi_sources(state)
            m = src > 0
            rec = state.trace.stage("coarse/dynamic", state.timestamp_ns)
            values = {"ratio": rec["ratio"][m]} if "ratio" in rec else {}
            self._points(E.DYNAMIC, pts[m], class_ids=src[m], **values)
            lab = state.labels
            ctx = _instance_context(ids_in(lab.cluster_raw, lab.cluster), "cluster")
            self.rec.log(E.COARSE, ctx)
            for path, ids in ((E.CLUSTERS_RAW, lab.cluster_raw), (E.CLUSTERS, lab.cluster)):
                m = ids > 0
                self._points(path, pts[m], class_ids=ids[m], radius=2.5 * self.cfg.point_radius_px)
        icp = state.trace.stage("coarse/ego", state.timestamp_ns)
        if "icp" in self.groups and "source_points" in icp and len(icp["source_points"]):
            res = icp["residual"].astype(np.float32)
            self._points(
                E.ICP_RESIDUALS,
                icp["source_points"],
                palette.heat(res, vmax=ICP_RESIDUAL_MAX_M),
                residual=res,
            )

    def log_flow(self, state: FrameState, at=_same) -> None:
        if "flow" not in self.groups:
            return
        pred = state.prediction
        assert pred is not None  # logged for frames with a prediction
        pts = state.pair.frame0.points
        v = arrow_vectors(pts, pred.flow, display_motion(state)[0], self.cfg)
        sel = arrow_selection(v, self.cfg)
        self._arrows(at(E.FLOW_PRED), pts[sel], v[sel], [palette.PRED_ARROW])
        if state.epe is not None:
            ok = np.isfinite(state.epe) & scored(state)
            self._points(
                at(E.FLOW_EPE), pts[ok], palette.epe_colours(state.epe[ok]),
                epe_m=state.epe[ok],
            )  # fmt: skip

    def log_residual(self, state: FrameState) -> None:
        """The points of t off the ground (pc0's) coloured by ``‖F − F_ego‖``, dark at 0
        and brightest from 0.3 m: where the prediction moves what the poses say is static.
        One class per centimetre (:func:`residual_classes`; hovering a point names its
        bin). Needs a prediction and the pair's ego motion."""
        if "flow" not in self.groups or state.residual is None:
            return
        pts = state.pair.frame0.points
        m = ~state.labels.ground.astype(bool) & np.isfinite(state.residual)
        self._points(E.FLOW_RESIDUAL, pts[m], class_ids=residual_classes(state.residual[m]))

    def log_gt(self, state: FrameState) -> None:
        """Ground-truth arrows, the confusion (of the model, else of ψ) and the moving
        ground-truth objects."""
        f = state.pair.frame0
        assert f.flow is not None and state.gt_objects is not None  # frames with ground truth
        if "flow" in self.groups:
            ok = f.valid_flow_mask()
            v = arrow_vectors(f.points, f.flow, display_motion(state)[0], self.cfg)
            v[~ok] = 0.0  # invalid ground truth draws no arrow
            sel = arrow_selection(v, self.cfg)
            self._arrows(E.FLOW_GT, f.points[sel], v[sel], [palette.GT_ARROW])
        if "confusion" in self.groups and state.confusion is not None:
            m = scored(state)
            self._points(E.FLOW_CONFUSION, f.points[m], class_ids=state.confusion[m])
        if "instances" in self.groups:
            ids = state.gt_objects
            on = ids > 0
            self._points(E.INSTANCES_GT, f.points[on], class_ids=ids[on],
                         radius=2.5 * self.cfg.point_radius_px,
                         context=_instance_context(ids_in(ids), "object"))  # fmt: skip

    def log_instances(self, state: FrameState, at=_same) -> None:
        """The instances bench scores, and (group ``slots``) the mask argmax."""
        pred = state.prediction
        assert pred is not None  # logged for frames with a prediction
        pts, r = state.pair.frame0.points, 2.5 * self.cfg.point_radius_px
        if "instances" in self.groups and pred.track is not None:
            # by track: an object keeps its colour across frames; each label says its
            # id, speed and heading in this frame (docs/rerun.md)
            m = pred.track > 0
            self._points(
                at(E.INSTANCES_PRED), pts[m], class_ids=pred.track[m], radius=r,
                score=pred.instance_score[m], instance=pred.instance[m],
                context=_context({0: ("none", palette.BACKGROUND)} | track_labels(state)),
            )  # fmt: skip
        elif "instances" in self.groups:
            m = pred.instance > 0
            self._points(
                at(E.INSTANCES_PRED), pts[m], class_ids=pred.instance[m], radius=r,
                score=pred.instance_score[m],
                context=_instance_context(ids_in(pred.instance), "instance"),
            )  # fmt: skip
        if "slots" in self.groups:
            m = pred.label > 0
            self._points(
                at(E.INSTANCES_SLOTS), pts[m], class_ids=pred.label[m], radius=r,
                score=pred.score[m], context=_instance_context(ids_in(pred.label), "slot"),
            )  # fmt: skip

    def log_losses(self, state: FrameState) -> None:
        pts = state.pair.frame0.points
        for term, view in state.losses.items():
            ok = np.isfinite(view.per_point)
            self._points(E.loss_points(term), pts[ok], palette.heat(view.per_point[ok]),
                         **{term: view.per_point[ok]})  # fmt: skip

    def log_gru(self, state: FrameState, at=_same) -> None:
        """Each GRU iteration's arrows (group ``gru``) and mask argmax (``gru_labels``) on
        the gru_iter timeline; nothing for a prediction read from a file."""
        pred = state.prediction
        if pred is None or pred.output is None or not {"gru", "gru_labels"} & self.groups:
            return
        output = pred.output
        pts = state.pair.frame0.points
        rec = state.trace.stage("model/gru", state.timestamp_ns)
        k_max = sum(1 for key in rec if key.startswith("flow_"))
        motion, _ = display_motion(state)
        final = arrow_vectors(pts, pred.flow, motion, self.cfg)
        sel = arrow_selection(final, self.cfg)  # the final flow's arrows, at every k
        ctx = _instance_context(list(range(1, output.logits.shape[1])), "slot")
        for k in range(1, k_max + 1):
            self.set_time(state, k)
            v = arrow_vectors(pts, rec[f"flow_{k}"], motion, self.cfg)
            if "gru" in self.groups:
                self._arrows(at(E.GRU_FLOW), pts[sel], v[sel], [palette.PRED_ARROW])
            if "gru_labels" not in self.groups:
                continue
            lab = rec[f"label_{k}"]
            m = lab > 0
            self._points(at(E.GRU_LABELS), pts[m], class_ids=lab[m],
                         radius=2.5 * self.cfg.point_radius_px, context=ctx)  # fmt: skip

    def log_compare(self, a: FrameState, b: FrameState) -> None:
        """Model B's flow, EPE, instances and GRU iterations under ``world/ego/compare``,
        the per-point delta (:func:`ab_delta`) and both models' flow and segmentation
        metrics under ``metrics/compare/{A,B}``."""
        rr = _rr()
        self.log_flow(b, at=E.compared)
        self.log_instances(b, at=E.compared)
        self.log_gru(b, at=E.compared)
        self.set_time(a)
        delta, kind = ab_delta(a, b)
        pts = a.pair.frame0.points
        if kind == EPE_DELTA:
            m = np.isfinite(delta) & scored(a)
        else:  # no ground truth: every non-ground point, by how much the flows differ
            m = ~a.labels.ground.astype(bool)
        self._points(E.EPE_DELTA, pts[m], palette.delta_colours(delta[m], kind), **{kind: delta[m]})
        for who, st in (("A", a), ("B", b)):
            for name, value in st.metrics.items():
                keep = name.startswith(("flow/", "seg/")) and not name.startswith("flow/bucket/")
                if keep and value is not None and math.isfinite(value):
                    self.rec.log(E.metric(f"compare/{who}/{name}"), rr.Scalars(float(value)))

    def log_metrics(self, state: FrameState) -> None:
        rr = _rr()
        for name, value in state.metrics.items():
            if value is not None and math.isfinite(value):
                self.rec.log(E.metric(name), rr.Scalars(float(value)))

    def log_doc(self, state: FrameState) -> None:
        rr = _rr()
        self.rec.log(
            E.DOC,
            rr.TextDocument(frame_markdown(state, self.configs), media_type=rr.MediaType.MARKDOWN),
        )


def frame_markdown(state: FrameState, configs: dict[str, dict] | None = None) -> str:
    """The frame's text document: what it is, its ego motion, its metrics, timings and
    the configs that made it (one JSON line each; ``docs/config`` has them laid out)."""
    f0, lab = state.pair.frame0, state.labels
    lines = [
        f"## Frame {state.index} · {state.timestamp_ns} ns",
        f"{f0.num_points} points at t, {state.pair.frame1.num_points} at t+1; "
        f"{int(lab.ground.sum())} ground, {int(lab.dufo.sum())} in ψ, "
        f"{len(ids_in(lab.cluster))} clusters after consensus "
        f"({len(ids_in(lab.cluster_raw))} before).",
        f"Ego motion from **{lab.ego_source or 'n/a'}** (ICP fitness {lab.icp_fitness:.3f}, "
        f"RMSE {lab.icp_rmse:.4f} m).",
    ]
    if state.prediction is not None:
        poses = state.pair.ego_motion is not None
        lines.append(
            "The model's ego motion: "
            + ("the scene's poses." if poses else "the coarse stage's (no poses).")
        )
    lines += [f"**Label warning:** {w}" for w in state.warnings]
    if not state.has_ground_truth:
        lines.append("_No ground truth: EPE, confusion and metrics are not shown._")
    if state.harm is not None:
        h = state.harm
        lines.append(
            f"Harm, from the poses' ego flow: ‖F − F_ego‖ over the {h.points} non-ground "
            "points in the box (median and p90 in m, `share/above_<t>` the share above t m), "
            "the share of the points ψ calls static moved above the threshold (overall and "
            "`band/` by range and height above the ground), and the predicted instances "
            "lying on ψ-static points (semanticflow_core/eval/harm.py)."
        )
    if state.motion is not None:
        m = state.motion
        lines.append(
            f"Motion, without flow labels: {len(m.objects)} objects the coarse stage or the "
            f"model calls dynamic, each registered rigidly onto t+1; {m.short} of their "
            f"{m.points} points are left more than {m.threshold_m:g} m short of the fit "
            f"({m.unverified} points of objects without a fit; "
            "semanticflow_core/eval/motion.py)."
        )
        lines += [f"- worst: {o.describe()}" for o in m.worst(3)]
    if state.prediction is None:
        lines.append("_No checkpoint: the model, its losses and its flow are not shown._")
    groups: dict[str, list[tuple[str, float]]] = {}
    for k, v in state.metrics.items():
        head, _, rest = k.partition("/")
        groups.setdefault(head, []).append((rest, v))
    for head, items in groups.items():
        lines += ["", f"### {head}", "| metric | value |", "|---|---:|"]
        lines += [f"| {k} | {_fmt(v)} |" for k, v in items]
    seconds = {**lab.seconds, **state.seconds}
    if seconds:
        lines += ["", "### time (ms)", "| stage | ms |", "|---|---:|"]
        lines += [f"| {k} | {1000 * v:.1f} |" for k, v in seconds.items()]
    if configs:
        lines += ["", "### config"]
        lines += [f"- **{k}**: `{json.dumps(v, sort_keys=True)}`" for k, v in configs.items()]
    return "\n".join(lines)


def _fmt(v: float | None) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.4g}"
