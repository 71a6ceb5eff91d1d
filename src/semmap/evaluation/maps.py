"""Map metrics: rendered labels against ground truth (2D), maps against a labelled ground-truth cloud (3D),
and the multi-view statistics of the ORB-SLAM-CNN paper's Tables 3 and 4."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from semmap.classes import NUM_CLASSES, UNLABELLED
from semmap.evaluation.segmentation import confusion_matrix, metrics_from_confusion
from semmap.utils.probabilities import kl_divergence, predicted_labels


@dataclass
class Score2D:
    """Accumulates rendered labels against ground truth over frames: confusion of the covered labelled pixels,
    and how many labelled pixels there were (coverage = covered / labelled)."""

    confusion: Tensor = field(default_factory=lambda: torch.zeros(NUM_CLASSES, NUM_CLASSES, dtype=torch.int64))
    labelled: int = 0
    covered: int = 0
    frames: int = 0

    def add(self, predicted: Tensor, truth: Tensor) -> None:
        """predicted (H,W) class ids, 0 = the map shows nothing there; truth (H,W), 0 = unlabelled."""
        if predicted.shape != truth.shape:
            raise ValueError(f"rendered labels {tuple(predicted.shape)} and ground truth {tuple(truth.shape)} differ")
        labelled = truth != UNLABELLED
        covered = labelled & (predicted != UNLABELLED)
        self.labelled += int(labelled.sum())
        self.covered += int(covered.sum())
        self.confusion += confusion_matrix(predicted[covered], truth[covered])
        self.frames += 1

    def merge(self, other: "Score2D") -> "Score2D":
        return Score2D(self.confusion + other.confusion, self.labelled + other.labelled,
                       self.covered + other.covered, self.frames + other.frames)

    def metrics(self) -> dict:
        """overall_acc, mean_class_acc, miou (over covered labelled pixels) and coverage; NaN when empty."""
        m = metrics_from_confusion(self.confusion)
        return {"overall_acc": m["overall_acc"], "mean_class_acc": m["mean_class_acc"], "miou": m["miou"],
                "coverage": self.covered / self.labelled if self.labelled else math.nan}


def voxel_majority(points: Tensor, labels: Tensor, voxel: float, num_classes: int = NUM_CLASSES) -> tuple[Tensor, Tensor]:
    """Downsample labelled points (N,3), (N,) to one point per voxel: the mean position and majority label."""
    keys = torch.floor(points.to(torch.float64) / voxel).long()
    keys -= keys.amin(dim=0) if keys.numel() else 0
    span = (keys.amax(dim=0) + 1) if keys.numel() else torch.ones(3, dtype=torch.long)
    code = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    uniq, group = torch.unique(code, return_inverse=True)
    G = uniq.numel()
    count = torch.bincount(group, minlength=G).clamp_min(1)
    centre = torch.zeros(G, 3, dtype=torch.float64).index_add_(0, group, points.to(torch.float64)) / count[:, None]
    votes = torch.bincount(group * num_classes + labels.long(), minlength=G * num_classes).reshape(G, num_classes)
    return centre.to(torch.float32), votes.argmax(dim=1)


def score_3d(map_points: Tensor, map_labels: Tensor, gt_points: Tensor, gt_labels: Tensor, radius: float) -> dict:
    """Each ground-truth point takes the label of the nearest map element within `radius`.

    acc_3d and miou_3d over the matched labelled points; completeness_3d = matched / labelled points.
    """
    from scipy.spatial import cKDTree

    keep = gt_labels != UNLABELLED
    gt_points, gt_labels = gt_points[keep], gt_labels[keep]
    if not gt_points.shape[0]:
        return {"acc_3d": math.nan, "miou_3d": math.nan, "completeness_3d": math.nan}
    if not map_points.shape[0]:
        return {"acc_3d": math.nan, "miou_3d": math.nan, "completeness_3d": 0.0}
    tree = cKDTree(map_points.numpy().astype(np.float64))
    dist, nearest = tree.query(gt_points.numpy().astype(np.float64), k=1, distance_upper_bound=radius)
    matched = torch.from_numpy(np.isfinite(dist))
    pred = map_labels[torch.from_numpy(np.where(np.isfinite(dist), nearest, 0))][matched]
    m = metrics_from_confusion(confusion_matrix(pred, gt_labels[matched]))
    return {"acc_3d": m["overall_acc"], "miou_3d": m["miou"],
            "completeness_3d": float(matched.float().mean())}


def accuracy_block(pred: Tensor, truth: Tensor) -> dict:
    """overall_acc and mean_class_acc of class ids against truth (truth 0 ignored)."""
    keep = truth != UNLABELLED
    m = metrics_from_confusion(confusion_matrix(pred[keep], truth[keep]))
    return {"overall_acc": m["overall_acc"], "mean_class_acc": m["mean_class_acc"]}


def point_truth(point: Tensor, gt: Tensor, num_points: int, num_classes: int = NUM_CLASSES) -> Tensor:
    """Ground-truth class of each map point (P,): the majority of its observations' labels (0 if none)."""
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
