"""SemanticFlow_sup's losses: flow error against the ground truth and a mask loss against
the true instances (the upper bound the self-supervised model is measured against).

* **EPE**, balanced as the 3-way metric is: the mean error over background-static,
  foreground-static and foreground-dynamic points, each bucket averaged on its own and
  the non-empty buckets summed (``three_way``). A plain mean (``mean``) lets the ~90 %
  background points drown the moving ones; ``dynamic`` splits static from dynamic only.
* **Mask cross-entropy** against slots matched to the true instances. Instance ids are
  arbitrary, so a fixed id-order assignment asks the network to guess a permutation
  (noise in the shared features); instead each frame's instances are matched one-to-one
  to the object slots 1..C−1 by the Hungarian algorithm on the predicted probability mass
  (as DETR-style set losses do), and background points target slot 0. Instances beyond
  C−1 share their best slot. Only **moving** instances (most of their points dynamic)
  get slots; parked cars target slot 0 with the background, because the network's
  instances are decoded from the foreground probability 1 − p(slot 0) and scored as
  moving objects, which is also what the self-supervised L_BF teaches (ψ's dynamic
  points). Matching every object made the mask head learn "object" and turned parked
  cars into moving instances (precision 0.96 → 0.70, docs/model.md).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from ..losses.common import masked_mean

BALANCES = ("mean", "dynamic", "three_way")


def supervised_epe(err: Tensor, valid: Tensor, dyn: Tensor, fg: Tensor, balance: str) -> Tensor:
    """The EPE term of the module docstring; ``err`` (N,) per-point errors."""
    if balance == "mean":
        return masked_mean(err, valid)
    buckets: tuple[Tensor, ...] = (
        (~dyn, dyn) if balance == "dynamic" else (~fg & ~dyn, fg & ~dyn, dyn)
    )
    parts = [masked_mean(err, valid & b) for b in buckets if bool((valid & b).any())]
    return torch.stack(parts).sum() if parts else err.sum() * 0


def matched_targets(logits: Tensor, instance: Tensor) -> Tensor:
    """(N,) slot targets: 0 for background, each instance its Hungarian-matched slot."""
    c = logits.shape[1]
    target = torch.zeros_like(instance, dtype=torch.long)
    fg = instance > 0
    if not bool(fg.any()) or c < 2:
        return target
    ids, member = torch.unique(instance[fg], return_inverse=True)
    with torch.no_grad():
        prob = torch.softmax(logits[fg], dim=1)[:, 1:]  # (F, C−1)
        mass = torch.zeros(len(ids), c - 1, device=logits.device).index_add(0, member, prob)
        share = (mass / torch.bincount(member, minlength=len(ids))[:, None]).cpu().numpy()
    rows, cols = linear_sum_assignment(-share)
    slot = np.argmax(share, axis=1)  # instances left unmatched take their best slot
    slot[rows] = cols
    target[fg] = 1 + torch.as_tensor(slot, device=logits.device)[member]
    return target


def moving_instances(instance: Tensor, dyn: Tensor) -> Tensor:
    """``instance`` with every instance whose points are mostly static set to 0."""
    fg = instance > 0
    if not bool(fg.any()):
        return instance
    ids, member = torch.unique(instance[fg], return_inverse=True)
    n = torch.bincount(member, minlength=len(ids))
    moving = torch.bincount(member, weights=dyn[fg].double(), minlength=len(ids))
    keep = (2 * moving > n)[member]
    out = instance.clone()
    out[fg] = torch.where(keep, instance[fg], torch.zeros_like(instance[fg]))
    return out


def supervised_terms(logits: Tensor, flow: Tensor, s, device, balance: str) -> dict[str, Tensor]:
    """``epe`` and ``mask_ce`` of one pair (``s``: a TrainSample with ground truth)."""
    gt = torch.as_tensor(s.gt_flow, device=device)
    valid = torch.as_tensor(s.gt_valid, device=device)
    dyn = torch.as_tensor(s.dyn0, device=device)
    n = len(gt)
    inst = torch.as_tensor(
        s.gt_instance if s.gt_instance is not None else np.zeros(n, np.int32), device=device
    ).long()
    fg = (
        torch.as_tensor(s.gt_foreground, device=device) if s.gt_foreground is not None else inst > 0
    )
    err = torch.linalg.vector_norm(flow - gt, dim=1)
    ce = F.cross_entropy(logits, matched_targets(logits, moving_instances(inst, dyn)))
    return {"epe": supervised_epe(err, valid, dyn, fg, balance), "mask_ce": ce}
