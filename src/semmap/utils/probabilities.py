"""Pure functions of per-class probability vectors shared by mapping, label sources and evaluation."""

from __future__ import annotations

import torch
from torch import Tensor

from semmap.errors import SemmapError


class ProbabilityError(SemmapError, ValueError):
    """Probabilities that are not (N,C) non-negative rows summing to one."""


def check_probabilities(probs: Tensor, dim: int = -1, atol: float = 1e-3, what: str = "probabilities") -> Tensor:
    """Refuse non-finite, negative or unnormalised probabilities along dim; returns probs unchanged."""
    if not torch.is_floating_point(probs):
        raise ProbabilityError(f"{what} must be floating point, got {probs.dtype}")
    if probs.numel() == 0:
        return probs
    if not bool(torch.isfinite(probs).all()):
        raise ProbabilityError(f"{what} hold NaN or infinite values")
    if float(probs.min()) < -1e-6:
        raise ProbabilityError(f"{what} hold negative values (min {float(probs.min()):.3g})")
    sums = probs.sum(dim=dim, dtype=torch.float32)
    worst = float((sums - 1).abs().max())
    if worst > atol:
        raise ProbabilityError(f"{what} do not sum to one over classes (worst row sums to "
                               f"{float(sums.flatten()[(sums - 1).abs().flatten().argmax()]):.4f})")
    return probs


def class_ids(labels: Tensor) -> Tensor:
    """Integer class ids as int64; fractional values are refused (a float image passed as labels), not truncated."""
    if labels.is_floating_point() or labels.is_complex() or labels.dtype == torch.bool:
        raise TypeError(f"class ids must be integers, got {labels.dtype}")
    return labels.long()


def one_hot(labels: Tensor, num_classes: int) -> Tensor:
    """Class ids (...) -> float32 one-hot (...,C) (ids outside 0..C-1 clamped to it)."""
    ids = class_ids(labels).clamp(0, num_classes - 1)
    out = torch.zeros(*ids.shape, num_classes, dtype=torch.float32, device=ids.device)
    return out.scatter_(-1, ids[..., None], 1.0)  # F.one_hot's int64 (...,C) and its float copy took 20x as long


def one_hot_first(labels: Tensor, num_classes: int) -> Tensor:
    """Class ids (...) -> float32 one-hot with the classes first, (C,...) contiguous (ids clamped to 0..C-1)."""
    ids = class_ids(labels).clamp(0, num_classes - 1)
    out = torch.zeros(num_classes, *ids.shape, dtype=torch.float32, device=ids.device)
    return out.scatter_(0, ids[None], 1.0)


def predicted_labels(probs: Tensor, dim: int = -1) -> Tensor:
    """Arg-max class over classes 1..C-1 (0 = unlabelled is never predicted; ties go to the lower class).
    probs (...,C) -> (...) int64; for a class axis other than the last, e.g. (C,H,W), a running maximum over the
    class planes, which is several times faster than argmax across a strided axis (NaN, which every producer of
    probabilities here refuses, then never wins, where argmax would pick it)."""
    dim = dim % probs.ndim
    C = probs.shape[dim]
    if dim == probs.ndim - 1 or C <= 2:
        return probs.narrow(dim, 1, C - 1).argmax(dim=dim) + 1
    planes = probs.unbind(dim)
    best = planes[1].clone()
    out = torch.ones(best.shape, dtype=torch.int64, device=probs.device)
    for c in range(2, C):
        better = planes[c] > best
        torch.maximum(best, planes[c], out=best)
        out.masked_fill_(better, c)
    return out


def kl_divergence(p: Tensor, q: Tensor, floor: float = 1e-6) -> Tensor:
    """KL(p || q) per row, (N,C), (N,C) -> (N,), with both floored at `floor` (then renormalised)."""
    p = p.clamp_min(floor)
    q = q.clamp_min(floor)
    p = p / p.sum(dim=1, keepdim=True)
    q = q / q.sum(dim=1, keepdim=True)
    return (p * (p.log() - q.log())).sum(dim=1)
