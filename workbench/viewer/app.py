"""The viser viewer: one scene, a frame at a time, with the coarse thresholds live.

:class:`ViewerApp` owns the server, the GUI and the scene nodes, and can be driven from
Python (the tests do): set a GUI handle's ``value`` and its callback runs at once.
Per frame it builds a :class:`FrameState` (coarse labels from the sidecar or computed on
the fly with ``context`` frames each side, plus the model, losses and metrics), caches
it per frame and config, and draws it through :func:`layers.build_layers`.
"""

from __future__ import annotations

import json
import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.coarse.labels_file import LabelsFile
from semanticflow_core.coarse.window import label_frames
from semanticflow_core.data.scene import Scene, open_scene
from semanticflow_core.errors import InputError
from semanticflow_core.eval.evaluate import open_predictions
from semanticflow_core.inspect import FrameState, ModelSetup, frame_state
from semanticflow_core.inspect.compare import ab_delta, compare_state
from semanticflow_core.inspect.predictions import file_prediction

from .. import palette
from . import layers as L
from .controls import ConfigControls, add_config_controls
from .pick import nearest_to_ray, point_values, values_markdown
from .server import start_server

#: The thresholds the viewer shows first (issue 7); the rest sit in folders below.
MAIN_THRESHOLDS = (
    ("dynamic", "resolution_m"),
    ("dynamic", "d_s"),
    ("dynamic", "ratio_tau"),
    ("cluster", "eps_m"),
    ("cluster", "min_samples"),
)
SELECTED = (255, 255, 0)  # the clicked point: yellow, unlike any palette colour
CACHE_FRAMES = 24  # FrameStates kept (each a pair of frames and its per-point values)
AB_MODES = ("A", "B", "B − A")  # what the layers show with a model to compare


