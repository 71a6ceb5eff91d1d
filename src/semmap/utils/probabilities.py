"""Pure functions of per-class probability vectors shared by mapping and evaluation."""

from __future__ import annotations

from torch import Tensor


def predicted_labels(probs: Tensor, dim: int = -1) -> Tensor:
    """Arg-max class over classes 1..C-1 (0 = unlabelled is never predicted). probs (...,C) -> (...) int64."""
    return probs.narrow(dim, 1, probs.shape[dim] - 1).argmax(dim=dim) + 1


def kl_divergence(p: Tensor, q: Tensor, floor: float = 1e-6) -> Tensor:
    """KL(p || q) per row, (N,C), (N,C) -> (N,), with both floored at `floor` (then renormalised)."""
    p = p.clamp_min(floor)
    q = q.clamp_min(floor)
    p = p / p.sum(dim=1, keepdim=True)
    q = q / q.sum(dim=1, keepdim=True)
    return (p * (p.log() - q.log())).sum(dim=1)
