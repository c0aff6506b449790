"""Property-based test of the checkpoint reader: any file that ``torch.save`` can write
(a dict with any subset of a checkpoint's keys and any values, or not a dict) loads as a
model or fails with one InputError naming the file."""

from __future__ import annotations

import pytest
import torch

hypothesis = pytest.importorskip("hypothesis", reason="needs hypothesis (pip install -e '.[dev]')")
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from semanticflow_core.errors import InputError  # noqa: E402
from semanticflow_core.model.network import SemanticFlowNet  # noqa: E402
from semanticflow_core.train.checkpoint import FORMAT, FORMAT_VERSION, load_model  # noqa: E402
from semanticflow_core.train.config import PRESETS  # noqa: E402
from tests.conftest import fuzz  # noqa: E402

CFG = PRESETS["tiny"]
WEIGHTS = SemanticFlowNet(CFG.model).state_dict()
ANY = st.one_of(st.none(), st.integers(-3, 3), st.text(max_size=4), st.just([]), st.just({}))


@st.composite
def states(draw):
    if draw(st.integers(0, 9)) == 0:
        return draw(st.sampled_from([[1, 2], "text", torch.zeros(3), None]))
    good = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "version": "x", "preset": "tiny",
        "config": CFG.to_dict(), "config_digest": CFG.digest(), "step": 5,
        "model": WEIGHTS, "optimizer": None,
    }  # fmt: skip
    state = {}
    for k, v in good.items():
        roll = draw(st.integers(0, 5))
        if roll == 0:
            continue  # the key is missing
        if roll == 1:
            v = draw(ANY)  # any value in its place
        elif roll == 2 and k == "config":
            v = {**v, "model": draw(ANY)}
        elif roll == 2 and k == "model":
            drop = draw(st.sampled_from(sorted(v)))
            v = {n: t for n, t in v.items() if n != drop}
        elif roll == 2 and k == "preset":
            v = draw(st.sampled_from(["paper", "bogus"]))
        state[k] = v
    return state


@fuzz(120)
@given(states())
def test_any_checkpoint_file_loads_or_fails_with_one_input_error(tmp_path, state):
    path = tmp_path / "fuzz.pt"
    torch.save(state, path)
    try:
        model, cfg, st_ = load_model(path)
    except InputError as e:
        assert str(path) in str(e), e
        return
    assert isinstance(model, SemanticFlowNet) and cfg.model == CFG.model


def test_the_cases_it_found(tmp_path):
    def state(**change):
        s = {"format": FORMAT, "format_version": FORMAT_VERSION, "version": "x",
             "preset": "tiny", "config": CFG.to_dict(), "step": 5, "model": WEIGHTS}  # fmt: skip
        s.update(change)
        return {k: v for k, v in s.items() if v is not ...}

    cases = [
        (state(model=...), "a damaged checkpoint: 'model' should be dict, missing"),
        (state(model=None), "'model' should be dict, NoneType"),
        (state(config=None), "'config' should be dict, NoneType"),
        (state(config={**CFG.to_dict(), "model": None}),
         "its config: .*TrainConfig.model: must be an object of ModelConfig fields"),
        (state(model={"w": 1}), "its weights are not all tensors"),
    ]  # fmt: skip
    for i, (s, message) in enumerate(cases):
        path = tmp_path / f"c{i}.pt"
        torch.save(s, path)
        with pytest.raises(InputError, match=message) as e:
            load_model(path)
        assert str(path) in str(e.value)
