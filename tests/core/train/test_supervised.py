"""SemanticFlow_sup's losses by hand: the 3-way-balanced EPE and the matched mask targets."""

import math

import pytest
import torch

from semanticflow_core.train.supervised import matched_targets, moving_instances, supervised_epe

T = torch.tensor


def test_three_way_epe_weighs_each_bucket_once():
    err = T([1.0, 3.0, 10.0, 0.5, 0.5])
    valid = T([True, True, True, True, False])
    dyn = T([False, False, False, True, True])
    fg = T([False, False, True, True, True])
    # BS: points 0, 1 -> 2.0; FS: point 2 -> 10.0; FD: point 3 -> 0.5 (point 4 is invalid).
    assert supervised_epe(err, valid, dyn, fg, "three_way").item() == pytest.approx(12.5)
    assert supervised_epe(err, valid, dyn, fg, "dynamic").item() == pytest.approx(14 / 3 + 0.5)
    assert supervised_epe(err, valid, dyn, fg, "mean").item() == pytest.approx(14.5 / 4)
    # An empty bucket adds nothing (no NaN).
    still = supervised_epe(err, valid, dyn & False, fg & False, "three_way")
    assert still.item() == pytest.approx(14.5 / 4) and math.isfinite(still.item())


def test_instances_are_matched_to_the_slots_that_already_hold_them():
    # Instance 7 sits mostly in slot 3, instance 2 in slot 1: the targets follow the
    # prediction instead of the arbitrary id order (which would give 2 -> 1, 7 -> 2).
    logits = torch.full((5, 4), -5.0)
    logits[0, 0] = 5.0  # background point
    logits[1:3, 3] = 5.0
    logits[3:5, 1] = 5.0
    inst = T([0, 7, 7, 2, 2])
    assert matched_targets(logits, inst).tolist() == [0, 3, 3, 1, 1]
    # Two instances competing for one slot: the one holding it more keeps it.
    logits2 = torch.full((4, 3), -5.0)
    logits2[:, 1] = 5.0
    logits2[2:, 2] = 4.0  # instance 9 is split between slots 1 and 2, more in 1
    assert matched_targets(logits2, T([4, 4, 9, 9])).tolist() == [1, 1, 2, 2]
    # No instance: every point is background.
    assert matched_targets(logits2, T([0, 0, 0, 0])).tolist() == [0, 0, 0, 0]


def test_only_moving_instances_keep_their_ids():
    # Instance 3: 2 of 3 points dynamic (moving); instance 5: 1 of 2 (not a majority,
    # parked); instance 8: none. Background stays 0.
    inst = T([0, 3, 3, 3, 5, 5, 8])
    dyn = T([True, True, True, False, True, False, False])
    assert moving_instances(inst, dyn).tolist() == [0, 3, 3, 3, 0, 0, 0]
    assert moving_instances(T([0, 0]), T([True, False])).tolist() == [0, 0]
