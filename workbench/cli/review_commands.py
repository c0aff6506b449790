"""The commands ``review`` prints for each entry (Rerun and Viser, one model or A/B), and
the checks and table cells both the scene and the dataset review share: a module of its
own, so ``review`` and ``review_dataset`` import it and not each other."""

from __future__ import annotations

import shlex
from pathlib import Path

from semanticflow_core.errors import InputError


def pred_checkpoint(pred: Path | str | None) -> str | None:
    """The checkpoint a predictions file was made with (``infer`` records it), or None."""
    if pred is None:
        return None
    import h5py

    try:
        with h5py.File(pred, "r") as f:
            ck = f.attrs.get("checkpoint")
    except OSError:
        return None
    return None if ck is None else str(ck.decode() if isinstance(ck, bytes) else ck)


def predictions_scene(pred: Path | str) -> str | None:
    """The scene file name a predictions file was made of (``infer`` records it as the
    ``scene`` attribute), or None when it records none or is no predictions file."""
    import h5py

    try:
        with h5py.File(pred, "r") as f:
            kind, scene = f.attrs.get("kind"), f.attrs.get("scene")
    except OSError:
        return None
    kind = kind.decode() if isinstance(kind, bytes) else kind
    scene = scene.decode() if isinstance(scene, bytes) else scene
    if kind != "semanticflow-predictions" or not isinstance(scene, str) or not scene:
        return None
    return scene


def check_predictions_scene(pred: Path | str | None, scene, wanted) -> None:
    """Refuse the predictions of another scene, naming both: the file records the scene
    it was made of and its frames do not fit ``scene``'s ``wanted`` frames (a renamed
    scene whose frames still fit passes). A missing or unreadable file is left to the
    reader to report."""
    if pred is None or not Path(pred).is_file():
        return
    made_of = predictions_scene(pred)
    if made_of is None or made_of == scene.path.name:
        return
    import h5py

    with h5py.File(pred, "r") as f:
        for i in wanted:
            if i + 1 >= len(scene):
                continue  # the last frame has no pair, so no prediction
            g = f.get(str(scene.timestamps[i]))
            fits = isinstance(g, h5py.Group) and "label" in g
            if not fits or g["label"].shape != (scene.file_points(i),):
                raise InputError(
                    None, f"{pred} is the prediction of {made_of}, not of {scene.path.name}"
                )


def _inputs(
    labels: Path | str | None, checkpoint: str | None, flags: tuple[str, ...] = ()
) -> list[str]:
    """The flags both viewers take for the labels file and the model, and ``flags`` (the
    review's own reading flags, ``--drop-invalid``)."""
    lab = ["--labels", str(labels)] if labels is not None else []
    return lab + (["--checkpoint", checkpoint] if checkpoint else []) + list(flags)


def log_args(
    scene: Path | str,
    frame: int,
    labels: Path | str | None,
    checkpoint: str | None = None,
    flags: tuple[str, ...] = (),
) -> list[str]:
    """``semanticflow log``'s arguments for one frame (after the program name): every
    layer, the loss heatmaps and ICP residuals included (one frame is small)."""
    return ["log", str(scene), "--frames", f"{frame}:{frame + 1}", "--layers", "all",
            *_inputs(labels, checkpoint, flags)]  # fmt: skip


def open_commands(
    scene: Path | str,
    frame: int,
    labels: Path | str | None,
    checkpoint: str | None = None,
    tag: str = "",
    port: int | None = None,
    flags: tuple[str, ...] = (),
) -> dict[str, str]:
    """The commands that open ``frame``: its Rerun recording (``review_frame_<frame><tag>``)
    and the Viser viewer (on ``port``); with ``checkpoint`` (an entry about predictions)
    both run that model, so they show it."""
    log = ["semanticflow", *log_args(scene, frame, labels, checkpoint, flags)]
    view = ["semanticflow", "view", str(scene), "--frame", str(frame)]
    view += _inputs(labels, checkpoint, flags) + ([] if port is None else ["--port", str(port)])
    return {
        "rerun": shlex.join([*log, "--save", f"review_frame_{frame}{tag}.rrd"]),
        "viser": shlex.join(view),
    }


def ab_commands(
    scene: Path | str,
    frame: int,
    labels: Path | str | None,
    pred_a: Path | str,
    pred_b: Path | str,
    ck_a: str | None = None,
    ck_b: str | None = None,
    flags: tuple[str, ...] = (),
) -> dict[str, str]:
    """The commands that open ``frame`` with both models: one A/B recording of the two
    predictions files reviewed (``log --pred A --compare-pred B``: B beside A and the
    delta), and the Viser viewer with both checkpoints when the files record them."""
    log = ["semanticflow", *log_args(scene, frame, labels, None, flags), "--pred", str(pred_a),
           "--compare-pred", str(pred_b)]  # fmt: skip
    rrd = f"review_frame_{frame}_AB.rrd"
    out = {"rerun": f"{shlex.join([*log, '--save', rrd])} && {shlex.join(['rerun', rrd])}"}
    if ck_a and ck_b:
        view = ["semanticflow", "view", str(scene), "--frame", str(frame),
                *_inputs(labels, ck_a, flags), "--compare", ck_b]  # fmt: skip
        out["viser"] = shlex.join(view)
    return out


def cell(text: str) -> str:
    """``text`` safe in a Markdown table cell (pipes escaped, one line)."""
    return str(text).replace("|", "\\|").replace("\n", " ")
