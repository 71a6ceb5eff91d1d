"""The multi-view map's report figures: the ORB-SLAM-CNN paper's Tables 3 and 4 (per-pixel, per-feature and
fused accuracies; how much the observations of wrongly fused map points agree)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from semmap.classes import UNLABELLED
from semmap.utils.metrics import class_id_count, confusion_matrix, metrics_from_confusion
from semmap.utils.probabilities import kl_divergence, predicted_labels


def accuracy_block(pred: Tensor, truth: Tensor) -> dict:
    """overall_acc and mean_class_acc of class ids against truth (truth 0 ignored)."""
    keep = truth != UNLABELLED
    m = metrics_from_confusion(confusion_matrix(pred[keep], truth[keep], class_id_count(pred[keep], truth[keep])))
    return {"overall_acc": m["overall_acc"], "mean_class_acc": m["mean_class_acc"]}


def point_truth(point: Tensor, gt: Tensor, num_points: int, num_classes: int | None = None) -> Tensor:
    """Ground-truth class of each map point (P,): the majority of its observations' labels (0 if none)."""
    num_classes = class_id_count(gt) if num_classes is None else num_classes
    keep = gt != UNLABELLED
    votes = torch.bincount(point[keep] * num_classes + gt[keep], minlength=num_points * num_classes)
    votes = votes.reshape(num_points, num_classes)
    return torch.where(votes.sum(dim=1) > 0, votes.argmax(dim=1), torch.zeros(num_points, dtype=torch.int64))


def observation_pairs(point: Tensor) -> tuple[Tensor, Tensor]:
    """Index pairs (i, j), i < j in sorted order, of observations (O,) that belong to the same map point."""
    order = torch.argsort(point, stable=True)
    sorted_point = point[order]
    _, counts = torch.unique_consecutive(sorted_point, return_counts=True)
    starts = torch.cumsum(counts, 0) - counts
    rank = torch.arange(point.numel()) - torch.repeat_interleave(starts, counts)
    size = torch.repeat_interleave(counts, counts)
    partners = size - 1 - rank  # observations after this one in its group
    first = torch.repeat_interleave(torch.arange(point.numel()), partners)
    offset = torch.arange(first.numel()) - torch.repeat_interleave(torch.cumsum(partners, 0) - partners, partners)
    second = first + 1 + offset
    return order[first], order[second]


def multiview_statistics(point: Tensor, probs: Tensor, gt: Tensor, aggregates: dict[str, Tensor],
                         floor: float = 1e-6) -> dict:
    """The Table 3 / Table 4 figures of a multi-view map.

    point (O,) map point of each observation, probs (O,C) its prediction, gt (O,) ground truth at its
    keypoint; aggregates: 'poe', 'mean', 'vote' (P,C) and 'count' (P,). Returns per_feature and multi_view
    (overall / mean class accuracy, multi_view by product of experts, with mean and vote beside it),
    obs_per_point, and over map points whose aggregate is wrong: agreement_when_wrong (fraction of
    observation pairs with the same arg-max) and kl_when_wrong (mean symmetric KL divergence of the pairs).
    """
    P = aggregates["poe"].shape[0]
    observed = aggregates["count"] > 0
    truth = point_truth(point, gt, P)
    scored = observed & (truth != UNLABELLED)
    labels = {k: predicted_labels(aggregates[k]) for k in ("poe", "mean", "vote")}
    out = {"per_feature": accuracy_block(predicted_labels(probs), gt) if point.numel() else
           {"overall_acc": math.nan, "mean_class_acc": math.nan},
           "multi_view": accuracy_block(labels["poe"][scored], truth[scored]),
           "multi_view_mean": accuracy_block(labels["mean"][scored], truth[scored]),
           "multi_view_vote": accuracy_block(labels["vote"][scored], truth[scored]),
           "map_points": int(observed.sum()), "scored_points": int(scored.sum()),
           "obs_per_point": float(aggregates["count"][observed].double().mean()) if observed.any() else math.nan}
    wrong = scored & (labels["poe"] != truth)
    first, second = observation_pairs(point)
    in_wrong = wrong[point[first]]
    first, second = first[in_wrong], second[in_wrong]
    out["wrong_points"] = int(wrong.sum())
    out["wrong_pairs"] = int(first.numel())
    if first.numel():
        obs_labels = predicted_labels(probs)
        out["agreement_when_wrong"] = float((obs_labels[first] == obs_labels[second]).double().mean())
        kl = 0.5 * (kl_divergence(probs[first], probs[second], floor) + kl_divergence(probs[second], probs[first], floor))
        out["kl_when_wrong"] = float(kl.double().mean())
    else:
        out["agreement_when_wrong"] = math.nan
        out["kl_when_wrong"] = math.nan
    return out


def accuracy_of(confusion: Tensor | None) -> dict:
    """overall_acc and mean_class_acc of a confusion matrix (NaN for None or an empty one)."""
    if confusion is None:
        return {"overall_acc": math.nan, "mean_class_acc": math.nan}
    m = metrics_from_confusion(confusion)
    return {"overall_acc": m["overall_acc"], "mean_class_acc": m["mean_class_acc"]}


def multiview_report(observations: dict[str, Tensor], aggregates: dict[str, Tensor], floor: float,
                     pixel_confusion: Tensor | None) -> dict:
    """The multi-view map's report figures: multiview_statistics of its observations, and per_pixel (the label
    source's accuracy over every labelled pixel of the frames it saw, the tables' baseline row)."""
    out = multiview_statistics(observations["point"], observations["probs"], observations["gt"], aggregates, floor)
    out["per_pixel"] = accuracy_of(pixel_confusion)
    return out
