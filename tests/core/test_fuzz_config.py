"""Property-based tests of config files: any JSON object of (nested) config fields loads
or fails with one InputError naming the file; a config that loads is consistent (its
fields have their declared types, and it saves and loads back to itself)."""

from __future__ import annotations

import dataclasses
import json
import typing

import pytest

hypothesis = pytest.importorskip("hypothesis", reason="needs hypothesis (pip install -e '.[dev]')")
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from semanticflow_core.coarse.config import CoarseConfig  # noqa: E402
from semanticflow_core.config import Config  # noqa: E402
from semanticflow_core.errors import InputError  # noqa: E402
from semanticflow_core.sim.config import SimConfig  # noqa: E402
from semanticflow_core.train.config import TrainConfig  # noqa: E402
from tests.conftest import fuzz  # noqa: E402

JSON_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-10**12, 10**12),
    st.floats(allow_nan=False, allow_infinity=False), st.sampled_from([0, 1, -1, 0.5, 1e30]),
    st.text(max_size=5), st.lists(st.integers(-3, 300), max_size=4), st.just({}),
)  # fmt: skip


def _fields(cls: type[Config]) -> dict[str, type]:
    return {f.name: typing.get_type_hints(cls)[f.name] for f in dataclasses.fields(cls)}


@st.composite
def config_json(draw, cls: type[Config], depth: int = 0):
    out = {}
    fields = _fields(cls)
    for name in draw(st.sets(st.sampled_from(sorted(fields)), max_size=4)):
        hint = fields[name]
        if (
            isinstance(hint, type)
            and issubclass(hint, Config)
            and depth < 2
            and draw(st.booleans())
        ):
            out[name] = draw(config_json(hint, depth + 1))
        else:
            out[name] = draw(JSON_VALUES)
    if draw(st.integers(0, 9)) == 0:
        out["not_a_field"] = 1
    return out


def _typed(cfg: Config) -> None:
    """Every field holds its declared type (ints may stand for floats)."""
    for name, hint in _fields(type(cfg)).items():
        v = getattr(cfg, name)
        if isinstance(hint, type) and issubclass(hint, Config):
            assert isinstance(v, hint), (name, v)
            _typed(v)
        elif hint is float:
            assert isinstance(v, int | float) and not isinstance(v, bool), (name, v)
        elif hint in (int, bool, str):
            assert type(v) is hint or (hint is int and type(v) is int), (name, v)


@pytest.mark.parametrize("cls", [CoarseConfig, TrainConfig, SimConfig])
@fuzz(150)
@given(data=st.data())
def test_any_config_file_loads_or_fails_with_one_input_error(tmp_path, cls, data):
    doc = data.draw(config_json(cls))
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps(doc))
    try:
        cfg = cls.load(path)
    except InputError as e:
        assert str(path) in str(e), e
        return
    _typed(cfg)
    cfg.save(tmp_path / "back.json")
    assert cls.load(tmp_path / "back.json") == cfg
