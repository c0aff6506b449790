"""The do-no-harm gate: ΔF kept only where the network calls a point moving."""

import numpy as np
import pytest

from semanticflow_core.errors import InputError
from semanticflow_core.model.gate import GateConfig, gate_keep, gated


def test_the_gate_keeps_the_residual_only_where_asked():
    ego = np.tile(np.float32([1.0, 0.0, 0.0]), (5, 1))
    flow = ego + np.float32([[0, 0.3, 0], [0, 0.2, 0], [0, 0.1, 0], [0, 0.4, 0], [0, 0.5, 0]])
    fg = np.float32([0.9, 0.6, 0.4, 0.1, 0.55])
    inst = np.int32([1, 0, 0, 0, 2])
    keep = gate_keep(fg, inst, GateConfig(mode="foreground", fg_prob=0.5))
    assert keep.tolist() == [True, True, False, False, True]
    out = gated(flow, ego, keep)
    # dropped points get exactly the ego flow, kept ones their own flow
    np.testing.assert_array_equal(out[[2, 3]], ego[[2, 3]])
    np.testing.assert_array_equal(out[[0, 1, 4]], flow[[0, 1, 4]])
    assert gate_keep(fg, inst, GateConfig(mode="instance")).tolist() == [1, 0, 0, 0, 1]
    assert gate_keep(fg, inst, GateConfig()).all()  # off: the raw flow
    with pytest.raises(InputError):
        GateConfig(mode="sometimes")
