import h5py
import numpy as np
import pytest
import torch

from semanticflow_core.data.dataset import PairDataset, PairDatasetConfig, collate_pairs
from semanticflow_core.errors import InputError
from tests.conftest import write_toy_scene


def test_pairs_over_a_folder_with_crop_and_ground_removal(tmp_path):
    write_toy_scene(tmp_path / "a.h5", frames=3)
    write_toy_scene(tmp_path / "b.h5", frames=2)
    full = PairDataset(tmp_path)
    assert len(full) == 3  # 2 + 1 pairs
    crop = PairDataset(tmp_path, PairDatasetConfig(range_m=10.0, remove_ground=True))
    raw, cut = full[0].frame0, crop[0].frame0
    keep = (np.abs(raw.points[:, :2]) < 10).all(axis=1) & ~raw.ground_mask
    np.testing.assert_array_equal(cut.points, raw.points[keep])
    assert len(cut.flow) == keep.sum()


def test_dataloader_workers_and_ragged_batches(tmp_path):
    write_toy_scene(tmp_path / "a.h5", frames=5)
    loader = torch.utils.data.DataLoader(
        PairDataset(tmp_path), batch_size=3, num_workers=2, collate_fn=collate_pairs
    )
    sizes = [len(b) for b in loader]
    assert sizes == [3, 1]


def test_empty_folder_and_one_frame_scene(tmp_path):
    with pytest.raises(InputError, match="no scene files"):
        PairDataset(tmp_path)
    write_toy_scene(tmp_path / "one.h5", frames=1)
    with pytest.raises(InputError, match="no frame pairs"):
        PairDataset(tmp_path)


def test_a_folder_of_scenes_skips_their_label_sidecars(tmp_path):
    from semanticflow_core.data import open_scene, scene_files

    write_toy_scene(tmp_path / "a.h5", frames=3)
    with h5py.File(tmp_path / "a.labels.h5", "w") as f:  # what `label` leaves beside it
        f.attrs["kind"] = "semanticflow-coarse-labels"
        f.create_group("1700000000000000000")
    assert scene_files(tmp_path) == [tmp_path / "a.h5"]
    assert len(PairDataset(tmp_path)) == 2
    with pytest.raises(InputError, match="'semanticflow-coarse-labels' file, not a scene"):
        open_scene(tmp_path / "a.labels.h5")
    with pytest.raises(InputError, match="no such file or folder"):
        scene_files(tmp_path / "missing")
