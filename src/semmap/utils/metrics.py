"""Confusion-matrix metrics shared by every layer: overall accuracy, mean per-class accuracy, IoU (class 0 ignored)."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from semmap.classes import NUM_CLASSES, UNLABELLED


def class_id_count(*labels: Tensor) -> int:
    """Enough class ids for these labels: ScanNet's 21, or more for a larger set (nyu40's 41)."""
    return max([NUM_CLASSES] + [int(x.max()) + 1 for x in labels if x.numel()])


def confusion_matrix(pred: Tensor, target: Tensor, num_classes: int = NUM_CLASSES,
                     ignore_index: int | None = UNLABELLED) -> Tensor:
    """pred, target: class ids of the same shape -> (num_classes, num_classes) int64, rows = truth, cols = prediction.

    Pixels whose target is ignore_index are not counted; ids outside 0..num_classes-1 are an error.
    """
    if pred.shape != target.shape:
        raise ValueError(f"prediction {tuple(pred.shape)} and target {tuple(target.shape)} differ in shape")
    pred, target = pred.reshape(-1).long(), target.reshape(-1).long()
    if ignore_index is not None:
        keep = target != ignore_index
        pred, target = pred[keep], target[keep]
    if pred.numel() and (min(int(pred.min()), int(target.min())) < 0
                         or max(int(pred.max()), int(target.max())) >= num_classes):
        raise ValueError(f"class ids must be in 0..{num_classes - 1}")
    return torch.bincount(target * num_classes + pred, minlength=num_classes ** 2).reshape(num_classes, num_classes)


def class_accuracy(cm: Tensor) -> Tensor:
    """(K,K) -> (K,) recall per class (correct / pixels of that class); NaN where a class has no pixels."""
    cm = cm.double()
    support = cm.sum(dim=1)
    return torch.where(support > 0, cm.diagonal() / support.clamp_min(1), torch.full_like(support, math.nan))


def class_iou(cm: Tensor) -> Tensor:
    """(K,K) -> (K,) TP / (TP + FP + FN); NaN where a class is neither in the truth nor predicted."""
    cm = cm.double()
    union = cm.sum(dim=1) + cm.sum(dim=0) - cm.diagonal()
    return torch.where(union > 0, cm.diagonal() / union.clamp_min(1), torch.full_like(union, math.nan))


def metrics_from_confusion(cm: Tensor, ignore_index: int | None = UNLABELLED) -> dict:
    """Overall accuracy, mean per-class accuracy and mIoU (floats in [0,1], NaN if nothing was labelled).

    Averages run over the classes present in the truth (the accuracy) or in truth or prediction (the IoU);
    the ignored class is left out of both, and its row and column are dropped before anything is counted.
    Also returns 'class_acc' and 'class_iou' as (K,) tensors (NaN for absent classes and the ignored one).
    """
    cm = cm.clone()
    if ignore_index is not None:
        cm[ignore_index, :] = 0
        cm[:, ignore_index] = 0
    total = int(cm.sum())
    acc, iou = class_accuracy(cm), class_iou(cm)
    if ignore_index is not None:
        acc[ignore_index], iou[ignore_index] = math.nan, math.nan
    return {
        "overall_acc": float(cm.diagonal().sum()) / total if total else math.nan,
        "mean_class_acc": nanmean(acc),
        "miou": nanmean(iou),
        "class_acc": acc,
        "class_iou": iou,
    }


def nanmean(values: Tensor) -> float:
    finite = values[~torch.isnan(values)]
    return float(finite.mean()) if finite.numel() else math.nan
