"""Predictions in the Argoverse 2 scene-flow submission layout.

As ``av2.evaluation.scene_flow`` specifies (SUBMISSION_FORMAT.md, ``write_output_file``):
a zip archive of ``<log_id>/<timestamp_ns>.feather``, one per first sweep of a pair, with
the columns ``flow_tx_m``, ``flow_ty_m``, ``flow_tz_m`` (float16, in the first sweep's
ego frame) and ``is_dynamic`` (bool), for the points of the evaluation mask only.

The mask comes from AV2's official mask archive when given (``<log>/<ts>.feather`` with
one boolean column); otherwise it is AV2's ``compute_eval_point_mask`` approximation,
|x| and |y| ≤ 50 m and not ground, which AV2 warns must not be used for real submissions.
A point is dynamic when its predicted flow minus the ego flow is at least 0.05 m (AV2's
fixed threshold).
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.feather as feather

from ..atomic import atomic_path
from ..data.scene import Scene
from ..errors import InputError
from .evaluate import read_prediction

AV2_DYNAMIC_M = 0.05
AV2_EVAL_HALF_EXTENT_M = 50.0


def _official_mask(masks: zipfile.ZipFile, log_id: str, ts: int, n: int, src: Path) -> np.ndarray:
    name = f"{log_id}/{ts}.feather"
    try:
        table = feather.read_table(io.BytesIO(masks.read(name)))
    except KeyError:
        raise InputError(src, f"no mask {name} in the archive") from None
    mask = np.asarray(table.column(0).to_numpy(), dtype=bool).ravel()
    if len(mask) != n:
        raise InputError(src, f"mask {name} has {len(mask)} points, the sweep has {n}")
    return mask


def export_av2(
    pred_path: Path,
    scene: Scene,
    out_zip: Path,
    log_id: str | None = None,
    masks_zip: Path | None = None,
) -> int:
    """Write the submission archive; returns the number of sweeps written."""
    log_id = log_id or str(scene.attrs.get("log_id", "")) or scene.path.stem
    masks = zipfile.ZipFile(masks_zip) if masks_zip is not None else None
    if not Path(pred_path).is_file():
        raise InputError(pred_path, "no such file")
    count = 0
    try:
        with (
            h5py.File(pred_path, "r") as f,
            atomic_path(out_zip) as tmp,
            zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z,
        ):
            for i, pair in enumerate(scene.pairs()):
                f0 = pair.frame0
                if str(f0.timestamp_ns) not in f:
                    continue
                flow, _, _ = read_prediction(f, f0.timestamp_ns, f0.num_points, Path(pred_path), i)
                if masks is not None and masks_zip is not None:
                    mask = _official_mask(
                        masks, log_id, f0.timestamp_ns, f0.num_points, Path(masks_zip)
                    )
                else:
                    mask = (np.abs(f0.points[:, :2]) <= AV2_EVAL_HALF_EXTENT_M).all(axis=1)
                    if f0.ground_mask is not None:
                        mask &= ~f0.ground_mask
                group = f[str(f0.timestamp_ns)]  # the ego motion inference used, if stored
                ego = group["ego_motion"][()] if "ego_motion" in group else pair.ego_motion
                if ego is None:
                    raise InputError(pred_path, "no ego motion to tell dynamic points apart")
                moved = f0.points.astype(np.float64) @ ego[:3, :3].T + ego[:3, 3]
                dynamic = np.linalg.norm(flow - (moved - f0.points), axis=1) >= AV2_DYNAMIC_M
                sel = flow[mask].astype(np.float16)
                table = pa.table(
                    {
                        "flow_tx_m": sel[:, 0],
                        "flow_ty_m": sel[:, 1],
                        "flow_tz_m": sel[:, 2],
                        "is_dynamic": dynamic[mask],
                    }
                )
                buf = io.BytesIO()
                feather.write_feather(table, buf)
                z.writestr(f"{log_id}/{f0.timestamp_ns}.feather", buf.getvalue())
                count += 1
            if count == 0:  # inside: the empty archive is not kept
                raise InputError(pred_path, "no prediction matches a frame of the scene")
    finally:
        if masks is not None:
            masks.close()
    return count