class ViewerApp:
    """The viewer of one scene (see the module docstring).

    Args:
        scene: a scene file or an open :class:`Scene`.
        model: a loaded checkpoint (:func:`semanticflow_core.inspect.load_setup`) or None.
        labels: a label sidecar; used while the thresholds are the sidecar's config.
        frame: the first frame shown (it needs a successor).
        context: frames each side the coarse stage sees when it labels on the fly.
        host, port: where the server listens (port 0: any free port).
        compare: model B (:func:`load_setup` too): the "show" buttons then flip between
            A, B and the delta colouring (B's EPE minus A's, or ‖F_B − F_A‖).
    """

    def __init__(
        self,
        scene: Scene | str | Path,
        model: ModelSetup | None = None,
        labels: LabelsFile | None = None,
        frame: int = 0,
        context: int = 2,
        host: str = "127.0.0.1",
        port: int = 8080,
        verbose: bool = False,
        compare: ModelSetup | None = None,
        predictions: str | Path | None = None,
    ):
        self.scene = scene if isinstance(scene, Scene) else open_scene(scene)
        self.num_frames = len(self.scene) - 1  # frames t with a t+1
        if self.num_frames < 1:
            raise InputError(self.scene.path, "the viewer needs at least two frames")
        if not 0 <= frame < self.num_frames:
            raise InputError("--frame", f"must be in 0..{self.num_frames - 1}, got {frame}")
        self.model, self.labels, self.context = model, labels, context
        if compare is not None and model is None:
            raise InputError("--compare", "needs model A: --checkpoint A.pt")
        self.compare = compare
        if predictions is not None and model is not None:
            raise InputError("--pred", "the model is --checkpoint or --pred, not both")
        # a prediction file (infer's): its flow, instances and tracks, and the tracks'
        # summaries for the clicked point
        self.pred_path = None if predictions is None else Path(predictions)
        self._pred = None
        self.tracks: dict[int, dict] = {}
        if self.pred_path is not None:
            self._pred = open_predictions(self.pred_path, self.scene, list(range(self.num_frames)))
            self.tracks = {
                int(t["id"]): t for t in json.loads(self._pred.attrs.get("tracks", "[]"))
            }
        self.showing = "A"  # which model the layers show: A, B or B − A (AB_MODES)
        self.base_cfg = _sidecar_config(labels) if labels is not None else CoarseConfig()
        self.cfg = self._cfg_wanted = self.base_cfg
        self.error: str | None = None
        self.state: FrameState | None = None
        self.selected: int | None = None
        self.handles: dict[str, Any] = {}  # viser's scene handles, by layer name
        # (frame, coarse config digest) for A's states, (frame, digest, "B") for B's
        self._cache: OrderedDict[tuple, FrameState] = OrderedDict()
        self._lock = threading.RLock()
        self._wanted: tuple[int, str] | None = None
        self._stop = threading.Event()
        self._playing = threading.Event()
        self.frame_error: str | None = None
        self.server = start_server(host, port, verbose)
        try:
            self.server.scene.set_up_direction("+z")
            # Dark, as in Rerun: the palette's white predicted arrows need a dark ground.
            self.server.gui.configure_theme(dark_mode=True, show_share_button=False)
            cam = self.server.initial_camera  # behind and above the ego vehicle, looking ahead
            cam.position, cam.look_at, cam.up = (-18.0, -12.0, 16.0), (6.0, 0.0, 0.0), (0, 0, 1)
            self._build_gui(frame)
            self.server.scene.on_click()(self._on_click)
            self.show_frame(frame)
            if self.state is None:  # the first frame cannot be shown: a bad input
                raise InputError(None, self.frame_error or "the first frame cannot be shown")
        except BaseException:
            self.server.stop()
            if self._pred is not None:
                self._pred.close()
            raise
        self._player: threading.Thread = threading.Thread(
            target=self._play_loop, name="viewer-play", daemon=True
        )
        self._player.start()

    # ------------------------------------------------------------------ GUI
    def _build_gui(self, frame: int) -> None:
        gui = self.server.gui
        with gui.add_folder("Frame"):
            self.frame_slider = gui.add_slider("frame", 0, self.num_frames - 1, 1, frame)
            self.play_button = gui.add_button("Play", hint="play / pause the frames")
            self.fps = gui.add_number("FPS", 2.0, min=0.2, max=30.0, step=0.2)
            self.status = gui.add_markdown("")
        if self.compare is not None:
            with gui.add_folder("A/B"):
                self.ab_buttons = gui.add_button_group("show", AB_MODES, hint="A, B or B − A")
                self.ab_status = gui.add_markdown("")
            self.ab_buttons.on_click(lambda e: self.show_model(e.target.value))
        with gui.add_folder("Layers"):
            self.toggles = {}
            for name in (*L.CLOUD_LAYERS, *L.ARROW_LAYERS):
                on = name in ("pc0", "flow_pred", "flow_gt") or (
                    name == "pc1" and self.model is None
                )
                self.toggles[name] = gui.add_checkbox(L.LAYER_TITLES[name], on)
            self.colour_by = gui.add_dropdown("colour by", ["instance"], initial_value="instance")
            self.point_size = gui.add_slider("point size", 0.01, 0.5, 0.01, 0.06)
        with gui.add_folder("Coarse thresholds"):
            self.threshold_error = gui.add_markdown("")
            self.reset_button = gui.add_button("Reset thresholds")
            self.controls: ConfigControls = add_config_controls(
                gui, self.cfg, lambda _spec: self.apply_thresholds(), first=MAIN_THRESHOLDS
            )
        with gui.add_folder("Clicked point"):
            self.point_panel = gui.add_markdown("Click a point of t to see its values.")
        with gui.add_folder("Frame metrics", expand_by_default=False):
            self.metrics_panel = gui.add_markdown("")

        self.frame_slider.on_update(lambda e: self.show_frame(int(e.target.value)))
        self.play_button.on_click(lambda _e: self.toggle_play())
        for name, box in self.toggles.items():
            box.on_update(lambda e, n=name: self._set_visible(n, e.target.value))
        self.colour_by.on_update(lambda _e: self._recolour())
        self.point_size.on_update(lambda _e: self._resize())
        self.reset_button.on_click(lambda _e: self.reset_thresholds())

    # ---------------------------------------------------------------- state
    def state_for(self, i: int, cfg: CoarseConfig) -> FrameState:
        """Frame ``i``'s state under ``cfg`` (cached per frame and config)."""
        key = (i, cfg.digest())
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key]
        if self.labels is not None and cfg.digest() == self.base_cfg.digest():
            lab0 = self.labels.frame(i, self.scene.num_points(i))
            lab1 = self.labels.frame(i + 1, self.scene.num_points(i + 1))
        else:
            got = dict(label_frames(self.scene, i, i + 2, cfg, self.context))
            lab0, lab1 = got[i], got[i + 1]
        pair = self.scene.pair(i)
        prediction = None
        if self._pred is not None and self.pred_path is not None:
            with self._lock:  # one HDF5 handle, read from the GUI's threads
                prediction = file_prediction(self._pred, pair, self.pred_path, i)
        state = frame_state(i, pair, lab0, lab1, self.model, prediction=prediction)
        with self._lock:
            self._cache[key] = state
            while len(self._cache) > CACHE_FRAMES:
                self._cache.popitem(last=False)
        return state

    def compare_for(self, i: int, cfg: CoarseConfig) -> FrameState:
        """Model B's state of frame ``i`` on A's pseudo-labels (cached as A's is)."""
        key = (i, cfg.digest(), "B")
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key]
        state = compare_state(self.state_for(i, cfg), self.compare)
        with self._lock:
            self._cache[key] = state
            while len(self._cache) > CACHE_FRAMES:
                self._cache.popitem(last=False)
        return state

    def show_model(self, which: str) -> None:
        """Show model A, model B, or B − A (the delta colouring) on the current frame."""
        if which not in AB_MODES or self.compare is None:
            raise ValueError(f"show: one of {AB_MODES} with a model to compare, got {which!r}")
        with self._lock:
            self.showing = which
            if self.state is not None:
                self._redraw()

    def shown(self) -> FrameState:
        """The state the layers draw: A's, or B's when showing B."""
        st = self.state
        assert st is not None  # a frame is shown from the start (or the viewer fails)
        if self.showing == "B":
            return self.compare_for(st.index, self.cfg)
        return st

    def labels_source(self) -> str:
        if self.labels is not None and self.cfg.digest() == self.base_cfg.digest():
            return f"sidecar {self.labels.path.name}"
        return f"computed on the fly ({self.context} context frames each side)"

    def show_frame(self, i: int) -> None:
        """Compute (or fetch) frame ``i`` under the current thresholds and draw it."""
        self._update(i, self._cfg_wanted)

    def _update(self, i: int, cfg: CoarseConfig) -> bool:
        # Latest wins: a slider dragged in the browser fires many updates; each waits for
        # the lock and only the newest request still wanted is computed.
        want = (i, cfg.digest())
        self._wanted = want
        with self._lock:
            if self._wanted != want:
                return False
            self.status.content = f"computing frame {i} ..."
            try:
                state = self.state_for(i, cfg)
            except InputError as e:
                self.frame_error = str(e)
                self.status.content = f"**error:** {e}"
                return False
            self.frame_error = None
            self.state, self.cfg, self.selected = state, cfg, None
            self._redraw()
            return True

    def apply_thresholds(self) -> None:
        """Re-run the coarse stage on the current frame with the controls' thresholds; an
        invalid combination is shown and changes nothing."""
        try:
            cfg = self.controls.config()
            assert isinstance(cfg, CoarseConfig)  # the controls edit the coarse config
        except InputError as e:
            self.error = str(e)
            self.threshold_error.content = f"**invalid thresholds, not applied:** {e}"
            return
        self.error = None
        self.threshold_error.content = ""
        self._cfg_wanted = cfg  # a frame change while this computes uses it too
        self._update(int(self.frame_slider.value), cfg)

    def reset_thresholds(self) -> None:
        self.controls.show(self.base_cfg)
        self.apply_thresholds()

    # ------------------------------------------------------------- drawing
    def _redraw(self) -> None:
        st = self.shown()
        for name in list(self.handles):  # first, so a colour-by reset finds no stale pc0
            self._drop(name)
        options = L.colour_options(st)
        if list(self.colour_by.options) != options:
            self.colour_by.options = options
        if self.colour_by.value not in options:
            self.colour_by.value = "instance"
        layers = L.build_layers(st, self.colour_by.value)
        if self.compare is not None:
            layers = self._ab_layers(layers)
        size = float(self.point_size.value)
        scene = self.server.scene
        for name in L.CLOUD_LAYERS:
            if name in layers.clouds:
                c = layers.clouds[name]
                bigger = 1.0 if name in ("pc0", "pc1") else 1.4  # overlays cover pc0
                self.handles[name] = scene.add_point_cloud(
                    f"/layers/{name}", c.points, c.colours, point_size=size * bigger,
                    point_shape="circle", precision="float32",
                    visible=bool(self.toggles[name].value),
                )  # fmt: skip
        for name in L.ARROW_LAYERS:
            if name in layers.arrows and len(layers.arrows[name].segments):
                a = layers.arrows[name]
                self.handles[name] = scene.add_arrows(
                    f"/layers/{name}", a.segments, a.colours, shaft_radius=0.02,
                    head_radius=0.06, head_length=0.15,
                    visible=bool(self.toggles[name].value),
                )  # fmt: skip
        for name in L.NEEDS_GT | L.NEEDS_MODEL:
            have = (name not in L.NEEDS_GT or st.has_ground_truth) and (
                name not in L.NEEDS_MODEL or st.prediction is not None
            )
            self.toggles[name].visible = have
        self.point_panel.content = "Click a point of t to see its values."
        self.status.content = self._status_text(layers)
        self.metrics_panel.content = _metrics_markdown(st)

    def _ab_layers(self, layers: L.Layers) -> L.Layers:
        """In B − A mode the points of t carry the delta's colours; the panel says which
        model is shown and the frame's flow metrics of both."""
        a = self.state
        assert a is not None
        b = self.compare_for(a.index, self.cfg)
        delta, kind = ab_delta(a, b)
        self._delta = delta
        if self.showing == "B − A":
            pc0 = layers.clouds["pc0"]
            layers.clouds["pc0"] = L.Cloud(pc0.points, palette.delta_colours(delta, kind))
            layers.notes.append(L.DELTA_NOTES[kind])
        rows = ["| | A | B |", "|---|---:|---:|"]
        for k in ("flow/three_way", "flow/fd", "seg/pq"):
            if k in a.metrics:
                rows.append(f"| {k} | {a.metrics[k]:.4f} | {b.metrics[k]:.4f} |")
        self.ab_status.content = f"showing **{self.showing}**\n\n" + "\n".join(rows)
        return layers

    def _drop(self, name: str) -> None:
        h = self.handles.pop(name, None)
        if h is not None:
            h.remove()

    def _status_text(self, layers: L.Layers) -> str:
        st = self.state
        assert st is not None
        f0 = st.pair.frame0
        lines = [
            f"**frame {st.index}** (0–{self.num_frames - 1}; {f0.timestamp_ns} ns), "
            f"{f0.num_points} points; labels {self.labels_source()}",
            *[f"- {n}" for n in layers.notes],
        ]
        if f0.pose is None:
            lines.append("- no poses in this scene: ego motion is estimated")
        lines += L.harm_lines(self.shown())
        lines += L.motion_lines(self.shown())
        return "\n".join(lines)

    def _set_visible(self, name: str, on: bool) -> None:
        h = self.handles.get(name)
        if h is not None:
            h.visible = bool(on)

    def _recolour(self) -> None:
        with self._lock:
            if self.state is not None and "pc0" in self.handles:
                if self.compare is not None and self.showing == "B − A":
                    return  # the delta colouring stays until A or B is shown
                self.handles["pc0"].colors = L.colours(self.shown(), self.colour_by.value)

    def _resize(self) -> None:
        with self._lock:
            size = float(self.point_size.value)
            for name in L.CLOUD_LAYERS:
                if name in self.handles:
                    bigger = 1.0 if name in ("pc0", "pc1") else 1.4
                    self.handles[name].point_size = size * bigger

    # -------------------------------------------------------------- picking
    def pick(self, origin, direction) -> dict[str, object] | None:
        """Select the point of t nearest the ray; show and return its values."""
        with self._lock:
            st = self.state
            if st is None:
                return None
            radius = float(self.point_size.value)
            i = nearest_to_ray(st.pair.frame0.points, np.asarray(origin), np.asarray(direction),
                               radius_m=radius)  # fmt: skip
            if i is None:
                self.point_panel.content = "No point near the click."
                return None
            self.selected = i
            values = point_values(self.shown(), i, self.tracks)
            if self.compare is not None:
                values = {"shown": self.showing, **values, "B − A": float(self._delta[i])}
            self.point_panel.content = values_markdown(values)
            self._drop("selected")
            self.handles["selected"] = self.server.scene.add_point_cloud(
                "/layers/selected", st.pair.frame0.points[i : i + 1].astype(np.float32),
                np.array(SELECTED, np.uint8), point_size=radius * 4,
                point_shape="circle", precision="float32",
            )  # fmt: skip
            return values

    def _on_click(self, event) -> None:
        self.pick(event.ray_origin, event.ray_direction)

    # ------------------------------------------------------------- playback
    def toggle_play(self) -> None:
        if self._playing.is_set():
            self._playing.clear()
            self.play_button.label = "Play"
        else:
            self._playing.set()
            self.play_button.label = "Pause"

    @property
    def playing(self) -> bool:
        return self._playing.is_set()

    def _play_loop(self) -> None:
        while not self._stop.is_set():
            if not self._playing.wait(timeout=0.2):
                continue
            t0 = time.perf_counter()
            nxt = (int(self.frame_slider.value) + 1) % self.num_frames
            self.frame_slider.value = nxt  # its callback draws the frame, here
            period = 1.0 / max(float(self.fps.value), 1e-3)
            self._stop.wait(max(0.0, period - (time.perf_counter() - t0)))

    def close(self) -> None:
        """Stop playback and the server (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._playing.clear()
        self._player.join(timeout=10)
        if self._pred is not None:
            self._pred.close()
        self.server.stop()

    def __enter__(self) -> ViewerApp:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _sidecar_config(labels: LabelsFile) -> CoarseConfig:
    """The config a sidecar was made with (the default when it records none)."""
    import json

    raw = labels.attrs.get("config")
    if raw is None:
        return CoarseConfig()
    data = json.loads(raw) if isinstance(raw, str) else raw
    return CoarseConfig.from_dict(data, source=str(labels.path))


def _metrics_markdown(st: FrameState) -> str:
    warned = "".join(f"**Label warning:** {w}\n\n" for w in st.warnings)
    if not st.metrics:
        return warned + "No metrics (no ground truth and no model)."
    rows = [warned + "| metric | value |", "|---|---|"]
    for k in sorted(st.metrics):
        v = st.metrics[k]
        rows.append(f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |")
    lab = st.labels
    rows.append(f"| coarse/ego_source | {lab.ego_source or 'n/a'} |")
    return "\n".join(rows)
