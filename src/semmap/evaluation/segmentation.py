"""Segmentation metrics from a confusion matrix: overall accuracy, mean per-class accuracy, IoU (class 0 ignored)."""

from __future__ import annotations

import math

from torch import Tensor

from semmap.classes import CLASS_NAMES, UNLABELLED
from semmap.utils.metrics import class_accuracy, class_iou, confusion_matrix, metrics_from_confusion, nanmean

__all__ = ["by_class_name", "class_accuracy", "class_iou", "confusion_matrix", "metrics_from_confusion", "nanmean",
           "summary_block"]


def by_class_name(values: Tensor, names=CLASS_NAMES, skip=(UNLABELLED,)) -> dict[str, float | None]:
    """(K,) per-class values -> {class name: value or None where NaN}, without the skipped ids."""
    return {names[i]: (None if math.isnan(float(v)) else float(v))
            for i, v in enumerate(values.tolist()) if i not in skip}


def summary_block(cm: Tensor, names=CLASS_NAMES) -> dict:
    """The JSON block of a report: overall_acc, mean_class_acc, miou, class_acc and class_iou by class name
    (names: the class set's, one per row of cm)."""
    m = metrics_from_confusion(cm)
    return {"overall_acc": m["overall_acc"], "mean_class_acc": m["mean_class_acc"], "miou": m["miou"],
            "class_acc": by_class_name(m["class_acc"], names), "class_iou": by_class_name(m["class_iou"], names)}
