"""Scene discovery by the files' ``kind`` attribute: sidecars and predictions beside the
scenes are skipped (also when named explicitly), a broken member is reported, not raised."""

import h5py
import pytest

from semanticflow_core.data.scene import discover, file_kind, scene_files
from semanticflow_core.errors import InputError
from tests.conftest import write_toy_scene


def _kind_file(path, kind):
    with h5py.File(path, "w") as f:
        f.attrs["kind"] = kind
        f.create_group("0")
    return path


@pytest.fixture
def mixed(tmp_path):
    """Two scenes, a sidecar, a prediction, a file of an unknown kind, a truncated scene,
    and a text file (not *.h5) in one folder."""
    a = write_toy_scene(tmp_path / "a.h5", frames=2)
    b = write_toy_scene(tmp_path / "b_scene.h5", frames=2)
    _kind_file(tmp_path / "a.labels.h5", "semanticflow-coarse-labels")
    _kind_file(tmp_path / "a.pred.h5", "semanticflow-predictions")
    _kind_file(tmp_path / "notes.h5", "something-else")
    # a scene by its name, a prediction by its content: the attribute decides
    _kind_file(tmp_path / "c.h5", "semanticflow-predictions")
    (tmp_path / "trunc.h5").write_bytes(a.read_bytes()[:300])
    (tmp_path / "readme.txt").write_text("x")
    return tmp_path, a, b


def test_a_folder_gives_its_scenes_and_names_the_rest(mixed):
    d, a, b = mixed
    found = discover([d])
    assert found.scenes == [a, b]
    assert found.skipped == [
        (d / "a.labels.h5", "label sidecar"),
        (d / "a.pred.h5", "prediction file"),
        (d / "c.h5", "prediction file"),
        (d / "notes.h5", "'something-else' file"),
    ]
    assert [e.source for e in found.broken] == [str(d / "trunc.h5")]
    assert "not a readable HDF5 file" in str(found.broken[0])


def test_files_named_explicitly_are_sorted_out_the_same_way(mixed):
    d, a, _ = mixed
    found = discover([d / "a.labels.h5", a, d / "trunc.h5"])  # what `label d/a*.h5` passes
    assert found.scenes == [a]
    assert found.skipped == [(d / "a.labels.h5", "label sidecar")]
    assert len(found.broken) == 1


def test_scene_files_raises_a_broken_member_unless_told_to_skip_it(mixed):
    d, a, b = mixed
    with pytest.raises(InputError, match="trunc.h5: not a readable HDF5 file"):
        scene_files(d)
    assert scene_files(d, skip_broken=True) == [a, b]
    with pytest.raises(InputError, match="a.pred.h5: a prediction file, not a scene"):
        scene_files(d / "a.pred.h5")
    with pytest.raises(InputError, match="no such file or folder"):
        discover([d / "missing"])


def test_file_kind_reads_only_the_attribute(tmp_path):
    assert file_kind(write_toy_scene(tmp_path / "s.h5", frames=1)) is None
    assert file_kind(_kind_file(tmp_path / "l.h5", "semanticflow-coarse-labels")) == (
        "label sidecar"
    )
    (tmp_path / "zero.h5").write_bytes(b"")
    with pytest.raises(InputError, match="zero.h5: not a readable HDF5 file"):
        file_kind(tmp_path / "zero.h5")
