"""Checks and aggregations of per-class probability vectors: product of experts, mean, majority vote, KL."""

from __future__ import annotations

import torch
from torch import Tensor

from semmap.classes import UNLABELLED
from semmap.utils.probabilities import (ProbabilityError, check_probabilities, kl_divergence,  # noqa: F401
                                        one_hot, predicted_labels)  # (re-exported)


def segment_log_product(log_probs: Tensor, group: Tensor, num_groups: int) -> Tensor:
    """Product of experts in log space: per group, the sum of log-probabilities (N,C) -> normalised (G,C)."""
    out = torch.zeros(num_groups, log_probs.shape[1], dtype=log_probs.dtype, device=log_probs.device)
    out.index_add_(0, group, log_probs)
    return out - torch.logsumexp(out, dim=1, keepdim=True)


def product_of_experts(probs: Tensor, group: Tensor, num_groups: int, floor: float = 1e-6) -> Tensor:
    """Element-wise product of each group's probability vectors, renormalised (computed in log space).

    probs (N,C), group (N,) in 0..G-1 -> (G,C). Probabilities are floored at `floor` before the log so one
    zero vote cannot veto a class outright.
    """
    return segment_log_product(probs.clamp_min(floor).log(), group, num_groups).exp()


def segment_mean(probs: Tensor, group: Tensor, num_groups: int) -> Tensor:
    """Arithmetic mean of each group's probability vectors. (N,C), (N,) -> (G,C); empty groups are zero."""
    total = torch.zeros(num_groups, probs.shape[1], dtype=probs.dtype, device=probs.device)
    total.index_add_(0, group, probs)
    count = torch.bincount(group, minlength=num_groups).clamp_min(1).to(probs.dtype)
    return total / count[:, None]


def majority_vote(probs: Tensor, group: Tensor, num_groups: int) -> Tensor:
    """Vote shares of each group's arg-max labels (G,C); ties go to the lower class id on arg-max."""
    labels = predicted_labels(probs)
    votes = torch.zeros(num_groups, probs.shape[1], dtype=probs.dtype, device=probs.device)
    votes.index_put_((group, labels), torch.ones_like(labels, dtype=probs.dtype), accumulate=True)
    return votes / votes.sum(dim=1, keepdim=True).clamp_min(1)


__all__ = ["ProbabilityError", "check_probabilities", "predicted_labels", "product_of_experts", "segment_mean",
           "majority_vote", "kl_divergence", "one_hot", "segment_log_product", "UNLABELLED"]
