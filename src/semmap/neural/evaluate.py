"""Scores of a field on held-out views: rendered semantics against the truth (and the input labels' own score),
depth error and PSNR of the rendered colour."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor

from semmap.neural.batch import FieldView
from semmap.neural.field import SemanticField
from semmap.neural.optimise import Sampling, render_view
from semmap.neural.rays import resized_intrinsics
from semmap.utils.metrics import confusion_matrix, metrics_from_confusion
from semmap.utils.probabilities import predicted_labels


def scaled_view(view: FieldView, scale: float) -> FieldView:
    """The view at `scale` times its size (see resized_view)."""
    H, W = view.depth.shape
    return view if scale == 1.0 else resized_view(view, max(1, round(H * scale)), max(1, round(W * scale)))


def resized_view(view: FieldView, h: int, w: int) -> FieldView:
    """The view at h x w pixels: colour by area; depth, labels, probabilities and features by nearest pixel (an
    average over pixels would smooth away the noise of labels=gt_noisy, whose effect is what is measured)."""
    H, W = view.depth.shape
    if (h, w) == (H, W):
        return view
    K = resized_intrinsics(view.K, H, W, h, w)
    area = lambda x: F.interpolate(x[None].float(), size=(h, w), mode="area")[0]  # noqa: E731
    nearest = lambda x: F.interpolate(x[None, None].float(), size=(h, w), mode="nearest")[0, 0]  # noqa: E731
    nearest_c = lambda x: F.interpolate(x[None].float(), size=(h, w), mode="nearest")[0]  # noqa: E731
    return FieldView(area(view.rgb), nearest(view.depth), nearest_c(view.probs), nearest(view.labelled).bool(), K,
                     view.T_wc, None if view.features is None else nearest_c(view.features),
                     None if view.truth is None else nearest(view.truth).long(), view.name)


@dataclass
class ViewScores:
    """Sums over evaluated views; `metrics()` turns them into the report's figures."""

    num_classes: int
    confusion: Tensor = None
    input_confusion: Tensor = None
    depth_error: float = 0.0
    depth_pixels: int = 0
    squared_error: float = 0.0
    colour_values: int = 0
    shown: int = 0
    pixels: int = 0
    renders: list = field(default_factory=list)

    def __post_init__(self):
        C = self.num_classes
        self.confusion = torch.zeros(C, C, dtype=torch.int64)
        self.input_confusion = torch.zeros(C, C, dtype=torch.int64)

    def add(self, view: FieldView, rendered: dict[str, Tensor], min_opacity: float) -> None:
        shown = rendered["hit"] & (rendered["opacity"] >= min_opacity)
        labels = torch.where(shown, predicted_labels(rendered["probs"], dim=0), torch.zeros_like(shown, dtype=torch.int64))
        if view.truth is not None:
            self.confusion += confusion_matrix(labels, view.truth, self.num_classes)
            given = torch.where(view.labelled, predicted_labels(view.probs, dim=0), torch.zeros_like(view.truth))
            self.input_confusion += confusion_matrix(given, view.truth, self.num_classes)
        valid = shown & (view.depth > 0)
        self.depth_error += float((rendered["depth"] - view.depth).abs()[valid].sum())
        self.depth_pixels += int(valid.sum())
        self.squared_error += float(((rendered["rgb"] - view.rgb) ** 2)[:, shown].sum())
        self.colour_values += 3 * int(shown.sum())
        self.shown += int(shown.sum())
        self.pixels += shown.numel()
        self.renders.append((view, labels, rendered))

    def metrics(self, class_names: list[str] | None = None) -> dict:
        m, given = metrics_from_confusion(self.confusion), metrics_from_confusion(self.input_confusion)
        mse = self.squared_error / self.colour_values if self.colour_values else math.nan
        names = class_names or [str(i) for i in range(self.num_classes)]
        return {"miou": m["miou"], "overall_acc": m["overall_acc"], "mean_class_acc": m["mean_class_acc"],
                "per_class_iou": {names[i]: float(v) for i, v in enumerate(m["class_iou"].tolist()) if not math.isnan(v)},
                "input_miou": given["miou"], "input_overall_acc": given["overall_acc"],
                "depth_l1": self.depth_error / self.depth_pixels if self.depth_pixels else math.nan,
                "psnr": -10.0 * math.log10(mse) if mse and mse > 0 else math.nan,
                "coverage": self.shown / self.pixels if self.pixels else math.nan}


def score_views(field: SemanticField, views: list[FieldView], sampling: Sampling, scale: float = 1.0,
                min_opacity: float = 0.5, progress=lambda items: items) -> ViewScores:
    """Render every view (at `scale` of its size) and add it up."""
    scores = ViewScores(field.num_classes)
    for view in progress(views):
        v = scaled_view(view, scale)
        H, W = v.depth.shape
        scores.add(v, render_view(field, v.K.to(field.lo.device), v.T_wc.to(field.lo.device), H, W, sampling),
                   min_opacity)
    return scores
