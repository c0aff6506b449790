"""SemanticFlow's four additional losses (the paper's "mutually promoting" terms, §3.3),
each exactly as ``../shared/METHOD.md`` reads the paper.

The model emits mask logits M (N, C); class 0 is the static background, 1..C−1 are
dynamic instance slots (the paper's c = 1..C). Softmax is applied once, here (the
authors' code applies it twice).

* **L_BF** (balanced focal): y_i = H(l̂_i) with l̂ the coarse stage's instance
  pseudo-labels (cluster id after eq. 3, 0 = none); p_bg = σ(M₀), p_fg = 1 − p_bg;
  L = mean_i [β·F(p_fg, y) + (1 − β)·F(p_bg, 1 − y)], F(p, y) = −α·y·(1 − p)^γ·log p.
  β > 0.5 weights the rare foreground up.
* **L_Rigid**: for each object slot c ≥ 1 with the *binary* mask [argmax M = c] of at
  least 3 points, a Kabsch fit (SVD, reflection fixed) of P_t → P_t + F̂ over the mask;
  L = Σ_c Σ_{i∈c} ‖R_c p_i + t_c − (p_i + F̂_i)‖ / (N·(C−1)). The background slot never
  counts. The fit is detached: by the envelope theorem the residual's gradient with
  respect to a least-squares fit vanishes to first order, so the gradient reaches F̂
  through the residual alone.
* **L_SMC**: (1/N) Σ_i [w_KNN Σ_{j∈N_k(i)} ‖m_i − m_j‖² + w_BallQ Σ_{j∈B_r(i)} ‖m_i − m_j‖²]
  over the softmax masks m. The neighbourhoods depend only on the fixed points of t
  (:mod:`.neighbourhoods` computes them once per frame); N_k is the k nearest other
  points, B_r the other points within r (at most ``ball_k`` of them, nearest first, as
  PointNet++'s ball query caps its samples).
* **L_DOM**: the mean cosine similarity of m_i and m_j over the pairs of foreground
  points (y = 1) more than δ apart; L_min = 1.0 (a constant) when there is no such pair.
  Every pair counts (a masked F × F similarity) when the frame has at most
  ``max_points`` foreground points, else a random subset of that many.

Per-point values (the workbench's heatmaps) are each point's own share of the sum:
L_Rigid's residual, L_SMC's bracket, half of the similarities of L_DOM's pairs a point is
in, so that Σ per_point / denominator is the value (see :class:`~.common.LossTerm`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from .common import LossTerm, make_term
from .neighbourhoods import SmcGraph


def balanced_focal_loss(
    logits: Tensor,
    foreground: Tensor,
    alpha: float = 1.0,
    gamma: float = 2.0,
    beta: float = 0.75,
) -> LossTerm:
    """L_BF of the module docstring. ``foreground``: (N,) bool, y = cluster id > 0."""
    log_bg = F.logsigmoid(logits[:, 0])  # log σ(m⁰)
    log_fg = F.logsigmoid(-logits[:, 0])  # log (1 − σ(m⁰))
    y = foreground.to(logits.dtype)
    focal_fg = -alpha * y * (1 - log_fg.exp()).pow(gamma) * log_fg
    focal_bg = -alpha * (1 - y) * (1 - log_bg.exp()).pow(gamma) * log_bg
    per = beta * focal_fg + (1 - beta) * focal_bg
    return make_term(per, torch.ones_like(foreground, dtype=torch.bool))


def kabsch(src: Tensor, dst: Tensor, weights: Tensor) -> tuple[Tensor, Tensor]:
    """Weighted rigid fits ``dst ≈ R src + t`` for K weight vectors: weights (K, N) ->
    R (K, 3, 3), t (K, 3), reflection fixed. Slots with no weight get the identity."""
    outer = (src[:, :, None] * dst[:, None, :]).reshape(len(src), 9)
    return _fit(weights.sum(dim=1), weights @ src, weights @ dst, weights @ outer)


def kabsch_by_label(src: Tensor, dst: Tensor, labels: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """:func:`kabsch` for disjoint binary masks given as labels 1..k (0 = none), by scatter
    sums: O(N) where the (K, N) weights would be O(K·N) (thousands of small instances
    early in training)."""
    on = labels > 0
    idx = labels[on] - 1
    s, d = src[on], dst[on]
    outer = (s[:, :, None] * d[:, None, :]).reshape(len(s), 9)

    def sums(v: Tensor) -> Tensor:
        return v.new_zeros(k, v.shape[1]).index_add_(0, idx, v)

    count = src.new_zeros(k).index_add_(0, idx, torch.ones_like(idx, dtype=src.dtype))
    return _fit(count, sums(s), sums(d), sums(outer))


def _fit(wsum: Tensor, sum_s: Tensor, sum_d: Tensor, sum_outer: Tensor) -> tuple[Tensor, Tensor]:
    """R, t from per-fit weight sums (K,), weighted sums of src and dst (K, 3) and of
    src·dstᵀ (K, 9)."""
    ok = wsum > 1e-6
    w = wsum.clamp(min=1e-6)[:, None]
    mu_s, mu_d = sum_s / w, sum_d / w
    # Σ_n w_kn (s_n − μ_s)(d_n − μ_d)ᵀ = Σ_n w_kn s_n d_nᵀ / Σ w − μ_s μ_dᵀ: no K × N × 3 tensor.
    cov = (sum_outer / w).reshape(-1, 3, 3) - mu_s[:, :, None] * mu_d[:, None, :]
    U, _, Vh = torch.linalg.svd(cov)
    d = torch.sign(torch.linalg.det(Vh.transpose(1, 2) @ U.transpose(1, 2)))
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=1))
    R = Vh.transpose(1, 2) @ D @ U.transpose(1, 2)
    eye = torch.eye(3, device=R.device, dtype=R.dtype).expand_as(R)
    R = torch.where(ok[:, None, None], R, eye)
    t = torch.where(ok[:, None], mu_d - torch.einsum("kij,kj->ki", R, mu_s), torch.zeros_like(mu_d))
    return R, t


def rigid_loss(
    pc0: Tensor, flow: Tensor, labels: Tensor, num_classes: int, num_masks: int | None = None
) -> LossTerm:
    """L_Rigid of the module docstring. ``labels``: (N,) predicted slot (argmax of M) or
    instance, 0 = background; ``num_classes``: C, the mask slots including the
    background, which sets the denominator N·(C − 1); ``num_masks`` (default C − 1): the
    label ids 1..num_masks fitted."""
    n = len(pc0)
    target = pc0 + flow
    k = num_classes - 1 if num_masks is None else num_masks
    labels = torch.where(labels <= k, labels, torch.zeros_like(labels))
    size = torch.bincount(labels, minlength=k + 1)
    big = size >= 3  # a slot with fewer than 3 points is skipped
    big[0] = False
    labels = torch.where(big[labels], labels, torch.zeros_like(labels))
    with torch.no_grad():
        R, t = kabsch_by_label(pc0, target.detach(), labels, k)
    fitted = labels > 0
    i = fitted.nonzero(as_tuple=True)[0]
    slot = labels[i] - 1
    moved = torch.einsum("nij,nj->ni", R[slot], pc0[i]) + t[slot]
    # Only the fitted points enter the norm: a zero residual elsewhere would give NaN grads.
    per = pc0.new_zeros(n).index_put((i,), torch.linalg.vector_norm(moved - target[i], dim=1))
    return make_term(per, fitted, denominator=float(n * (num_classes - 1)))


def smoothness_loss(logits: Tensor, graph: SmcGraph) -> LossTerm:
    """L_SMC of the module docstring over a frame's precomputed neighbour graph.

    Σ_j w_ij ‖m_i − m_j‖² = d_i ‖m_i‖² + (W ‖m‖²)_i − 2 m_i · (W m)_i, with W the sparse
    weights (w_KNN per KNN edge, w_BallQ per ball edge) and d_i = Σ_j w_ij: two sparse
    products instead of gathering (N, k, C) differences, whose backward (a scatter-add
    over every neighbour) took 50 ms a frame on a CPU against 4 ms.
    """
    m = torch.softmax(logits, dim=1)
    sq = m.square().sum(dim=1, keepdim=True)
    deg = torch.as_tensor(graph.degree, device=m.device)
    per = deg * sq[:, 0] + graph.matmul(sq)[:, 0] - 2 * (m * graph.matmul(m)).sum(dim=1)
    per = per.clamp(min=0)  # float rounding of the expanded square can dip below 0
    return make_term(per, torch.ones(len(m), dtype=torch.bool, device=m.device))


def dom_loss(
    pc0: Tensor,
    logits: Tensor,
    foreground: Tensor,
    delta_m: float = 5.0,
    max_points: int = 4096,
    generator: torch.Generator | None = None,
) -> LossTerm:
    """L_DOM of the module docstring; the subset (when one is needed) is drawn with
    ``generator``, so training stays reproducible."""
    n = len(pc0)
    fg = foreground.nonzero(as_tuple=True)[0]
    if len(fg) > max_points:
        pick = torch.randperm(len(fg), generator=generator)[:max_points]
        fg = fg[pick.to(fg.device)]
    far = torch.cdist(pc0[fg], pc0[fg]) > delta_m  # symmetric, false on the diagonal
    pairs = int(far.sum()) // 2
    per = pc0.new_zeros(n)
    if pairs == 0:
        counted = torch.zeros(n, dtype=torch.bool, device=pc0.device)
        return LossTerm(pc0.new_ones(()), per, counted)  # L_min: no gradient
    u = F.normalize(torch.softmax(logits[fg], dim=1), dim=1, eps=1e-8)
    sim = (u @ u.T) * far
    per = per.index_put((fg,), sim.sum(dim=1) / 2)  # each pair is shared by its two points
    counted = torch.zeros(n, dtype=torch.bool, device=pc0.device)
    counted[fg[far.any(dim=1)]] = True
    return make_term(per, counted, denominator=float(pairs))
