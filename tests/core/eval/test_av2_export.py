"""The AV2 submission archive, on a simulated scene: which sweeps, which points, which
ego motion, which mask."""

import io
import zipfile

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pytest

from semanticflow_core.data import open_scene
from semanticflow_core.errors import InputError
from semanticflow_core.eval.av2_export import export_av2


def _pred(path, scene, frames, ego_motion=None):
    with h5py.File(path, "w") as f:
        for i in frames:
            pair = scene.pair(i)
            g = f.create_group(str(pair.frame0.timestamp_ns))
            g.create_dataset("flow", data=pair.frame0.flow)
            g.create_dataset("label", data=np.zeros(pair.frame0.num_points, np.int32))
            if ego_motion is not None:
                g.create_dataset("ego_motion", data=ego_motion)
    return path


def _read(zip_path):
    with zipfile.ZipFile(zip_path) as z:
        return {n: feather.read_table(io.BytesIO(z.read(n))) for n in z.namelist()}


def test_each_predicted_sweep_is_one_feather_of_the_masked_points(sim_scene, tmp_path):
    scene = open_scene(sim_scene)
    pred = _pred(tmp_path / "p.h5", scene, [0, 2])  # frame 1 not predicted: skipped
    assert export_av2(pred, scene, tmp_path / "a.zip") == 2
    got = _read(tmp_path / "a.zip")
    ts = scene.timestamps
    assert sorted(got) == [f"{sim_scene.stem}/{ts[0]}.feather", f"{sim_scene.stem}/{ts[2]}.feather"]
    pair = scene.pair(2)
    f0 = pair.frame0
    mask = (np.abs(f0.points[:, :2]) <= 50).all(axis=1) & ~f0.ground_mask
    t = got[f"{sim_scene.stem}/{ts[2]}.feather"]
    assert t.num_rows == mask.sum() < f0.num_points
    flow = np.c_[[t.column(c).to_numpy() for c in ("flow_tx_m", "flow_ty_m", "flow_tz_m")]].T
    np.testing.assert_allclose(flow, f0.flow[mask], atol=2e-3)  # float16
    dyn = pair.dynamic_mask(threshold_m=0.05)[mask]
    assert dyn.any() and np.array_equal(t.column("is_dynamic").to_numpy(), dyn)


def test_the_stored_ego_motion_and_the_official_masks_are_used(sim_scene, tmp_path):
    scene = open_scene(sim_scene)
    f0 = scene.frame(0)
    # inference's stored ego motion (here: none at all) decides what is dynamic
    pred = _pred(tmp_path / "p.h5", scene, [0], ego_motion=np.eye(4))
    masks = tmp_path / "masks.zip"
    keep = np.zeros(f0.num_points, bool)
    keep[::7] = True
    buf = io.BytesIO()
    feather.write_feather(pa.table({"mask": keep}), buf)
    with zipfile.ZipFile(masks, "w") as z:
        z.writestr(f"mylog/{f0.timestamp_ns}.feather", buf.getvalue())
    assert export_av2(pred, scene, tmp_path / "b.zip", log_id="mylog", masks_zip=masks) == 1
    t = _read(tmp_path / "b.zip")[f"mylog/{f0.timestamp_ns}.feather"]
    assert t.num_rows == keep.sum()
    moved = np.linalg.norm(f0.flow, axis=1)[keep] >= 0.05  # flow against a standing ego
    assert np.array_equal(t.column("is_dynamic").to_numpy(), moved) and moved.mean() > 0.5
    with pytest.raises(InputError, match=r"no mask other/\d+.feather in the archive"):
        export_av2(pred, scene, tmp_path / "c.zip", log_id="other", masks_zip=masks)
    assert not (tmp_path / "c.zip").exists()


def test_a_prediction_of_no_frame_of_the_scene_is_refused(sim_scene, tmp_path):
    scene = open_scene(sim_scene)
    with h5py.File(tmp_path / "none.h5", "w") as f:
        f.create_group("12345")
    with pytest.raises(InputError, match="no prediction matches a frame of the scene"):
        export_av2(tmp_path / "none.h5", scene, tmp_path / "d.zip")
    with pytest.raises(InputError, match="no such file"):
        export_av2(tmp_path / "missing.h5", scene, tmp_path / "d.zip")
    assert not (tmp_path / "d.zip").exists()
