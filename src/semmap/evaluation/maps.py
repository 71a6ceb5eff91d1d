"""Map metrics: rendered labels against ground truth (2D), maps against a labelled ground-truth cloud (3D)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from semmap.classes import NUM_CLASSES, UNLABELLED
from semmap.utils.metrics import class_id_count, confusion_matrix, metrics_from_confusion


def grown(confusion: Tensor, size: int) -> Tensor:
    """The (n,n) confusion zero-padded to (size,size) when size > n."""
    n = confusion.shape[0]
    if size <= n:
        return confusion
    out = torch.zeros(size, size, dtype=confusion.dtype)
    out[:n, :n] = confusion
    return out


@dataclass
class Score2D:
    """Accumulates rendered labels against ground truth over frames: confusion of the covered labelled pixels,
    and how many labelled pixels there were (coverage = covered / labelled).

    The confusion starts at ScanNet's 21 ids and grows to the largest id seen (a class set of more classes, such
    as nyu40); ids no frame holds add empty rows and columns, which the metrics pass over."""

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
        self.confusion = grown(self.confusion, class_id_count(predicted[covered], truth[covered]))
        self.confusion += confusion_matrix(predicted[covered], truth[covered], self.confusion.shape[0])
        self.frames += 1

    def merge(self, other: "Score2D") -> "Score2D":
        n = max(self.confusion.shape[0], other.confusion.shape[0])
        return Score2D(grown(self.confusion, n) + grown(other.confusion, n), self.labelled + other.labelled,
                       self.covered + other.covered, self.frames + other.frames)

    def minus(self, other: "Score2D") -> "Score2D":
        """These scores without `other`'s (a part of them merged in): the confusions padded to one size."""
        n = max(self.confusion.shape[0], other.confusion.shape[0])
        return Score2D(grown(self.confusion, n) - grown(other.confusion, n), self.labelled - other.labelled,
                       self.covered - other.covered, self.frames - other.frames)

    def state(self) -> dict:
        """What the scores are computed from, as JSON (report.json's scores_2d; task=summarize merges them)."""
        return {"confusion": self.confusion.tolist(), "labelled": self.labelled, "covered": self.covered,
                "frames": self.frames}

    @classmethod
    def from_state(cls, state: dict) -> "Score2D":
        return cls(torch.tensor(state["confusion"], dtype=torch.int64), int(state["labelled"]),
                   int(state["covered"]), int(state["frames"]))

    def metrics(self) -> dict:
        """overall_acc, mean_class_acc, miou (over covered labelled pixels) and coverage; NaN when empty."""
        m = metrics_from_confusion(self.confusion)
        return {"overall_acc": m["overall_acc"], "mean_class_acc": m["mean_class_acc"], "miou": m["miou"],
                "coverage": self.covered / self.labelled if self.labelled else math.nan}


def voxel_majority(points: Tensor, labels: Tensor, voxel: float, num_classes: int | None = None) -> tuple[Tensor, Tensor]:
    """Downsample labelled points (N,3), (N,) to one point per voxel: the mean position and majority label
    (num_classes: None = enough for the largest label)."""
    num_classes = class_id_count(labels) if num_classes is None else num_classes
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
    truth = gt_labels[matched]
    m = metrics_from_confusion(confusion_matrix(pred, truth, class_id_count(pred, truth)))
    return {"acc_3d": m["overall_acc"], "miou_3d": m["miou"],
            "completeness_3d": float(matched.float().mean())}
